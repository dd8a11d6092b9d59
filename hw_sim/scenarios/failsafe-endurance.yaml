# The battery lasts about an hour: 50 min after leaving IDLE the robot surfaces, at 60 min the
# motors stop. Both limits are shortened by the scenario's config (5 and 8 min) to keep it short.
name: failsafe-endurance
duration_s: 600
seed: 1
start: {depth_m: 1.5, heading_deg: 0}
config: {safety: {endurance_s: 300, endurance_hard_s: 480}}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 250, cmd: status}
score_from_s: 5
