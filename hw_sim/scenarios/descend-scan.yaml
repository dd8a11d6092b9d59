# The paper's coral demonstration as a stored mission: on one acoustic command the robot descends
# until the depth stops changing (here the pool floor at 2.0 m), then turns a full circle; the
# camera records from the start of the descent to the end of the turn, with a still every 45 deg.
# A coral block (r 0.2 m) sits on the floor 1.6 m from the robot, ahead of the camera between
# the first two stills: the camera (camera.face 3, body +y) looks 90 deg left of the heading
# (302.5 deg as the turn starts at 32.5) and the block is at 325 deg, so the stills at 0 and
# 45 deg of the turn see it 22.5 deg either side of their centre. The visible floor is 0.15 m (the hull) below the
# plant's floor contact of the GC: z -2.15 m, so the block's centre is at z -1.95.
name: descend-scan
duration_s: 150
seed: 1
start: {depth_m: 0.5, heading_deg: 30}
plant: {floor_depth_m: 2.0}
world:
  coral:
    - {x: -0.918, y: 1.311, z: -1.95, r: 0.2}
commands:
  - {at_s: 0, cmd: mission, mission: descend_scan}
  - {at_s: 30, cmd: status}     # descending: the reply says the camera records
  - {at_s: 140, cmd: status}
