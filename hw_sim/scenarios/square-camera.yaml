# The square path (square.yaml) with the camera recording all the way round. Its cost to the
# control tick and to the realtime factor is the difference from this scenario with
# world: {camera: false} (same link traffic; the commands are then NAKed UNSUPPORTED): README,
# Camera. Against square itself the figures differ a little: two more exchanges on the link
# step the physics at other instants.
name: square-camera
duration_s: 175
seed: 1
start: {depth_m: 1.0, heading_deg: 0}
plant: {}
world:
  coral:
    - {x: 1.0, y: 2.0, z: -2.85, r: 0.15}
commands:
  - {at_s: 0,   cmd: hold}
  - {at_s: 0,   cmd: camera, action: record}
  - {at_s: 10,  cmd: accel, x_mps2: 0.006, y_mps2: 0.0}
  - {at_s: 50,  cmd: accel, x_mps2: 0.0, y_mps2: 0.006}
  - {at_s: 90,  cmd: accel, x_mps2: -0.006, y_mps2: 0.0}
  - {at_s: 130, cmd: accel, x_mps2: 0.0, y_mps2: -0.006}
  - {at_s: 170, cmd: stop}
  - {at_s: 171, cmd: camera, action: stop}
score_from_s: 10
