# Motor self-test on a healthy robot (`calibrate motors`): in HOLD at 1 m, each motor alone for
# 4 s each way with the loops off, the robot held until still between pulses (7-8 min in all).
# Bar: all 12 motors ok, gains within 0.9..1.1 (tests/scenarios/test_selftest.py).
name: selftest
duration_s: 600
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 5, cmd: calibrate, what: motors, settle_s: 590}
score_from_s: 5
