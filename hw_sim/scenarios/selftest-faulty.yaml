# Motor self-test (`calibrate motors`, as in selftest.yaml) on a robot with three faults the
# firmware does not know: M3 wired the wrong way round, M8 dead, M11 giving 60 % of its thrust.
# Bar: exactly those three found (reversed, dead, weak with a gain near 0.6), M8 declared failed
# (tests/scenarios/test_selftest.py); the surface asks for the report once the test is over (it
# takes 6.5-8.5 min) and gets the same findings.
name: selftest-faulty
duration_s: 600
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {motor_reversed: [3], failed_motors: [8], motor_gain: {11: 0.6}}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 5, cmd: calibrate, what: motors, settle_s: 590}
  - {at_s: 560, cmd: report}
score_from_s: 5
