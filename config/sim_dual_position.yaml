# Paper Section 6.4 with the Table 4 IMU: dual-position alignment, Table 3 case 1 DOV.
# 140 s at 0 deg, 180 deg in 10 s, 140 s at 180 deg, back in 10 s, 30 s more (330 s).
site:
  latitude_deg: 34.03
  longitude_deg: 108.76444444444444
  height_m: 0.0
attitude:
  pitch_deg: 10.0
  roll_deg: 0.0
  heading_deg: 30.0
gravity:
  model: paper_eq2
  anomaly_mgal: 0.0
dov:
  eta_arcsec: 5.0
  xi_arcsec: -10.0
time:
  rate_hz: 100.0
  duration_s: 330.0
  start_time_s: 1700000000.0
turntable:
  accel_deg_s2: 10.0
  sequence:
    - {rest_s: 140.0}
    - {move_deg: 180.0, duration_s: 10.0}
    - {rest_s: 140.0}
    - {move_deg: -180.0, duration_s: 10.0}
    - {rest_s: 30.0}
imu:
  gyro_drift_dph: [0.005, 0.005, 0.005]
  gyro_arw_dpsh: [0.0005, 0.0005, 0.0005]
  accel_bias_ug: [50.0, 50.0, 0.0]          # z bias 0: see sim_table1.yaml
  accel_vrw_ug_rthz: [5.0, 5.0, 5.0]
  gyro_scale_ppm: [0.0, 0.0, 0.0]
  accel_scale_ppm: [0.0, 0.0, 0.0]
  gyro_misalignment_arcsec: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  accel_misalignment_arcsec: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  accel_lever_arm_m: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
  encoder_noise_arcsec: 0.0
  noise: true
seed: 1
