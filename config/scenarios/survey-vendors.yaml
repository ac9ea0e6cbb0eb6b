# survey-1000m.yaml (the same dive, seed, noise levels) with the other vendors' sensors
# (issue 14): a Kongsberg HiPAP USBL ($PSIMSSB in UTM zone 31N, after its $PSIMSNS; time
# of reception + travel time, expected accuracy = the noise added), an iXblue PHINS INS
# for attitude (Standard protocol at 20 Hz: HEHDT, ATITUD, TIME__ on UTC, STDHRP = the
# noise added, aligned; no rotation rates) and a Nortek DVL1000 (DF21 bottom track, its
# figure of merit = the noise added). bench/accuracy.py compares it with survey-1000m.
name: survey-vendors
description: 40-minute ROV survey at 1000 m, six 300 m lines; Kongsberg HiPAP + PHINS + Nortek DVL1000
seed: 1000
start_utc: "2024-06-01T09:00:00Z"
origin: {lat_deg: 42.80, lon_deg: 5.90}
geoid_sep_m: 49.2
seabed: {depth_m: 1030.0, slope_north: 0.01, slope_east: -0.005, undulation_m: 3.0,
         wavelength_m: 250.0}
vehicle:
  depth_m: 960.0
  heading_deg: 0.0
  speed_mps: 0.0
  vertical_speed_mps: 0.5
  turn_rate_dps: 3.0
  roll_amp_deg: 1.0
  pitch_amp_deg: 0.7
legs:
  - {duration_s: 180, altitude_m: 30.0, speed_mps: 0.3, heading_deg: 20}
  - survey: {lines: 6, line_length_m: 300.0, spacing_m: 30.0, heading_deg: 0.0,
             speed_mps: 1.0, side: right}
  - {duration_s: 52, speed_mps: 0.0, altitude_m: 40.0}
ship: {mode: follow, lag_s: 60, offset_n_m: -20, offset_e_m: 30, heading_deg: 350.0}
sensors:
  ahrs: {driver: phins, rate_hz: 20.0, heading_bias_deg: 0.25, heading_drift_deg_per_h: 0.2,
         heading_random_walk_deg_per_sqrt_h: 0.05}
  dvl: {driver: nortek, scale_factor: 1.004, noise_mps: 0.004, lever_arm_m: [0.8, 0.0, 0.6],
        mount_rpy_deg: [0.0, 0.0, 45.0], max_altitude_m: 90.0}
  depth: {noise_m: 0.02, bias_m: 0.05, lever_arm_m: [-0.4, 0.2, -0.2]}
  gps: {noise_m: 0.4}
  usbl: {driver: kongsberg, coordinates: "U,N", interval_s: 4.0, processing_s: 0.5,
         noise_fraction: 0.005, noise_floor_m: 0.2, outlier_fraction: 0.02,
         dropout_fraction: 0.05, transponder_lever_arm_m: [-0.5, 0.0, -1.2]}
