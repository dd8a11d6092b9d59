# The daemon is killed (SIGKILL) in mid-dive at 1.8 m, and the MS5837 dies in the 2 s before
# systemd starts it again. The dive marker says a dive was in progress, so the new daemon starts
# without the depth sensor (a start on deck would stop, naming it): depth_sensor_lost fires from
# the first tick, unclean_restart 1 s later for want of a depth, and the robot surfaces on the
# blind ascent's fixed upward thrust, motors off after 120 s.
name: failsafe-restart-part-dead
duration_s: 200
seed: 1
start: {depth_m: 1.8, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
events:
  - {at_s: 40, signal: KILL}
  - {at_s: 41, fault: {device: ms5837, kind: gone, duration_s: 150}}
score_from_s: 5
