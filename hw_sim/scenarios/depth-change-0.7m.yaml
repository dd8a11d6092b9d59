# A 0.7 m depth change 1.0 -> 1.7 m while holding heading (issue 10 item 5, full-authority moves:
# within 2 cm in <= 25 s, overshoot <= 2 cm).
name: depth-change-0.7m
duration_s: 60
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0,  cmd: hold}
  - {at_s: 10, cmd: depth, depth_m: 1.7, settle_s: 25}
score_from_s: 5
