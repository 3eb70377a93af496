# Adaptive NMPC on the UR5 of example-robot-data (the robots extra: pip install -e ".[robots]"):
# a 10 deg sine on every joint around the UR "home" posture, a 50 % loss on the elbow from 3 s.
#   toolbox build examples/configs/ur5_fault_adaptive.yaml   (compile once, with progress)
#   toolbox run examples/configs/ur5_fault_adaptive.yaml
# What it shows: the momentum observer watches every joint, raises one alarm, on the elbow, and
# identifies its gain (0.50); the NMPC then plans with it. The same run without the wrapper is
# ur5_fault_nominal.yaml, with a healthy and a 50 %-elbow scenario ur5_fault_robust.yaml.
# Real-time iteration (rti, one Gauss-Newton iteration per sample), compiled: docs/robots.md
# gives the step times and the compile time against the 15 ms sample.
name: ur5_fault_adaptive
duration: 10.0
plant:
  type: urdf
  params: {robot: ur5}
  n_substeps: 4   # RK4 sub-steps of the simulation: within 1e-8 deg per sample of 20 (the
                  # default)
  # the UR "home" posture, deg [0, -90, 90, -90, -90, 0], at rest
  initial_state: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
reference:
  type: sine
  amplitude_deg: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
  frequency_hz: [0.2, 0.2, 0.2, 0.2, 0.2, 0.2]
  offset_deg: [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]
  phase_deg: [0.0, 180.0, 0.0, 180.0, 0.0, 180.0]   # from the initial posture, joints in turn opposite
faults:
  - {actuator: 2, gain: 0.5, start_time: 3.0}   # 50 % loss on the elbow from 3 s
controller:
  predictor: analytic
  analytic: {n_substeps: 1}   # one RK4 step per sample: 2e-6 deg from the plant's step
  optimizer: rti
  rti: {compile: true}
  estimator: {type: ekf, compile: true}   # estimates [x, d] for the disturbance observer
  nmpc:
    horizon: 15
    control_horizon: 6
    tracking_unit: deg
    change_unit: rad
    offset: disturbance_observer
  wrappers:
    - type: adaptive
      actuators: [0, 1, 2, 3, 4, 5]     # every joint: which one failed is not known
      # its model: one RK4 step; its gain from the lost torque: the fit to the readings
      # (the default) gives the same 0.50 here and costs 20 to 40 ms of model steps
      # (docs/robots.md; with it, fit_steps_per_sample: 4 spreads them over samples)
      diagnoser: {type: momentum, compile: true, n_substeps: 1, identification: momentum}
