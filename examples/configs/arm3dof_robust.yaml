# Robust NMPC (two scenario models: healthy and 50 % elbow loss) on the upright 3-DOF URDF arm (examples/robots/arm3dof.urdf, docs/urdf.md),
# analytic predictor, Gauss-Newton SQP, 50 % loss on the elbow from 8 s.
#   toolbox run examples/configs/arm3dof_robust.yaml
# The arm stands above its joints (open-loop unstable); the reference keeps it within
# +-45 deg of upright, far from the joint limits (yaw +-180, shoulder +-200, elbow +-149 deg).
# Offset-free tracking: the disturbance observer (docs/offset_free.md). The paper's parallel
# reference model runs open loop and drifts from this unstable plant (the shoulder leaves its
# reference); here the model carries one constant input-disturbance torque per joint, estimated
# with the state by the EKF, and the prediction starts from that estimate.
# compile: false: gcc needs minutes for the 3-DOF functions on a loaded machine (docs/urdf.md);
# CasADi's virtual machine runs the 20 s in about 5 min there.
name: arm3dof_robust
duration: 20.0
plant:
  type: urdf
  params: {urdf: ../robots/arm3dof.urdf}    # relative to this file
  initial_state: [0.0, 0.3491, -0.5236, 0.0, 0.0, 0.0]   # [0, 20, -30] deg, at rest
reference:
  times: [0.0, 5.0, 10.0, 15.0]
  angles_deg: [[0.0, 20.0, -30.0], [40.0, -15.0, 35.0], [-30.0, 30.0, -20.0], [20.0, -25.0, 40.0]]
faults:
  - {actuator: 2, gain: 0.5, start_time: 8.0}   # 50 % loss on the elbow from 8 s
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
    tracking_unit: deg
    change_unit: rad
    move_max: [20.0, 20.0, 20.0]        # N m per sample; torque bounds: the URDF's efforts
    offset: disturbance_observer        # parallel_model: the paper's form
  wrappers:
    - {type: robust, scenarios: [[1.0, 1.0, 1.0], [1.0, 1.0, 0.5]]}
