# A motor driver overheats: the hull warms 3 C/min from 30 C, reaching 60 C after 10 min. After
# 10 s at or above 60 C the over-temperature failsafe surfaces the robot.
name: failsafe-over-temperature
duration_s: 900
seed: 1
start: {depth_m: 1.5, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 300, cmd: status}
events:
  - {at_s: 60, heat: {c_per_min: 3.0}}
score_from_s: 5
