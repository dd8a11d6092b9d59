# Dropped in too deep: the robot starts at 2.85 m with safety.max_depth_m 2.5. The max-depth
# failsafe fires (deeper than 2.5 + 0.2 m), the robot ascends to 2.5 m and holds there, and a
# deeper setpoint is refused (OUT_OF_RANGE).
name: failsafe-max-depth
duration_s: 150
seed: 1
start: {depth_m: 2.85, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 90, cmd: depth, depth_m: 2.8, beyond_limits: true}
score_from_s: 5
