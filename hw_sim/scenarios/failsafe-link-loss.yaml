# The operator starts an open-ended acceleration and the robot swims out of acoustic range
# (3 m); the STOP sent at 150 s never arrives. The accel ends by itself after safety.max_accel_s
# (120 s), and 10 min after the last frame heard the link-loss failsafe surfaces the robot.
name: failsafe-link-loss
duration_s: 800
seed: 1
start: {depth_m: 1.5, heading_deg: 0}
link: {range_m: 3.0, retries: 3}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 5, cmd: accel, x_mps2: 0.02, y_mps2: 0.0}
  - {at_s: 150, cmd: stop}
score_from_s: 5
