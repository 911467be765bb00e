# alignment_node parameters (ros2 run dov_align_ros alignment_node --ros-args --params-file config/alignment.yaml)
# and the same file for `dov-align replay --params-file`. Defaults: paper Table 1 sensors, Section 6.1 timeline.
/**:
  ros__parameters:
    # --- site (NaN: taken from the `fix` topic / the bag's fix message)
    latitude_deg: .nan
    longitude_deg: .nan
    height_m: 0.0
    gravity_model: paper_eq2          # paper_eq2 | somigliana
    # --- timeline, s
    wait_s: 0.0
    coarse_s: 180.0
    fine_s: 300.0                     # includes the reused tail of the coarse data; auto (node: .inf):
                                      #   until the end of data or the target below
    reuse_s: 120.0
    kf_interval_s: 0.1
    target_dov_sigma_arcsec: 0.0      # > 0: stop once the published DOV 1-sigma is this small (time_to_target_s)
    # --- gyro/encoder pair: encoder time offset, z-gyro scale and z drift (heading), compensated
    encoder_calibration: true         # a late (host-stamped) encoder turns the DOV by ~7"/ms otherwise
    lsq_turning_only: false           # lsq from turning samples only (robust to triad errors, 10% noisier)
    # --- Kalman filter sensor model (paper Table 1)
    gyro_drift_sigma_dph: 0.01
    gyro_arw_dpsh: 0.001
    accel_bias_sigma_ug: 100.0
    accel_bias_z_sigma_ug: 0.0        # z bias is not modulated: inseparable from the DOV
    accel_vrw_ug_rthz: 10.0
    accel_scale_diff_sigma_ppm: 0.0   # declared, inseparable on a tilted table: widens the DOV 1-sigma
    accel_z_rotation_sigma_arcsec: 0.0  # (by scale x tilt and rotation x sin(tilt))
    phi_level_sigma_arcsec: 60.0
    phi_heading_sigma_arcsec: 1800.0
    velocity_sigma_mps: 0.01
    gravity_disturbance_sigma_ugal: 0.0   # dg^n states (eqs. 71-74); e.g. 10000 (10 mGal ~ 2" of DOV)
    zero_velocity_sigma_mps: 0.0001
    # --- DOV compensation (known DOV and gravity anomaly)
    compensate_dov: false
    eta_arcsec: 0.0
    xi_arcsec: 0.0
    dg_mgal: 0.0
    dov_estimator: best               # best | kalman | lsq (best: lsq when available)
    heading_estimator: best           # best | kalman (best: x/y-gyro lsq when the table turns)
    # --- input checks
    gyro_saturation_rps: 20.0
    accel_saturation_mps2: 160.0
    gap_factor: 1.5
    max_gap_s: 5.0
    turntable_timeout_s: 12.0         # a longer turntable pause leaves its IMU samples without angle (dropped,
                                      #   counted); IMU stamp time a sample waits for a covering turntable sample
    # --- node: alignment_node only (dov-align replay uses turntable_joint and ignores the rest)
    reference_from_topic: true        # reference attitude b->n from reference/attitude (transient-local)
    reference_q_xyzw: [0.0, 0.0, 0.0, 0.0]  # or a fixed reference (x, y, z, w); all zeros: none
    site_from_fix: true               # site from the fix topic when latitude_deg/longitude_deg are NaN
    turntable_joint: turntable        # joint name in turntable/joint_states
    publish_rate_hz: 10.0             # alignment/* outputs (final values re-published once done)
    stamp_source: header              # header | receive
    finish_timeout_s: 0.0             # fallback: wall s without IMU data = end of data (0: off; the
                                      # end of data is the IMU publishers leaving)
    imu_qos_depth: 10000              # input subscription depth, 10 s at 1 kHz (start-up only)
    survey_log: ""                    # a folder: append each final result to its survey tables (the
                                      # survey.csv/.geojson of dov-align survey --out); "": off
