# ZodiAq prototype: the firmware's belief about the robot (the simulator's truth lives in hw_sim).
# Check with: zodiaq-fw check-config config/zodiaq.yaml
# Schema and limits: zodiaq_fw/config.py; section guide: config/README.md.
# Section numbers refer to docs/model.md and docs/hardware.md.
config_version: 1

robot:                          # model.md 1 and 6
  name: zodiaq
  mass_kg: 10.75                # kg, mass in air
  added_mass_kg: 4.35           # kg, translational added mass (isotropic)
  inertia_zz_kgm2: 0.17         # kg m^2, yaw inertia about the CM
  cm_offset_m: [0.0, 0.0, -0.035]  # m, CM in the body frame (paper's d_CG = 3.5 cm below the GC)
  heave_drag_lin_nspm: 0.2      # N s/m, translational drag F = -(lin + quad |v|) v (model.md 6)
  heave_drag_quad_nspm2: 50.47  # N s^2/m^2
  yaw_drag_lin_nmspr: 0.002     # N m s/rad, rotational drag tau = -(lin + quad |w|) w
  yaw_drag_quad_nms2pr2: 0.2496 # N m s^2/rad^2

fluid:
  density_kgm3: 997.0           # kg/m^3, fresh water at 25 C (sea water 1029; hardware.md 3)
  gravity_mps2: 9.80665         # m/s^2, standard gravity

motors:                         # model.md 3 (per-flagellum model), hardware.md 1 (wiring)
  omega_max_radps: 13.614       # rad/s, 130 rpm at throttle 1
  cap: 0.8                      # commands capped at 0.8 omega_max = 10.891 rad/s (paper)
  k_f_nspr: 3.313e-3            # N s/rad, thrust per speed: the twin's 0.06522 scaled by 0.0508
  k_q_nmspr: 3.231e-4           # N m s/rad, reaction torque per speed: the twin's 0.00636 x 0.0508
  thrust_curve: quadratic       # linear | quadratic (equal to k_f |omega| at the cap; model.md 6)
  dead_zone: 0.05               # |throttle| below which a motor does not turn (model.md 6)
  normals: rule                 # dodecahedron face normals of model.md 2; or a list of 12 [x, y, z]
  writer: direct                # direct: write only the PCA9685 registers that change; or motorkit
  failed: []                    # motors known failed at start-up, left out (also: motor N failed)
  calibration_file: /var/lib/zodiaq/motors.json  # `calibrate motors` keeps polarity fixes, gains, stray fields
  monitor:                      # online failed-motor monitor (control/motor_monitor.py)
    enabled: true               # heave and yaw residuals against each motor's predicted share
    block_s: 2.0                # s, residual averaging block
    history_s: 120.0            # s, evidence kept
    settle_s: 5.0               # s, judged only this long after a step, turn, failsafe, DIRECT, mission
    beta_suspect: 0.5           # missing share of a motor's heave and yaw that makes it a suspect
    beta_dead: 0.7              # ... that declares it failed (gain below 0.3; a weak motor stays)
    explained_min: 0.5          # share of the residual's variation the dead motor's fit explains
    significance: 3.0           # standard errors of those shares
    probe_s: 4.5                # s, a suspect left out of the ft allocation to test it (same wrench)
    depth_err_m: 0.05           # m, judged only this close to the depth setpoint
    heading_err_deg: 5.0        # deg, ... and to the heading setpoint
    min_depth_m: 0.3            # m, and deeper than this (the surface takes buoyancy away)
  # Default map (hardware.md 1): motor i on HAT 0x60 + (i-1)//4, MotorKit channel (i-1)%4 + 1.
  # polarity -1 where the wiring reverses a motor (found with the motor test tool).
  wiring:
    - {motor: 1, hat_address: 0x60, channel: 1, polarity: 1}
    - {motor: 2, hat_address: 0x60, channel: 2, polarity: 1}
    - {motor: 3, hat_address: 0x60, channel: 3, polarity: 1}
    - {motor: 4, hat_address: 0x60, channel: 4, polarity: 1}
    - {motor: 5, hat_address: 0x61, channel: 1, polarity: 1}
    - {motor: 6, hat_address: 0x61, channel: 2, polarity: 1}
    - {motor: 7, hat_address: 0x61, channel: 3, polarity: 1}
    - {motor: 8, hat_address: 0x61, channel: 4, polarity: 1}
    - {motor: 9, hat_address: 0x62, channel: 1, polarity: 1}
    - {motor: 10, hat_address: 0x62, channel: 2, polarity: 1}
    - {motor: 11, hat_address: 0x62, channel: 3, polarity: 1}
    - {motor: 12, hat_address: 0x62, channel: 4, polarity: 1}

