# The square path over a bad link under attack: 25 % of packets lost, 2 % of bytes corrupted, the
# robot up to 40 m of acoustic range, and an attacker that from 25 s replays every frame it has
# heard 10 times over, then sends 30 forged frames and 30 random payloads (one after another,
# each taking its air time: about a minute of jamming). Every operator command must end executed
# (or superseded by a newer one), none twice, nothing of the attacker's accepted, and the first
# command after the attack executed within 10 s; the path keeps its depth and heading bars.
name: attack-square
duration_s: 230
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
link: {loss: 0.25, corrupt: 0.02, range_m: 40}
commands:
  - {at_s: 0,   cmd: hold}
  - {at_s: 15,  cmd: accel, x_mps2: 0.006, y_mps2: 0.0}
  - {at_s: 55,  cmd: accel, x_mps2: 0.0, y_mps2: 0.006}
  - {at_s: 95,  cmd: accel, x_mps2: -0.006, y_mps2: 0.0}
  - {at_s: 135, cmd: accel, x_mps2: 0.0, y_mps2: -0.006}
  - {at_s: 175, cmd: stop}
  - {at_s: 200, cmd: status}
events:
  - {at_s: 25, attack: replay, count: 10}
  - {at_s: 25, attack: forge, count: 30}     # each attack waits for the one before
  - {at_s: 25, attack: garbage, count: 30}
score_from_s: 15
