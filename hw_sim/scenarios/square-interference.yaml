# The paper's square path on a robot whose motors disturb its compass: the armature currents of
# M2, M7 and M10 add a stray field at the magnetometer (2-2.5 uT at full throttle, against the
# 22 uT horizontal field), so the heading the firmware holds is off by up to several degrees, by
# a different amount on every leg, and its heading hold is restless. The motor self-test
# (`calibrate motors`) measures each motor's stray field from its pulses, and the firmware then
# takes it out of every reading. The first test's verdicts are uncertain (the restless hold
# leaves the robot turning when its pulses begin); a second one, on the compensated compass,
# judges every motor. Bar: the square's largest heading error (true heading against the
# setpoint) at most 2 deg after the calibration, against more than 3 deg in the same run without
# the calibrate lines (tests/scenarios/test_selftest.py).
name: square-interference
duration_s: 1675
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {mag_motor_ut_per_throttle: {2: [2.0, 0.0, 0.5], 7: [0.0, -2.5, 0.0], 10: [-1.5, 1.5, 1.0]}}
config: {control: {allocation: ft}}
commands:
  - {at_s: 0,    cmd: hold}
  - {at_s: 5,    cmd: calibrate, what: motors, settle_s: 890}
  - {at_s: 450,  cmd: status}            # the operator checks in (safety.link_loss_s is 600 s)
  - {at_s: 850,  cmd: status}
  - {at_s: 900,  cmd: calibrate, what: motors, settle_s: 590}
  - {at_s: 1200, cmd: status}
  - {at_s: 1500, cmd: heading, heading_deg: 0, settle_s: 10}
  - {at_s: 1510, cmd: accel, x_mps2: 0.006, y_mps2: 0.0}
  - {at_s: 1550, cmd: accel, x_mps2: 0.0, y_mps2: 0.006}
  - {at_s: 1590, cmd: accel, x_mps2: -0.006, y_mps2: 0.0}
  - {at_s: 1630, cmd: accel, x_mps2: 0.0, y_mps2: -0.006}
  - {at_s: 1670, cmd: stop}
score_from_s: 1510
