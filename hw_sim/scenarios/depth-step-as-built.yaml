# The depth-step scenario on a robot as built, drawn from the run's seed: per-motor thrust gains,
# tilted axes, CM and added mass 20 % off the design, an uncalibrated hard-iron offset.
# Depth step 1.0 -> 1.5 m while holding heading (bar: within 2 cm in <= 30 s, overshoot <= 2 cm).
name: depth-step-as-built
duration_s: 80
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {preset: as_built}   # a robot that is not the firmware's model (hw_sim/plant.py as_built)
commands:
  - {at_s: 0,  cmd: hold}
  - {at_s: 10, cmd: depth, depth_m: 1.5, settle_s: 30}
score_from_s: 5
