# The square scenario on a robot as built, drawn from the run's seed: per-motor thrust gains,
# tilted axes, CM and added mass 20 % off the design, an uncalibrated hard-iron offset.
# The paper's square path (Mathew et al. 2025, model.md section 7): hold depth and heading, then
# open-loop planar acceleration +x, +y, -x, -y in the mission frame for 40 s each.
name: square-as-built
duration_s: 175
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {preset: as_built}   # a robot that is not the firmware's model (hw_sim/plant.py as_built)
commands:
  - {at_s: 0,   cmd: hold}
  - {at_s: 10,  cmd: accel, x_mps2: 0.006, y_mps2: 0.0}
  - {at_s: 50,  cmd: accel, x_mps2: 0.0, y_mps2: 0.006}
  - {at_s: 90,  cmd: accel, x_mps2: -0.006, y_mps2: 0.0}
  - {at_s: 130, cmd: accel, x_mps2: 0.0, y_mps2: -0.006}
  - {at_s: 170, cmd: stop}
score_from_s: 10
