# Reaching a point on the floor with the right hand while standing (the walker at human
# strength), through the Warp simulator: `diffwalk trajopt problems/reach_floor.yaml --out DIR`
#
# 1.5 s from standing at rest; the right hand's frame at the point over the last 0.2 s, both
# feet kept on the ground (their ankle frames, 8 cm up at rest, below 10 cm), the body at rest
# at the end.
method: shooting
character: walker
strength: human
horizon: {seconds: 1.5}
start: {source: standing, free: false}
controls: {kind: targets, hold: 1}
objective:
  reach: {weight: 1.0, body: hand_r, point: [0.45, -0.25, 0.05], window_s: 0.2, scale_m: 0.1}
  effort: 0.01
  smooth: 0.1
constraints:
  - {quantity: body_height, body: foot_l, at: all, max: 0.1}   # the ankle frames: 8 cm up at rest
  - {quantity: body_height, body: foot_r, at: all, max: 0.1}
  - {quantity: velocity, at: end, max: 0.5}
solver:
  algorithm: alm
  max_seconds: 120
  penalty: 10000           # the feet constraints hold from the first subproblem on
  inner_iter: 80
