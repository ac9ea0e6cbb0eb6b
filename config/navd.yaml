# navd configuration: a complete, commented example.
#
# Validate with:   navd check-config /etc/navd/navd.yaml     (prints "ok", exit 0)
# Run with:        navd run -c /etc/navd/navd.yaml
#
# Every key is checked: an unknown key, a wrong type, a missing key or an impossible
# value gives ONE message with this file's name, the line and the key path.
#
# YAML 1.1 traps (PyYAML): an unquoted no/yes/on/off is a boolean, 010 is octal 8,
# 12:30 is the base-60 number 750, 1e3 is a *string* (write 1.0e3). navd rejects each
# of them with a message; quote strings such as parity ("N") when in doubt.
# Units are in the key names: _s seconds, _m metres, _deg degrees, _hz hertz.

vehicle:
  name: rov1                # put in every JSON datagram as "source"
  usbl_beacon_id: 3         # this vehicle's Posidonia beacon in $PTSAG (0 = the ship)
  geoid_sep_m: 0.0          # geoid separation (m) used when no GGA gives one
  kind: underwater          # underwater, or surface (a boat, an ASV: its depth is the surface)

# Sensor ports. The key (dvl, imu, ...) names the sensor in logs, status and captures.
#   url:        a device (/dev/ttyUSB0, prefer /dev/serial/by-id/...), or a pyserial URL:
#               socket://host:port (serial device server), rfc2217://host:port
#   driver:     rdi_pd0, rdi_pd6, nortek, nortek_nmea, waterlinked, waterlinked_json,
#               xsens_mtdata2, phins, paroscientific, valeport, nmea, posidonia, kongsberg,
#               sonardyne
#   options:    driver options (see the driver's docstring); unknown ones are rejected
#   serial:     baud, parity (N E O M S), stopbits (1 1.5 2), bytesize (5-8), rtscts,
#               xonxoff, exclusive (flock the device, default true)
#   latency_s:  transport + sensor output latency (s): t_valid = t_rx - latency_s for
#               protocols without their own clock (t_rx stays the arrival time)
#   timeout_s:  the sensor is "stale" after this long without a decoded message
#   mounting:   lever_arm_m [x fwd, y stbd, z down] from the vehicle reference point (m),
#               rotation_deg [roll, pitch, yaw] sensor relative to body (deg, Z-Y-X)
#   enabled:    false keeps the entry but does not open the port
#   poll:       true: read on the daemon's shared tick (daemon.poll_interval_s) instead of
#               on arrival, so fewer wake-ups (less CPU), but chunks stamped up to one tick
#               late; for the IMU on its sample clock, depth, the ship's GGA; never the DVL
#               or USBL (docs/daemon.md, Polled ports). Default false.
ports:
  dvl:
    url: /dev/serial/by-id/usb-FTDI_FT232R_USB_UART_DVL-if00-port0
    driver: rdi_pd0
    options:
      clock: sensor         # t_valid from the ensemble's RTC ("rx": from arrival)
      # rtc_offset_s: 0.0   # RTC + this = UTC: an RDI clock set to local time (WinRiver);
      #                     # `navd import` finds it from the GGA a PD0 file carries
      # max_ensemble_bytes: 65535  # longer ensemble lengths are refused (resync)
    serial: {baud: 115200, parity: "N", stopbits: 1, bytesize: 8}
    latency_s: 0.0
    timeout_s: 2.0
    mounting:
      lever_arm_m: [0.45, 0.0, 0.30]
      # sensor -> body; a down-looking RDI head, beam 3 forward, instrument-frame
      # output: (180, 0, 90); ship-frame output: only the residual misalignment
      rotation_deg: [180.0, 0.0, 90.0]

  # --- other DVLs: replace the dvl: entry above with one of these -----------------------
  # Nortek DVL1000 / DVL500, binary DF21 bottom-track output (docs/protocols.md, Nortek)
  # dvl:
  #   url: /dev/serial/by-id/usb-FTDI_FT232R_USB_UART_NORTEK-if00-port0
  #   driver: nortek
  #   options:
  #     clock: rx                 # t_valid = t_rx + DT2 (echo -> output, in the record) - latency_s;
  #                               # "sensor": the record's own date/time (only if its clock is UTC)
  #     min_sound_speed_mps: 1300.0   # outside these, the velocity is refused (not flagged):
  #     max_sound_speed_mps: 1700.0   # velocities and ranges scale with the sound speed used
  #     max_data_bytes: 2048      # the largest record accepted (a DF21 record is 212 bytes)
  #   serial: {baud: 115200}
  #   latency_s: 0.0              # the transport only: DT2 carries the DVL's own delay
  #   timeout_s: 2.0
  #   mounting:
  #     lever_arm_m: [0.45, 0.0, 0.30]
  #     rotation_deg: [0.0, 0.0, 0.0]   # down-looking, X arrow forward: XYZ = body axes
  #   (its NMEA output instead, $PNORBT7/9 and $PNORWT7/9: driver: nortek_nmea, the same
  #   options but max_data_bytes, plus require_checksum)
  #
  # Water Linked DVL A50 / A125 on its serial port (wrz / wrp reports, CRC-8)
  # dvl:
  #   url: /dev/serial/by-id/usb-FTDI_FT232R_USB_UART_A50-if00-port0
  #   driver: waterlinked
  #   options:
  #     clock: rx                 # t_valid = t_rx - latency_s - (time_of_transmission -
  #                               # time_of_validity); "sensor": time_of_validity (NTP-set clock)
  #     heading_offset_deg: null  # its yaw is relative to the dead-reckoning reset: give the
  #                               # true heading of its x axis at the reset to get a heading
  #   serial: {baud: 115200}
  #   timeout_s: 2.0
  #   mounting:
  #     lever_arm_m: [0.30, 0.0, 0.25]
  #     rotation_deg: [0.0, 0.0, 0.0]   # only what is left after its own mounting rotation offset
  #
  # ... or over Ethernet, its TCP JSON reports (port 16171) through a socket:// URL
  # dvl:
  #   url: socket://192.168.2.95:16171
  #   driver: waterlinked_json
  #   options: {clock: rx}        # same options as waterlinked
  #   timeout_s: 2.0
  #   mounting:
  #     lever_arm_m: [0.30, 0.0, 0.25]

  imu:
    url: /dev/serial/by-id/usb-Xsens_MTi-300-if00
    driver: xsens_mtdata2
    options:
      clock: sample_time_fine   # the MT's own sample clock: no UART read jitter (needs SampleTimeFine output)
    poll: true                  # 100 Hz: read on the tick; its sample clock keeps the time
    serial: {baud: 921600, parity: "N", stopbits: 1, bytesize: 8}
    latency_s: 0.002
    timeout_s: 0.5
    mounting:
      lever_arm_m: [0.0, 0.0, 0.0]
      rotation_deg: [0.0, 0.0, 0.0]

  # An iXblue PHINS / Octans / ROVINS INS instead, "Standard" output protocol ($HEHDT +
  # $PIXSE,ATITUD, STDHRP, TIME__, ALGSTS, STATUS, HT_STS, ...): one sample per cycle,
  # with the INS's heading/roll/pitch sigmas and "aligning" while ALGSTS says so.
  # imu:
  #   url: socket://192.168.1.22:4003
  #   driver: phins
  #   options:
  #     cycle_end: HT_STS     # the cycle's last sentence: the sample goes out on it
  #                           # (ATITUD: lowest latency, sigmas/status from the cycle before)
  #     time_source: auto     # TIME__ when STATUS says the INS has UTC; sensor | rx
  #   serial: {baud: 115200}
  #   latency_s: 0.005        # used when TIME__ is not (no UTC on the INS)
  #   timeout_s: 1.0

  depth:
    url: /dev/serial/by-id/usb-Paroscientific_8CDP-if00
    driver: paroscientific
    options:
      unit: psi             # the gauge's pressure unit (its UN setting); plain *0001<p>
                            # replies and the 8CB's *0001P4=<p>,<temperature> both decode
      latitude_deg: 43.0    # for the pressure -> depth conversion (UNESCO 1983)
      atmospheric_dbar: 10.1325   # subtracted from absolute readings
      full_scale_dbar: 2000.0     # the datasheet's: its accuracy_fraction (0.01 %) of it
                                  # is each depth's sigma (0.2 m here), not depth_sigma_m
    serial: {baud: 9600, parity: "N", stopbits: 1, bytesize: 8}
    latency_s: 0.05
    timeout_s: 3.0
    mounting:
      lever_arm_m: [-0.20, 0.10, -0.15]

  gps:                      # the ship's DGPS, e.g. via the tether's device server
    url: socket://192.168.1.20:4001
    driver: nmea
    poll: true              # GGA/RMC carry their UTC time: a late read does not shift t_valid
    serial: {baud: 4800}
    latency_s: 0.1
    timeout_s: 5.0
    # options: {antenna: ship}   # ship (default) or vehicle: the vehicle's own GNSS receiver
    #                            # (an AUV or glider at the surface), fused as position fixes
    #                            # (filter.vehicle_gnss); its mounting lever_arm_m = the antenna

  usbl:                     # iXblue Posidonia / GAPS $PTSAG telegrams from the ship
    url: socket://192.168.1.21:4002
    driver: posidonia
    latency_s: 0.0          # PTSAG carries its own UTC time of validity
    timeout_s: 15.0
    mounting:
      lever_arm_m: [0.0, 0.0, -0.50]   # the vehicle's beacon

  # A Kongsberg HiPAP / HPR / APOS USBL instead ($PSIMSNS + $PSIMSSB): t_valid = the
  # sentence's reception time - its travel time (additional info T), the date from the
  # receive time; usbl_beacon_id is the transponder code's number (M17 -> 17).
  # usbl:
  #   url: socket://192.168.1.21:4002
  #   driver: kongsberg
  #   options:
  #     utm_zone: 31          # for the U (UTM) coordinate system: as set on the APOS
  #     utm_hemisphere: "N"
  #     beacon_ids: {M17: 17, B17: 117}   # where two channels' codes share a number
  #     time_source: sensor   # rx: the APOS clock is not on UTC
  #     require_checksum: true
  #   latency_s: 0.0
  #   timeout_s: 15.0

  # A Sonardyne Ranger 2 USBL instead ($PSONLLD, $PSONALL): beacon names map to ids.
  # usbl:
  #   url: socket://192.168.1.21:4002
  #   driver: sonardyne
  #   options:
  #     beacon_ids: {"ROV 2401": 3}   # default: the name's trailing number
  #     ship_name: "Ship 1"   # the vessel's name in Ranger 2: beacon 0
  #     utm_zone: 30          # the grid of $PSONALL (without it only $PSONLLD is used)
  #     utm_hemisphere: "N"
  #   latency_s: 0.0
  #   timeout_s: 15.0