sensors:                        # hardware.md 1: one I2C bus
  i2c_bus: 1                    # /dev/i2c-1 on the Pi
  i2c_clock_hz: 50000           # Hz; what systemd/install.sh sets (the BNO055 stretches the clock)
  depth:                        # hardware.md 3
    part: MS5837-30BA           # Bar30; MS5837-02BA possible
    address: 0x76               # fixed for both models
    osr: 4096                   # oversampling; 9.0 ms per conversion
    rate_hz: 20.0               # Hz, the control rate (40 Hz: +4 % of the bus, same control)
    temperature_every: 10       # reads per temperature conversion (the water changes slowly)
    noise_m: 0.002              # m, one sample's standard deviation (30BA at OSR 4096: ~0.2 mbar)
    zero_samples: 20            # readings averaged at the surface for zero depth (1 s at 20 Hz)
    surface_pressure_pa: null   # Pa; null = average zero_samples at start-up (never assume 101300)
    zero_file: /var/lib/zodiaq/surface_pressure  # the last zero, kept for a restart under water
  imu:                          # BNO055, hardware.md 4
    address: 0x28               # 0x29 with ADR high
    rate_hz: 20.0               # Hz
    heading_source: magnetometer  # calibrated magnetometer as in the paper; or fusion
    mag_hard_iron_ut: [0.0, 0.0, 0.0]  # uT, used until `calibrate compass` has saved compass_file
    declination_deg: 0.0        # deg, east positive; 0 = heading from magnetic north
    compass_file: /var/lib/zodiaq/compass.json  # `calibrate compass` keeps its fit here
  env:                          # SHT31, hardware.md 6
    address: 0x44               # 0x45 with ADDR high
    rate_hz: 0.5                # Hz

control:                        # model.md 5: depth and heading closed loop, planar open loop
  rate_hz: 20.0                 # Hz, control tick
  sensor_timeout_s: 1.0         # s, older samples are stale; more than every sensor and tick period
  allocation: pairs             # pairs: the paper's law; ft: each motor's speed and spin, failed left out
  # Speed and braking limits of depth and heading moves are derived from the allocator's heave
  # and yaw limits for the failed set (control/controllers.py authority_limits): these shares of
  # them, against the drag and inertia above. The v/a/r/alpha keys below only cap them.
  authority_margin: 0.85        # share of the heave/yaw limit a move cruises on
  braking_margin: 0.6           # share of the force against a depth move its braking counts on
  depth:                        # speed-limited cascade with integral action
    v_max_mps: 0.06             # m/s, cap (derived: 0.0400 ft, 0.0352 pairs, all motors)
    a_max_mps2: 0.01            # m/s^2, cap (derived braking: 0.0041 ft, 0.0033 pairs)
    kp_per_s: 0.4               # 1/s, depth error -> speed
    kv_per_s: 1.0               # 1/s, speed error -> acceleration
    ki_per_s: 0.05              # 1/s, integral gain (neutral buoyancy is never exact)
    integral_limit_n: 0.06      # N, below the 0.0818 N heave limit at the cap (model.md 4)
    accel_noise_mps2: 0.001     # m/s^2, estimator: heave acceleration the model does not explain
    bias_walk_mps2: 0.001       # m/s^2 per sqrt(s), estimator: drift of that unexplained part
  heading:
    r_max_radps: 0.4            # rad/s, cap (derived: 0.275 ft, 0.145 pairs, all motors)
    alpha_max_radps2: 0.2       # rad/s^2, cap (derived braking: 0.032, both allocators)
    kp_per_s: 0.6               # 1/s, heading error -> yaw rate
    kr_per_s: 2.0               # 1/s, yaw rate error -> yaw acceleration
    ki_per_s: 0.05              # 1/s, integral gain
    integral_limit_nm: 0.003    # N m, below the 0.00647 N m yaw limit at the cap (model.md 4)
    mag_gain: 0.1               # estimator: share of each magnetometer innovation (0..1]

