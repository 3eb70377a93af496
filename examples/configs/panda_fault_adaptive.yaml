# Adaptive NMPC on the Franka Panda of example-robot-data (the robots extra:
# pip install -e ".[robots]"):
# a 10 deg sine on every joint around its "ready" posture, a 50 % loss on joint 4 from 3 s.
# The fingers are locked at 0 (closed); the zero posture is outside joint 4's range [-176, -4] deg.
#   toolbox build examples/configs/panda_fault_adaptive.yaml   (compile once, with progress)
#   toolbox run examples/configs/panda_fault_adaptive.yaml
# What it shows: the momentum observer watches every joint, raises one alarm, on joint 4, and
# identifies its gain (0.50); the NMPC then plans with it. The same run without the wrapper is
# panda_fault_nominal.yaml, with a healthy and a 50 %-joint-4 scenario panda_fault_robust.yaml.
# Real-time iteration (rti, one Gauss-Newton iteration per sample), compiled: docs/robots.md
# gives the step times and the compile time against the 15 ms sample.
name: panda_fault_adaptive
duration: 10.0
plant:
  type: urdf
  params: {robot: panda}
  n_substeps: 4   # RK4 sub-steps of the simulation: within 3e-7 deg per sample of 20 (the
                  # default)
  # Franka's "ready" posture, deg [0, -45, 0, -135, 0, 90, 45] (UrdfArm.from_robot("panda").home)
  initial_state: [0.0, -0.7854, 0.0, -2.3562, 0.0, 1.5708, 0.7854,
                  0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
reference:
  type: sine
  amplitude_deg: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
  frequency_hz: [0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2]
  offset_deg: [0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0]
  phase_deg: [0.0, 180.0, 0.0, 180.0, 0.0, 180.0, 0.0]   # from the initial posture, joints in turn opposite
faults:
  - {actuator: 3, gain: 0.5, start_time: 3.0}   # 50 % loss on joint 4 from 3 s
controller:
  predictor: analytic
  analytic: {n_substeps: 1}   # one RK4 step per sample: 1e-4 deg from the plant's step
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
      actuators: [0, 1, 2, 3, 4, 5, 6]   # every joint: which one failed is not known
      # its model: one RK4 step; its gain from the lost torque: the fit to the readings
      # (the default) gives the same 0.50 here and costs 20 to 40 ms of model steps
      # (docs/robots.md; with it, fit_steps_per_sample: 4 spreads them over samples)
      diagnoser: {type: momentum, compile: true, n_substeps: 1, identification: momentum}