outputs:
  max_rate_hz: 10.0         # default cap per target (solutions per second)
  status_interval_s: 1.0    # the JSON status datagram period
  targets:
    # NMEA GGA/RMC/ZDA to the survey computer, UDP unicast
    - name: survey
      format: nmea
      transport: udp
      host: 192.168.1.50
      port: 5000
      sentences: [GGA, RMC, ZDA]
      talker: IN            # integrated navigation; GP for displays that insist
      max_rate_hz: 5.0
    # the same on the subnet broadcast address
    - name: bridge
      format: nmea
      transport: udp
      host: 192.168.1.255
      port: 5001
      broadcast: true
      max_rate_hz: 1.0
    # multicast to a group, one hop
    - name: mcast
      format: nmea
      transport: udp
      host: 239.192.0.1
      port: 5002
      multicast_ttl: 1
    # NMEA over TCP for any number of clients (10110 is the NMEA-over-IP convention),
    # set up for gpsd (gpsd -n tcp://THIS-HOST:10110) and the displays behind it
    # (docs/nmea-output.md, "gpsd"): RMC for the date, GST for the sigmas; gpsd's eph is
    # 19 x HDOP, so HDOP = DRMS / 9.5 with 2 decimals makes eph navd's 2 x DRMS (95 %);
    # no GGA without a position (gpsd 3.22 would report "no fix" after every later GGA)
    - name: tcp
      format: nmea
      transport: tcp_server
      bind: 0.0.0.0
      port: 10110
      sentences: [GGA, RMC, GST]
      hdop_scale_m: 9.5
      hdop_decimals: 2
      no_fix_gga: false
    # a serial NMEA repeater for the pilot's display
    - name: pilot
      format: nmea
      transport: serial
      url: /dev/ttyS1
      baud: 4800
      sentences: [GGA, RMC]
      max_rate_hz: 1.0
    # navd's position as a target (docs/nmea-output.md, "navd's position as a target"): for
    # OpenCPN a radar target beside its own ship (TTM: range and bearing from the ship's
    # GNSS antenna; TLL: the position); PSIMSSB / PTSAG, PTSAQ for a survey package's
    # HiPAP / Posidonia input; VDM an AIS report (pyais: the ais extra) with target.mmsi.
    # No GGA is added to such a list: a chart plotter would take it for its own ship
    - name: chart
      format: nmea
      transport: udp
      host: 192.168.1.50
      port: 10112
      sentences: [TTM, TLL]
      max_rate_hz: 1.0
      target:
        label: ROV1         # the target's name (default: vehicle.name)
        number: 1           # TTM / TLL target number
        # mmsi: 982571234   # VDM: 98MIDxxxx, a craft of its parent ship (ITU-R M.585)
        # tp_code: B01      # PSIMSSB transponder code; coordinates: "U,N" (UTM), "C,N", ...
        # utm_zone: 31      # PSIMSSB U,N: the survey project's grid
        # beacon_id: 1      # PTSAG / PTSAQ beacon
    # UDP JSON: one datagram per solution + the status report (docs/json-output.md)
    - name: topside
      format: json
      transport: udp
      host: 192.168.1.50
      port: 5010
      status: true
    # the same on this computer, served over TCP: `navd status` (the live view) connects
    # here, any number of views at once (docs/json-output.md, "navd status")
    - name: local
      format: json
      transport: tcp_server
      bind: 127.0.0.1
      port: 10111
      status: true
      max_rate_hz: 2.0

