# An hour at 1.5 m while the air pressure rises 1.5 hPa/h (a front coming in). The depth sensor
# measures water plus air, and the firmware zeroed it on deck at the start: by the end it reads
# the rise as 1.5 cm more water and holds the robot 1.5 cm shallower. The bar: the true depth
# stays within the drift plus 5 mm. The endurance limits are raised for the test.
name: weather-dive
duration_s: 3600
seed: 1
start: {depth_m: 1.5, heading_deg: 0}
plant: {pressure_drift_pa_per_h: 150}
config: {safety: {endurance_s: 3800, endurance_hard_s: 4000}}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 5, cmd: depth, depth_m: 1.5}
  - {at_s: 600, cmd: status}
  - {at_s: 1200, cmd: status}
  - {at_s: 1800, cmd: status}
  - {at_s: 2400, cmd: status}
  - {at_s: 3000, cmd: status}
score_from_s: 30
