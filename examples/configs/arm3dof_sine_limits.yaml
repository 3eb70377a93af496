# A sine on each joint of the upright 3-DOF URDF arm (examples/robots/arm3dof.urdf), with the
# joint limits tightened so that they bind: the shoulder's sine swings 30 deg either side of
# upright but may not pass +-20 deg, and the base yaw may not turn faster than 45 deg/s (its
# sine peaks at 63 deg/s). The NMPC keeps them as soft constraints (an exact penalty on a
# slack per limit and prediction step), solved by the Gauss-Newton SQP with a QP on CasADi's
# conic plugins (docs/trajectories.md).
#   toolbox run examples/configs/arm3dof_sine_limits.yaml
# Offset-free tracking with the disturbance observer and the EKF, as arm3dof_nominal.yaml;
# compile: false (gcc needs minutes for the 3-DOF functions on a loaded machine).
name: arm3dof_sine_limits
duration: 8.0
plant:
  type: urdf
  params: {urdf: ../robots/arm3dof.urdf}    # relative to this file
reference:
  type: sine
  amplitude_deg: [40.0, 30.0, 30.0]
  frequency_hz: [0.25, 0.25, 0.5]
  offset_deg: [0.0, 0.0, -20.0]
  phase_deg: [0.0, 0.0, 0.0]
controller:
  predictor: analytic
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: false}
  estimator: {type: ekf, compile: false}   # estimates [x, d]; full, exact state readings
  nmpc:
    horizon: 15
    control_horizon: 6
    move_weights: [0.01, 0.01, 0.01]
    tracking_weights: [1.0, 1.0, 1.0]
    change_weights: [900.0, 900.0, 900.0]
    velocity_weights: [0.01, 0.01, 0.01]
    tracking_unit: deg
    change_unit: rad
    move_max: [20.0, 20.0, 20.0]        # N m per sample; torque bounds: the URDF's efforts
    offset: disturbance_observer
    joint_limits: {lower_deg: [-.inf, -20.0, -.inf], upper_deg: [.inf, 20.0, .inf]}   # .inf: none
    velocity_limits: {max_deg_s: [45.0, .inf, .inf]}
    limit_weight: 1000.0
