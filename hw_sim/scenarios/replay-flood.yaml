# An attacker replays the operator's latest frame 1,000 times back to back (about 8.5 min of
# jamming) while the robot holds depth and heading. The robot answers none of the replays (its
# share of the air time stays below 10 %), and once the flood ends the operator's next command
# is executed within two attempts.
name: replay-flood
duration_s: 580
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0,   cmd: hold}
  - {at_s: 10,  cmd: depth, depth_m: 1.2, settle_s: 30}
  - {at_s: 540, cmd: heading, heading_deg: 30, settle_s: 30}
events:
  - {at_s: 20, attack: replay_last, count: 1000}
score_from_s: 5
