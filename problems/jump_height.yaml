# A countermovement jump for height with DeepMimic's humanoid3d and its torque limits (hip
# 200, knee 150, ankle 90 N m for 45 kg), optimised through the Warp simulator:
# `diffwalk trajopt problems/jump_height.yaml --out DIR`
#
# From standing at rest, 0.8 s of drive targets (per physics step) that maximise the ballistic
# apex of the centre of mass at the end; the replay goes on 0.6 s with the last targets held,
# through the flight, and reports the rise of the centre of mass (measured human
# countermovement jumps: about 0.3-0.5 m).
method: shooting
character: humanoid3d
strength: file             # DeepMimic's gains and torque limits
horizon: {seconds: 0.8}
start: {source: standing, free: false}
controls: {kind: targets, hold: 1}
objective:
  com_apex: {weight: 1.0, scale_m: 0.1}
  effort: 0.01
  smooth: 0.1
constraints:
  - {quantity: upright, at: end, min: 0.9}      # take off upright, not diving
solver:
  algorithm: alm
  max_seconds: 120
replay: {extra_seconds: 0.6}
