# Two hours of ordinary flying on a robot drawn as built (every motor working, each a little off
# the model): straight legs beyond the thrust limit, the square's legs, depth steps, turns, the
# crawling gait (DIRECT) and holds, a command at least every 5 min. With `control.allocation: ft`
# (tests/scenarios/test_redundancy.py) the failed-motor monitor (motors.monitor) must declare
# nothing. The endurance limits are raised for the test (the battery would not last).
name: monitor-healthy-2h
duration_s: 7200
seed: 1
start: {depth_m: 1.2, heading_deg: 20}
plant: {preset: as_built}
config: {safety: {endurance_s: 8000, endurance_hard_s: 8400}}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 30, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 100}
  - {at_s: 150, cmd: accel, x_mps2: 0.0, y_mps2: 0.006, duration_s: 40}
  - {at_s: 190, cmd: accel, x_mps2: -0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 230, cmd: accel, x_mps2: 0.0, y_mps2: -0.006, duration_s: 40}
  - {at_s: 270, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 330, cmd: status}
  - {at_s: 400, cmd: depth, depth_m: 1.6, settle_s: 60}
  - {at_s: 520, cmd: rotate, delta_deg: 90, settle_s: 60}
  - {at_s: 620, cmd: status}
  - {at_s: 700, cmd: motors, throttles: {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}}
  - {at_s: 720, cmd: hold}
  - {at_s: 800, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 120}
  - {at_s: 940, cmd: status}
  - {at_s: 1000, cmd: rotate, delta_deg: -135, settle_s: 60}
  - {at_s: 1100, cmd: status}
  - {at_s: 1200, cmd: hold}
  - {at_s: 1230, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 100}
  - {at_s: 1350, cmd: accel, x_mps2: 0.0, y_mps2: 0.006, duration_s: 40}
  - {at_s: 1390, cmd: accel, x_mps2: -0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 1430, cmd: accel, x_mps2: 0.0, y_mps2: -0.006, duration_s: 40}
  - {at_s: 1470, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 1530, cmd: status}
  - {at_s: 1600, cmd: depth, depth_m: 1.0, settle_s: 60}
  - {at_s: 1720, cmd: rotate, delta_deg: 90, settle_s: 60}
  - {at_s: 1820, cmd: status}
  - {at_s: 1900, cmd: motors, throttles: {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}}
  - {at_s: 1920, cmd: hold}
  - {at_s: 2000, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 120}
  - {at_s: 2140, cmd: status}
  - {at_s: 2200, cmd: rotate, delta_deg: -135, settle_s: 60}
  - {at_s: 2300, cmd: status}
  - {at_s: 2400, cmd: hold}
  - {at_s: 2430, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 100}
  - {at_s: 2550, cmd: accel, x_mps2: 0.0, y_mps2: 0.006, duration_s: 40}
  - {at_s: 2590, cmd: accel, x_mps2: -0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 2630, cmd: accel, x_mps2: 0.0, y_mps2: -0.006, duration_s: 40}
  - {at_s: 2670, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 2730, cmd: status}
  - {at_s: 2800, cmd: depth, depth_m: 1.8, settle_s: 60}
  - {at_s: 2920, cmd: rotate, delta_deg: 90, settle_s: 60}
  - {at_s: 3020, cmd: status}
  - {at_s: 3100, cmd: motors, throttles: {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}}
  - {at_s: 3120, cmd: hold}
  - {at_s: 3200, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 120}
  - {at_s: 3340, cmd: status}
  - {at_s: 3400, cmd: rotate, delta_deg: -135, settle_s: 60}
  - {at_s: 3500, cmd: status}
  - {at_s: 3600, cmd: hold}
  - {at_s: 3630, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 100}
  - {at_s: 3750, cmd: accel, x_mps2: 0.0, y_mps2: 0.006, duration_s: 40}
  - {at_s: 3790, cmd: accel, x_mps2: -0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 3830, cmd: accel, x_mps2: 0.0, y_mps2: -0.006, duration_s: 40}
  - {at_s: 3870, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 3930, cmd: status}
  - {at_s: 4000, cmd: depth, depth_m: 1.2, settle_s: 60}
  - {at_s: 4120, cmd: rotate, delta_deg: 90, settle_s: 60}
  - {at_s: 4220, cmd: status}
  - {at_s: 4300, cmd: motors, throttles: {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}}
  - {at_s: 4320, cmd: hold}
  - {at_s: 4400, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 120}
  - {at_s: 4540, cmd: status}
  - {at_s: 4600, cmd: rotate, delta_deg: -135, settle_s: 60}
  - {at_s: 4700, cmd: status}
  - {at_s: 4800, cmd: hold}
  - {at_s: 4830, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 100}
  - {at_s: 4950, cmd: accel, x_mps2: 0.0, y_mps2: 0.006, duration_s: 40}
  - {at_s: 4990, cmd: accel, x_mps2: -0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 5030, cmd: accel, x_mps2: 0.0, y_mps2: -0.006, duration_s: 40}
  - {at_s: 5070, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 5130, cmd: status}
  - {at_s: 5200, cmd: depth, depth_m: 1.5, settle_s: 60}
  - {at_s: 5320, cmd: rotate, delta_deg: 90, settle_s: 60}
  - {at_s: 5420, cmd: status}
  - {at_s: 5500, cmd: motors, throttles: {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}}
  - {at_s: 5520, cmd: hold}
  - {at_s: 5600, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 120}
  - {at_s: 5740, cmd: status}
  - {at_s: 5800, cmd: rotate, delta_deg: -135, settle_s: 60}
  - {at_s: 5900, cmd: status}
  - {at_s: 6000, cmd: hold}
  - {at_s: 6030, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 100}
  - {at_s: 6150, cmd: accel, x_mps2: 0.0, y_mps2: 0.006, duration_s: 40}
  - {at_s: 6190, cmd: accel, x_mps2: -0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 6230, cmd: accel, x_mps2: 0.0, y_mps2: -0.006, duration_s: 40}
  - {at_s: 6270, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 40}
  - {at_s: 6330, cmd: status}
  - {at_s: 6400, cmd: depth, depth_m: 0.9, settle_s: 60}
  - {at_s: 6520, cmd: rotate, delta_deg: 90, settle_s: 60}
  - {at_s: 6620, cmd: status}
  - {at_s: 6700, cmd: motors, throttles: {6: -0.5, 8: -0.5, 10: 0.5, 12: 0.5}}
  - {at_s: 6720, cmd: hold}
  - {at_s: 6800, cmd: accel, x_mps2: 0.02, y_mps2: 0.0, duration_s: 120}
  - {at_s: 6940, cmd: status}
  - {at_s: 7000, cmd: rotate, delta_deg: -135, settle_s: 60}
  - {at_s: 7100, cmd: status}
score_from_s: 5
