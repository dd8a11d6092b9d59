# An attacker modem in the water replays every frame it heard, then sends 1,000 forged frames and
# 1,000 random payloads, one after another, each taking its air time (about 23 min of jamming).
# Nothing it sends may be accepted and the robot keeps holding. The operator polls every 5 min,
# but the jammed water carries none of it: after 10 min without a new authenticated frame the
# link-loss failsafe surfaces the robot (safety.link_loss_s). Once the attacker stops, the
# operator's first frame is answered at once, and a `clear` gives the operator the helm back.
name: attack
duration_s: 1600
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0,   cmd: hold}
  - {at_s: 10,  cmd: depth, depth_m: 1.3, settle_s: 30}
  - {at_s: 50,  cmd: heading, heading_deg: 45, settle_s: 30}
  - {at_s: 350, cmd: status}
  - {at_s: 650, cmd: status}
  - {at_s: 950, cmd: status}
  - {at_s: 1250, cmd: status}
  - {at_s: 1500, cmd: status}
  - {at_s: 1520, cmd: clear}
  - {at_s: 1540, cmd: depth, depth_m: 1.0, settle_s: 60}
events:
  - {at_s: 90,  attack: replay, count: 3}
  - {at_s: 100, attack: forge, count: 1000}
  - {at_s: 100, attack: garbage, count: 1000}   # starts when the forging ends
score_from_s: 5
