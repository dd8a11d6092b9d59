# The daemon is killed (SIGKILL) in mid-dive at 1.8 m and systemd starts it again 2 s later:
# the dive marker it left says a dive was in progress, so the new daemon surfaces the robot.
name: failsafe-unclean-restart
duration_s: 200
seed: 1
start: {depth_m: 1.8, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 20, cmd: accel, x_mps2: 0.006, y_mps2: 0.0, duration_s: 60}
events:
  - {at_s: 40, signal: KILL}
score_from_s: 5
