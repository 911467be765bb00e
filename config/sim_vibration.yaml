# Table 1 scenario (sim_table1.yaml) on a vibrating pier (pump or engine): 0.05 g of translational
# vibration at 10-50 Hz along the base axes (bounded, zero-mean displacement: 0.12 mm at 10 Hz) and
# 10" of angular vibration at 10-30 Hz. 45 Hz stays below the 50 Hz Nyquist frequency of the 100 Hz
# samples (at exactly 50 Hz every sample would land on the same phase).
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
  linear_vibration:              # acceleration amplitude along b (x right, y front, z up)
    - {axis: z, amplitude_g: 0.05, frequency_hz: 30.0}
    - {axis: x, amplitude_g: 0.05, frequency_hz: 45.0, phase_deg: 30.0}
    - {axis: y, amplitude_g: 0.05, frequency_hz: 10.0, phase_deg: 60.0}
  angular_vibration:             # Euler angles about the configured attitude
    - {axis: roll, amplitude_arcsec: 10.0, frequency_hz: 20.0}
    - {axis: pitch, amplitude_arcsec: 10.0, frequency_hz: 10.0, phase_deg: 45.0}
    - {axis: yaw, amplitude_arcsec: 10.0, frequency_hz: 30.0, phase_deg: 90.0}
  lever_arm_m: [0.0, 0.0, 0.3]
