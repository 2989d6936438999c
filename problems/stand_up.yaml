# Standing up from lying on the back (the walker at human strength), through the Warp
# simulator by multiple shooting: `diffwalk trajopt problems/stand_up.yaml --out DIR`
#
# 2.4 s in 12 segments; the objective wants the standing pose (posture, body heights, no
# motion) at the end, upright over the last part, and little effort.
method: multiple_shooting
character: walker
strength: human
horizon: {seconds: 2.4}
segments: 12
start: {source: lying_back, free: false}
controls: {kind: targets, hold: 2}
objective:
  final_pose: {weight: 1.0, posture_m: 0.05, height_m: 0.05, velocity: 0.1}
  effort: 0.01
  smooth: 0.01
solver:
  algorithm: alm
  max_seconds: 300
  segment_starts: simulated
