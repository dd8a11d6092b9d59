# Two hours of normal work at 1-2 m with the sensors' realistic noise (the plant's defaults:
# 2 mm depth, 0.8 deg heading, 0.1 %RH, 0.02 C) and the link kept alive by a status every 5 min:
# no failsafe may fire. The endurance limits are raised for the test (the battery would not last).
name: no-false-alarm
duration_s: 7200
seed: 1
start: {depth_m: 1.2, heading_deg: 20}
config: {safety: {endurance_s: 8000, endurance_hard_s: 8400}}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 300, cmd: status}
  - {at_s: 600, cmd: depth, depth_m: 1.8, settle_s: 120}
  - {at_s: 900, cmd: status}
  - {at_s: 1200, cmd: status}
  - {at_s: 1500, cmd: heading, heading_deg: 200, settle_s: 120}
  - {at_s: 1800, cmd: status}
  - {at_s: 2100, cmd: status}
  - {at_s: 2400, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 60}
  - {at_s: 2700, cmd: status}
  - {at_s: 3000, cmd: status}
  - {at_s: 3300, cmd: depth, depth_m: 1.1, settle_s: 120}
  - {at_s: 3600, cmd: status}
  - {at_s: 3900, cmd: status}
  - {at_s: 4200, cmd: rotate, delta_deg: 360, settle_s: 120}
  - {at_s: 4500, cmd: status}
  - {at_s: 4800, cmd: status}
  - {at_s: 5100, cmd: accel, x_mps2: 0.0, y_mps2: -0.006, duration_s: 60}
  - {at_s: 5400, cmd: status}
  - {at_s: 5700, cmd: status}
  - {at_s: 6000, cmd: depth, depth_m: 1.6, settle_s: 120}
  - {at_s: 6300, cmd: status}
  - {at_s: 6600, cmd: status}
  - {at_s: 6900, cmd: status}
score_from_s: 5
