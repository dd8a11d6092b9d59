# The paper's square path on a robot with two flagella cast short (fabrication error): M5 and
# M10 give 70 % of the thrust (and reaction torque) the firmware's model expects. The motor
# self-test (`calibrate motors`) measures each motor's gain; the fault-tolerant allocator then
# uses them (the pair law cannot). Bar: the square's largest heading error at least halves
# against the same run without the calibrate line (tests/scenarios/test_selftest.py).
name: square-fabrication
duration_s: 775
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {motor_gain: {5: 0.7, 10: 0.7}}
config: {control: {allocation: ft}}
commands:
  - {at_s: 0,   cmd: hold}
  - {at_s: 5,   cmd: calibrate, what: motors, settle_s: 590}
  - {at_s: 600, cmd: heading, heading_deg: 0, settle_s: 10}
  - {at_s: 610, cmd: accel, x_mps2: 0.006, y_mps2: 0.0}
  - {at_s: 650, cmd: accel, x_mps2: 0.0, y_mps2: 0.006}
  - {at_s: 690, cmd: accel, x_mps2: -0.006, y_mps2: 0.0}
  - {at_s: 730, cmd: accel, x_mps2: 0.0, y_mps2: -0.006}
  - {at_s: 770, cmd: stop}
score_from_s: 610
