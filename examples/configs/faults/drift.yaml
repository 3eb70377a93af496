# Incipient fault: tau1's effectiveness drifts linearly from 100 % to 30 % between 8 and 18 s.
# Nominal NMPC (paper Table 2 with the tuned lambda_d), analytic predictor, Gauss-Newton SQP.
# Add 'wrappers: [{type: robust}]' or '[{type: adaptive}]' under controller for the
# fault-tolerant variants (docs/faults.md compares the three).
name: fault_drift
duration: 40.0
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {type: drift, actuator: 0, gain: 0.3, start_time: 8.0, duration: 10.0}
controller:
  predictor: analytic
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: true}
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
