# The SHT31's cable breaks at 1.6 m: the hull's only leak and over-temperature detector is gone.
# 10 s after its last valid reading the robot surfaces, as it would for a leak. A `clear` while
# the sensor is still gone is refused; once it answers again (back at 120 s) `clear` is accepted
# and the operator has the helm again.
name: failsafe-hull-sensor-lost
duration_s: 240
seed: 1
start: {depth_m: 1.6, heading_deg: 30}
commands:
  - {at_s: 0, cmd: hold}
  - {at_s: 90, cmd: clear}                  # refused: FAILSAFE_ACTIVE (still no hull reading)
  - {at_s: 150, cmd: clear}                 # accepted
  - {at_s: 170, cmd: depth, depth_m: 1.0}   # executed
events:
  - {at_s: 30, fault: {device: sht31, kind: gone, duration_s: 90}}
score_from_s: 5
