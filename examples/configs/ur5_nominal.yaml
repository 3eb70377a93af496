# Nominal NMPC on the UR5 of example-robot-data (the robots extra: pip install -e ".[robots]"),
# analytic predictor, Gauss-Newton SQP on CasADi's virtual machine, 50 % loss on the elbow
# from 4 s, every joint stepped. docs/robots.md.
#   toolbox run examples/configs/ur5_nominal.yaml --duration 0.5     (a short check)
# Not real time on CasADi's virtual machine (docs/robots.md gives the step times).
name: ur5_nominal
duration: 10.0
plant:
  type: urdf
  params: {robot: ur5}
  # the UR "home" posture, deg [0, -90, 90, -90, -90, 0], at rest
  initial_state: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
reference:
  times: [0.0, 5.0]
  initial_deg: [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]
  angles_deg: [[15.0, -80.0, 75.0, -100.0, -80.0, 20.0], [-10.0, -100.0, 100.0, -80.0, -95.0, -15.0]]
faults:
  - {actuator: 2, gain: 0.5, start_time: 4.0}   # 50 % loss on the elbow from 4 s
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
