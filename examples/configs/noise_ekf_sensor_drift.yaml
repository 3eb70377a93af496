# Sensor fault: th1's encoder drifts by 0.025 deg/s from 10 s on (0.75 deg off at 40 s);
# angle readings with 0.05 deg noise, the EKF estimates the state. Nominal NMPC (paper
# Table 2 with the tuned lambda_d), analytic predictor, Gauss-Newton SQP.
# The controller tracks the reading, not the angle: the true th1 ends about the drift away
# from its reference (docs/faults.md, sensor faults).
name: fault_sensor_drift
duration: 40.0
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {type: sensor_drift, sensor: 0, rate: 0.000436332, start_time: 10.0}   # rad/s
plant:
  measurement:
    outputs: angles
    noise_std: [0.000872665, 0.000872665]   # 0.05 deg
    seed: 0
controller:
  predictor: analytic
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: true}
  estimator: {type: ekf}
  nmpc:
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
