# The depth sensor's cable breaks at 2 m (the MS5837 is gone for good). After 1 s without a
# valid depth sample the robot surfaces blind on a fixed, low upward thrust for at most
# safety.blind_ascent_s, then its motors stop.
name: failsafe-depth-sensor-lost
duration_s: 300
seed: 1
start: {depth_m: 2.0, heading_deg: 0}
commands:
  - {at_s: 0, cmd: hold}
events:
  - {at_s: 30, fault: {device: ms5837, kind: gone, duration_s: 270}}
score_from_s: 5
