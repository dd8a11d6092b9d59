# The IMU starts returning garbage (a failing chip) while the robot swims: its samples are
# refused as implausible; after 1 s without a valid one, depth is kept, heading control and
# planar motion stop, and accelerations are refused.
name: failsafe-imu-lost
duration_s: 200
seed: 1
start: {depth_m: 1.5, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 10, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 100}
  - {at_s: 120, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 30}   # refused
events:
  - {at_s: 40, fault: {device: bno055, kind: garbage, duration_s: 160}}
score_from_s: 5
