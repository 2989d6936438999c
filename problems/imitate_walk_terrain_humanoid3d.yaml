# Imitation over generated terrain: DeepMimic's humanoid (its torque limits) walking DeepMimic's
# walk over hills of up to 10 degrees, steps of 5 cm and roughness of +-3 cm (issue 13's target:
# 20 s without a fall from 15 of 16 starts).
#   diffwalk train problems/imitate_walk_terrain_humanoid3d.yaml --out runs/imitate_walk_terrain_humanoid3d
# Keys: diffwalk/learn/config.py (ImitateConfig); env.terrain: diffwalk/sim/terrain_config.py.
# Eight terrains (seeds 0..7): a training world draws one at every episode start, test start i
# walks on terrain i % 8. For an EXR heightmap instead: terrain: {exr: heights.exr, pixel_size_m: 0.05}
# (the path relative to this file).
task: imitate
clip: ../mocap/deepmimic/humanoid3d_walk.txt
character: humanoid3d
strength: auto
method: gradient
env:
  terrain:
    hills_deg: 10.0
    hill_length_m: 4.0
    steps_m: 0.05
    step_length_m: 1.0
    rough_m: 0.03
    feature_m: 0.5
    variants: 8
    size_m: [50.0, 10.0]
    flat_start_m: 2.0
