# The paper's redundancy experiment (model.md 7): M5's flagellum is gone (no thrust, no torque) and
# the operator declares it failed at the start; then the straight line of `straight` at a command
# beyond the thrust limit. Compare its mean speed with `straight` (the full robot).
name: straight-m5-failed
duration_s: 130
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {failed_motors: [5]}
commands:
  - {at_s: 0,  cmd: motor_state, motor: 5, state: failed}
  - {at_s: 0,  cmd: hold}
  - {at_s: 10, cmd: accel, x_mps2: 0.02, y_mps2: 0.0}
score_from_s: 10
