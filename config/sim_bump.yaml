# Table 1 scenario (sim_table1.yaml) with a bump: at 200 s (mid-rotation) the base turns by 30" within
# 0.5 s (a smooth C2 ramp) and stays there. The reference attitude is the base's attitude before it.
site:
  latitude_deg: 34.03
  longitude_deg: 108.76444444444444
  height_m: 0.0
attitude:            # base b (right-front-up) in ENU: C_b^n = Rz(-heading) Rx(pitch) Ry(roll)
  pitch_deg: 10.0
  roll_deg: 0.0
  heading_deg: 30.0
gravity:
  model: paper_eq2   # paper_eq2 | somigliana (closed-form WGS-84, minus 3.086e-6 h)
  anomaly_mgal: 0.0  # Delta g, paper eq. 3
dov:
  eta_arcsec: 5.0    # east-west, geodetic sign (see ../shared/spec/interfaces.md)
  xi_arcsec: 18.0    # north-south
time:
  rate_hz: 100.0
  duration_s: 360.0
  start_time_s: 1700000000.0   # stamp of sample 0 (epoch seconds)
turntable:
  accel_deg_s2: 12.0           # finite angular acceleration of every move
  sequence:
    - {rest_s: 60.0}
    - {move_deg: 3600.0, duration_s: 300.0}
imu:
  gyro_drift_dph: [0.01, 0.01, 0.01]        # constant drift, deg/h
  gyro_arw_dpsh: [0.001, 0.001, 0.001]      # angle random walk, deg/sqrt(h)
  # Table 1 gives 100 ug. The z bias is set to 0 here: it is not modulated by rotation about z and,
  # with the 10 deg base tilt, leaks into the DOV as nabla_z sin(tilt)/g (3.6" for 100 ug).
  # `dov-align experiment table2` runs both z = 0 and z = 100 ug.
  accel_bias_ug: [100.0, 100.0, 0.0]
  accel_vrw_ug_rthz: [10.0, 10.0, 10.0]     # velocity random walk, ug/sqrt(Hz)
  gyro_scale_ppm: [0.0, 0.0, 0.0]
  accel_scale_ppm: [0.0, 0.0, 0.0]
  gyro_misalignment_arcsec: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # [xy, xz, yx, yz, zx, zy]
  accel_misalignment_arcsec: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  accel_lever_arm_m: [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # size effect, per axis in p
  encoder_noise_arcsec: 0.0
  noise: true                               # false: ARW/VRW/encoder noise off (biases stay)
seed: 1
motion:
  bumps:
    - {time_s: 200.0, duration_s: 0.5, rotation_arcsec: [20.0, -10.0, 20.0]}   # rotation vector in b, |.| = 30"
  lever_arm_m: [0.0, 0.0, 0.5]
