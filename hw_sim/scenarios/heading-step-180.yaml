# A half turn at constant depth (issue 10: free spin directions give about 3.5x the pair law's yaw
# authority; settling within 3 deg should take at most 2/3 of the pair law's time).
name: heading-step-180
duration_s: 90
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
commands:
  - {at_s: 0,  cmd: hold}
  - {at_s: 10, cmd: rotate, delta_deg: 180, settle_s: 60}
score_from_s: 5
