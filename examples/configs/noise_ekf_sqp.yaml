# Noisy encoders (0.05 deg), the EKF for the velocities, the analytic predictor and the
# Gauss-Newton SQP: the fast base of the diagnosis campaigns (docs/diagnosis.md).
name: noise_ekf_sqp
duration: 40.0
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {actuator: 0, gain: 0.5, start_time: 8.0}   # 50 % loss on tau1 from 8 s
plant:
  measurement:          # encoders only: the EKF estimates the velocities
    outputs: angles
    noise_std: [0.000872665, 0.000872665]    # 0.05 deg per angle, rad
    seed: 0
controller:
  predictor: analytic
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: true}
  estimator:
    type: ekf
    velocity_noise_std: 0.02   # rad/s per sample: follows the readings through the fault
  nmpc:
    horizon: 15
    control_horizon: 6
    move_weights: [0.01, 0.01]
    tracking_weights: [0.07, 1.4]
    change_weights: [900.0, 900.0]
    tracking_unit: deg
    change_unit: rad
    torque_min: [-120.0, -60.0]
    torque_max: [120.0, 60.0]
    move_max: [20.0, 20.0]