link:                           # Nanomodem v3, hardware.md 7
  serial_port: /dev/ttyUSB0
  baudrate: 9600                # the modem's only rate (8N1)
  address: 7                    # this robot's modem address, 0..255
  surface_address: 1            # the surface station's modem address
  key_file: /etc/zodiaq/link.key
  sequence_file: /var/lib/zodiaq/link.seq

logging:
  dir: /var/log/zodiaq
  flush_s: 1.0                  # s, longest time between flushes to the SD card
  max_file_mb: 50.0             # MB, a log file is rotated at this size
  min_free_mb: 200.0            # MB, the oldest run logs are deleted to keep this much disk free

safety:                         # failsafes; each names its cause in the status and the event log
  max_depth_m: 2.5              # m, deepest the prototype was tested (paper); also the DEPTH limit
  max_depth_margin_m: 0.2       # m, the max_depth failsafe fires deeper than max_depth_m + this
  max_hull_temp_c: 60.0         # C, inside the hull
  over_temp_s: 10.0             # s, hull at or above max_hull_temp_c this long -> over_temperature
  max_hull_rh_pct: 85.0         # %RH, inside the hull; rising humidity means a leak
  leak_rh_rise_pct: 10.0        # %RH above the start-up baseline -> leak
  leak_rh_rate_pct_per_min: 1.0 # %RH/min rise sustained for leak_rh_rate_window_s -> leak
  leak_rh_rate_window_s: 120.0  # s
  link_loss_s: 600.0            # s without a new authenticated frame -> link_loss
  endurance_s: 3000.0           # s since leaving IDLE -> endurance (surface)
  endurance_hard_s: 3600.0      # s since leaving IDLE -> motors off; more than endurance_s
  sensor_lost_s: 1.0            # s without a valid depth/IMU sample -> depth_sensor_lost/imu_lost
  loop_stall_s: 1.0             # s without a control tick -> the watchdog thread stops the motors
  surface_depth_m: 0.1          # m, SURFACE rises to this depth and holds it (and the heading it began with)
  blind_ascent_throttle: 0.5    # upward-pushing motors surfacing without depth; <= motors.cap
  blind_ascent_s: 120.0         # s, longest blind ascent before the motors stop
  max_accel_s: 120.0            # s, an accel command without a duration ends after this
  max_direct_s: 120.0           # s, DIRECT (motors command) throttles end after this unless renewed
  zero_max_age_s: 21600.0       # s (6 h), an older depth zero fails the pre-arm check
  hat_lost_action: surface      # a lost motor HAT: surface; or continue if the rest hold depth and heading

camera:                         # PiCamera through picamera2 (README: Camera); hw_sim renders the pool
  enabled: true                 # false: no camera; camera commands are NAKed UNSUPPORTED
  face: 3                       # hull face it looks out of (M1..M12, model.md 2): an upper side face,
                                # 26.6 deg above the horizon (the top face M1 sees only the surface)
  roll_deg: 0.0                 # deg, image turned about the face normal (0: image up towards body +z)
  offset_m: 0.09                # m, optical centre along the face normal from the GC (inside the face)
  hfov_deg: 102.0               # deg, horizontal field of view (Camera Module 3 Wide)
  resolution: [320, 180]        # px, video and stills (low resolution, as in the paper)
  fps: 15.0                     # 1/s, video frame rate
  exposure_us: null             # us, fixed exposure time; null = automatic
  segment_s: 60.0               # s, a recording is cut into files this long
  min_free_mb: 500.0            # MB, recording refuses to start, and stops, below this free disk
  media_dir: /var/lib/zodiaq/media  # segments (.h264 + .pts + .json) and stills (.jpg)
