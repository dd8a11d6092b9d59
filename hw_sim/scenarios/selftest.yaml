# Motor self-test on a healthy robot (`calibrate motors`): in HOLD at 1 m, each motor alone for
# 4 s each way with the loops off, the robot held again for 6 s between pulses (4 min in all).
# Bar: all 12 motors ok, gains within 0.8..1.25 (tests/scenarios/test_selftest.py).
name: selftest
duration_s: 480
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 5, cmd: calibrate, what: motors, settle_s: 470}
score_from_s: 5
