# systemctl stop in mid-mission: SIGTERM while the square mission runs. The motors must read
# zero at the PCA9685s within 100 ms, the logs are flushed and the daemon exits 0.
name: signal-term
duration_s: 120
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: mission, mission: square}
events:
  - {at_s: 60, signal: TERM}
score_from_s: 5
