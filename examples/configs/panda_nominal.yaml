# Nominal NMPC on the Franka Panda of example-robot-data (the robots extra: pip install -e
# ".[robots]"); its fingers are locked at 0 (closed). Analytic predictor, Gauss-Newton SQP on
# CasADi's virtual machine, 50 % loss on joint 4 from 4 s, every joint stepped. docs/robots.md.
#   toolbox run examples/configs/panda_nominal.yaml --duration 0.5     (a short check)
# The zero posture is outside joint 4's range [-176, -4] deg: the arm starts at Franka's
# "ready" posture [0, -45, 0, -135, 0, 90, 45] deg (UrdfArm.from_robot("panda").home).
name: panda_nominal
duration: 10.0
plant:
  type: urdf
  params: {robot: panda}
  initial_state: [0.0, -0.7854, 0.0, -2.3562, 0.0, 1.5708, 0.7854,
                  0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
reference:
  times: [0.0, 5.0]
  initial_deg: [0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0]
  angles_deg: [[15.0, -30.0, 10.0, -120.0, 15.0, 100.0, 30.0],
               [-15.0, -55.0, -10.0, -150.0, -15.0, 80.0, 60.0]]
faults:
  - {actuator: 3, gain: 0.5, start_time: 4.0}   # 50 % loss on joint 4 from 4 s
controller:
  predictor: analytic
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: false}
  estimator: {type: ekf, compile: false}
  nmpc:
    horizon: 15
    control_horizon: 6
    tracking_unit: deg
    change_unit: rad
    offset: disturbance_observer
