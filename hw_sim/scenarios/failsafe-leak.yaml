# Water gets into the hull at 1.6 m: the humidity climbs 1.5 %RH/min from 40 %RH. The leak
# failsafe must fire within 8 min (on the rise rate, or 10 %RH over the start-up baseline) and
# the robot must be at 0.15 m (true depth) within 90 s after it; the operator cannot dive again.
name: failsafe-leak
duration_s: 700
seed: 1
start: {depth_m: 1.6, heading_deg: 30}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 500, cmd: depth, depth_m: 2.0}   # refused: FAILSAFE_ACTIVE
events:
  - {at_s: 60, leak: {rh_pct_per_min: 1.5}}
score_from_s: 5
