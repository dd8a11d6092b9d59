# The IMU holds the I2C clock low for 1.5 s (a clock-stretching hang): the control loop stops.
# The watchdog thread stops every motor after 1 s; once the loop runs again the loop-stall
# failsafe surfaces the robot. (This run takes 1.5 s of wall time on purpose.)
name: failsafe-loop-stall
duration_s: 200
seed: 1
start: {depth_m: 1.5, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
events:
  - {at_s: 30, fault: {device: bno055, kind: hang, duration_s: 1.5}}
score_from_s: 5
