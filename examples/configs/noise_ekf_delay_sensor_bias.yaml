# Quantized, noisy encoders with a bias appearing on th2, and each torque applied one
# sample late (the solve runs during the sample, as on hardware).
name: noise_ekf_delay_sensor_bias
duration: 40.0
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {type: sensor_bias, sensor: 1, offset: 0.00349, start_time: 20.0}   # 0.2 deg on th2
plant:
  measurement:
    outputs: angles
    noise_std: [0.000872665, 0.000872665]
    quantization: 0.000153398    # 2**-15 of a turn (a 15-bit encoder), rad
    seed: 1
controller:
  predictor: analytic
  optimizer: bobyqa
  estimator: {type: ekf}
  delay: one_sample
  nmpc:                 # the paper's Table 2 with the tuned lambda_d (presets.PRESETS["tuned"])
    horizon: 15
    control_horizon: 6
    move_weights: [0.01, 0.01]
    tracking_weights: [0.07, 1.4]
    change_weights: [9000.0, 9000.0]
    tracking_unit: deg
    change_unit: rad
    torque_min: [-120.0, -60.0]
    torque_max: [120.0, 60.0]
    move_max: [20.0, 20.0]
