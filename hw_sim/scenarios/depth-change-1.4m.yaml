# A 1.4 m depth change 0.5 -> 1.9 m while holding heading (issue 10 item 5, full-authority moves:
# within 2 cm in <= 42 s, overshoot <= 2 cm; the heave limit allows about 0.04 m/s).
name: depth-change-1.4m
duration_s: 80
seed: 1
start: {depth_m: 0.5, heading_deg: 0}
commands:
  - {at_s: 0,  cmd: hold}
  - {at_s: 10, cmd: depth, depth_m: 1.9, settle_s: 42}
score_from_s: 5
