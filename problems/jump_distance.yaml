# A standing long jump with humanoid3d and its torque limits, through the Warp simulator:
# `diffwalk trajopt problems/jump_distance.yaml --out DIR`
#
# From standing at rest, 0.8 s of drive targets that maximise the ballistic landing distance
# of the centre of mass (forward, back to the start's height); the replay goes on 0.8 s with
# the last targets held and reports the travel of the centre of mass.
method: shooting
character: humanoid3d
strength: file
horizon: {seconds: 0.8}
start: {source: standing, free: false}
controls: {kind: targets, hold: 1}
objective:
  com_range: {weight: 1.0, scale_m: 0.1, direction: [1, 0, 0]}
  effort: 0.01
  smooth: 0.1
constraints:
  - {quantity: upright, at: end, min: 0.8}
solver:
  algorithm: alm
  max_seconds: 120
replay: {extra_seconds: 0.8}
