# Four walk cycles (about 5 s) of mocap/walk.bvh through the Warp simulator by multiple
# shooting: `diffwalk trajopt problems/walk_cycle4.yaml --out DIR` (see walk_cycle.yaml)
method: multiple_shooting
character: walker
strength: human
reference: {clip: ../mocap/walk.bvh}
horizon: {cycles: 4}
segments: 32
controls: {kind: targets, hold: 1}
objective:
  track: {weight: 1.0, posture_m: 0.01, root_m: 0.02}
  effort: 0.01
solver:
  algorithm: alm
  max_seconds: 285          # the solve ends within 5 minutes
