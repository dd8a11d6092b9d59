# The straight scenario on a robot as built, drawn from the run's seed: per-motor thrust gains,
# tilted axes, CM and added mass 20 % off the design, an uncalibrated hard-iron offset.
# Straight line at full thrust (paper: 2 body lengths per 15 s = 0.04 m/s): a planar command far
# beyond what the motors give, so the allocator scales it to the cap, depth and heading first.
name: straight-as-built
duration_s: 130
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {preset: as_built}   # a robot that is not the firmware's model (hw_sim/plant.py as_built)
commands:
  - {at_s: 0,  cmd: hold}
  - {at_s: 10, cmd: accel, x_mps2: 0.02, y_mps2: 0.0}
score_from_s: 10