capture:
  enabled: true
  directory: /var/lib/navd/captures   # one sub-directory per segment
  flush_interval_s: 0.1     # at most 0.1: kill -9 loses nothing flushed
  fsync_interval_s: 1.0     # against power loss (0 = never)
  rotate_size_mb: 512       # new capture directory after this size ...
  rotate_interval_s: 3600   # ... or this duration

# Tracker and fusion filter. Every key is optional; the values below are the defaults.
filter:
  kind: fusion              # fusion (Kalman filter, every sensor) or dead_reckoning (the paper)
  # USBL fixes: a fix that reports its own error ellipse ($PTSAQ, $PSIMSSB, $PSONLLD) is
  # weighed with it (usbl_sigma_source: fix); else, per horizontal axis,
  # hypot(floor, fraction x slant range from the ship's transducer) (model: linear = the sum)
  usbl_sigma_floor_m: 1.0
  usbl_sigma_slant_frac: 0.005   # 0.5 % of slant range (Posidonia spec, in good conditions)
  usbl_sigma_model: hypot        # hypot or linear
  usbl_sigma_source: fix         # fix (its own ellipse when reported, else the model) or model
  usbl_sigma_min_m: 0.01         # no fix weighed better than this (the telegram's resolution)
  usbl_gate_chi2: 13.82          # chi-square gate on a fix's NIS, 2 dof: 13.82 = 99.9 %
  usbl_likelihood: mixture       # inside the gate: mixture (good or outlier), huber, gaussian
  usbl_outlier_prob: 0.03        # mixture: prior probability of an outlier
  usbl_outlier_sigma_m: 50.0     # mixture: an outlier's spread per axis
  usbl_huber_k: 2.5              # huber: fixes beyond 2.5 sigma down-weighted; 0 = off
  init_confirm: true             # start on a fix once a later one agrees with it (not on an outlier)
  reacquire_after: 5             # this many consistent rejected fixes -> reset on the fixes
  reacquire_window_s: 120.0
  depth_sigma_m: 0.05
  depth_gate_chi2: 25.0
  dvl_sigma_mps: 0.01            # DVL velocity white noise per axis
  dvl_vertical_sigma_mps: 0.02   # the DVL's vertical velocity's further noise (misalignment, heave)
  dvl_vertical_scale: false      # the depth teaches the DVL scale via the vertical (an aligned DVL only)
  heading_sigma_deg: 0.2         # AHRS heading white noise (an INS's own sigma replaces it)
  dvl_scale0: 1.0                # initial DVL scale factor (true/measured), from a calibration
  scale_sigma0: 0.01             # initial DVL scale-factor uncertainty (1 %; 0 = not estimated)
  scale_rw_per_sqrt_s: 1.0e-6
  calibration_baseline_m: 20.0   # fixes correct scale and heading bias once they span this far
  heading_bias0_deg: 0.0         # initial heading bias (AHRS - true), from a calibration
  heading_bias_sigma0_deg: 3.0   # initial heading (alignment) bias uncertainty
  heading_bias_rw_deg_per_sqrt_s: 1.0e-3
  heading_drift_sigma0_deg_per_h: 0.5        # the AHRS heading's linear drift, a state
  heading_drift_rw_deg_per_h_per_sqrt_s: 0.0
  coast_accel_mps2: 0.02         # no valid DVL: constant velocity, random walk in acceleration
  coast_vel_sigma0_mps: 0.5      # velocity uncertainty when coasting starts with no DVL yet
  coast_vz_mps: 0.05             # while coasting the vertical follows the depth rate
  water_track: true              # bottom lock lost: coast on the DVL's water track + current
  water_sigma_mps: 0.01          # water-track white noise per axis
  current_sigma0_mps: 0.15       # the current (a state): its prior, per axis
  current_rw_mps_per_sqrt_s: 0.002  # the current's random walk
  current_bleed_s: 60.0          # the position a current measured at the bottom corrects: shown bled in, not as a step
  current_gate_chi2: 13.82       # gate on each ping's bottom minus water track
  dvl_start_gap_s: 5.0           # the first DVL sample up to this long after the start fix is dead-reckoned back to it
  dvl_absent_s: 1.0              # no DVL sample for this long: coast on the IMU's clock
  depth_rate_window_s: 2.0
  depth_reacquire_after: 20      # consecutive rejected depth samples -> reset on the gauge
  # no attitude port (or it is stale): the DVL's own heading/pitch/roll (PD0 variable leader)
  dvl_attitude: true
  dvl_attitude_heading_sigma_deg: 2.0    # its compass's white noise
  dvl_attitude_heading_offset_deg: 0.0   # + its alignment on the vehicle (deg)
  dvl_attitude_heading_bias_sigma0_deg: 8.0  # a compass's heading bias prior (deviation, mounting)
  # magnetic north: a compass heading gets the declination (World Magnetic Model, pygeomag,
  # at the first position and date; or magnetic_declination_deg, east +)
  dvl_heading_reference: auto    # auto (magnetic unless the PD0 says EB / EZ), magnetic, true_north
  imu_heading_reference: true_north  # (gyro, INS, AHRS set up) or magnetic (on its magnetometers)
  magnetic_declination_deg: null # null: the WMM's
  # the vehicle's own GNSS (an nmea port with options: {antenna: vehicle}) as fixes
  vehicle_gnss: true
  gnss_uere_m: 1.5               # without a GST: sigma per axis = HDOP x this
  gnss_uere_rtk_fixed_m: 0.02    # the same for RTK fixed (GGA quality 4)
  gnss_uere_rtk_float_m: 0.5     # the same for RTK float (GGA quality 5)
  gnss_max_depth_m: 0.5          # refused while a depth GAUGE says deeper (never an integrated depth)
  wave_sigma_m: 0.3              # the surface a GNSS fix (no gauge) or a surface vehicle observes
  gnss_gate_chi2: 13.82
  history_s: 30.0                # how late a fix may arrive and still be applied at its time
  max_fix_lead_s: 1.0            # a fix stamped this far after its arrival: clocks disagree, refused
  time_of_validity: true
  fused_timeout_s: 60.0          # mode "fused" this long after the last accepted fix
  fused_coasting_s: 5.0          # ... and this long without a DVL velocity (docs/modes.md)
  absolute_fixes: fuse           # fuse, or start_only: dead reckoning, fixes logged with residuals
  noise_adapt: true              # each sensor's noise estimated online from its innovations
  noise_scale_min: 1.0           # ... bounded to this (1: only ever noisier than configured) ...
  noise_scale_max: 10.0          # ... and this many times the configured sigma
  record_for_smoother: false     # replay --smooth turns it on; never on the vehicle
  usbl_transducer_lever_m: [0.0, 0.0, 0.0]  # USBL array from the GNSS antenna, ship fwd/stbd/down
  max_fix_records: 2000
  # plausibility: well-formed but absurd messages are refused, counted by reason
  max_time_skew_s: 600.0         # sensor time this far from arrival (a clock in 1980)
  dvl_max_speed_mps: 10.0
  depth_min_m: -10.0
  depth_max_m: 11500.0
  usbl_max_range_m: 15000.0      # vehicle fix this far from the ship
  max_dvl_gap_s: 2.0             # dead_reckoning only: longest DVL gap integrated across

logging:
  level: info               # debug info warning error critical
  json: null                # null: JSON under systemd / when not a TTY
  stats_interval_s: 10.0    # one stats line per sensor

daemon:
  queue_size: 4096          # decoders -> tracker; overflow is counted, never blocks
  poll_interval_s: 0.1      # the tick of the ports with poll: true
