# A 6,000 m dive (HEMIRE-class ROV): the recording starts in the last 300 m of the
# descent, then two 400 m lines at 50 m altitude. USBL: 6 km of water (4 s each way),
# 0.5 % of slant range = ~30 m noise, 5 % outliers; the DVL loses bottom lock for 90 s
# in the middle of the first line.
name: deep-6000m
description: 6000 m ROV dive, 5 % USBL outliers, a 90 s DVL bottom-lock loss
seed: 6000
start_utc: "2024-06-02T03:00:00Z"
origin: {lat_deg: 11.35, lon_deg: 142.20}
geoid_sep_m: 55.0
seabed: {depth_m: 6020.0, slope_north: -0.02, undulation_m: 4.0, wavelength_m: 400.0}
vehicle:
  depth_m: 5670.0
  heading_deg: 45.0
  speed_mps: 0.0
  vertical_speed_mps: 0.8
  roll_amp_deg: 1.5
  pitch_amp_deg: 1.0
legs:
  - {duration_s: 480, altitude_m: 50.0, speed_mps: 0.1}
  - {duration_s: 480, heading_deg: 90.0, speed_mps: 0.8}
  - {duration_s: 90, heading_deg: 270.0, turn: left, turn_rate_dps: 5.0}
  - {duration_s: 500, altitude_m: 40.0}
  - {duration_s: 150, speed_mps: 0.0}
ship: {mode: follow, lag_s: 120, offset_n_m: 40, offset_e_m: -60}
sensors:
  ahrs: {heading_bias_deg: -0.4, heading_drift_deg_per_h: 0.3}
  dvl: {scale_factor: 0.997, lever_arm_m: [0.9, -0.1, 0.7], mount_rpy_deg: [0.0, 0.0, 45.0],
        water_track: true, current_mps: [0.12, -0.08],
        max_altitude_m: 90.0, lock_loss: [[700.0, 790.0]]}
  depth: {noise_m: 0.1, bias_m: 0.3, lever_arm_m: [0.0, 0.0, -0.5]}
  gps: {}
  usbl: {interval_s: 4.0, processing_s: 0.8, noise_fraction: 0.005, noise_floor_m: 0.5,
         outlier_fraction: 0.05, outlier_min_m: 30.0, outlier_max_m: 120.0,
         dropout_fraction: 0.1, ship_lines: true}
