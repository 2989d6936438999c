# A command schedule for `diffwalk play RUN --commands problems/schedule_tour.yaml`:
# stand, walk, sidestep, walk backwards, turn to a target behind, look left while walking, stand.
# Keys of a segment: seconds, mode (stand forward backward left right look), speed [m/s],
# turn_deg (the direction of travel turns by this at the segment's start, + is left),
# look_deg (look mode: the facing relative to the direction of travel, + is left).
segments:
  - {seconds: 3, mode: stand}
  - {seconds: 5, mode: forward, speed: 1.2}
  - {seconds: 4, mode: left, speed: 0.4}
  - {seconds: 4, mode: backward, speed: 0.6}
  - {seconds: 5, mode: forward, speed: 1.0, turn_deg: 180}
  - {seconds: 5, mode: look, speed: 1.0, look_deg: 90}
  - {seconds: 3, mode: stand}
