# Robust NMPC on the UR5 of example-robot-data (the robots extra: pip install -e ".[robots]"):
# a 10 deg sine on every joint around the UR "home" posture, a 50 % loss on the elbow from 3 s.
#   toolbox run examples/configs/ur5_fault_robust.yaml
# What it shows: the paper's min-max over two scenario models, healthy and a 50 % elbow loss,
# planned every sample (two RTI solves per step): it needs to know which joint may fail. Compare
# ur5_fault_nominal.yaml (no wrapper) and ur5_fault_adaptive.yaml (the fault identified).
# On this arm the chosen scenario changes almost every sample (the two models' costs alternate)
# and the elbow's torque chatters, also before the fault: chi is about 40 times the nominal
# config's (docs/robots.md; the sqp optimizer does the same).
# Real-time iteration (rti), compiled; step and compile times in docs/robots.md.
name: ur5_fault_robust
duration: 10.0
plant:
  type: urdf
  params: {robot: ur5}
  n_substeps: 4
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
  analytic: {n_substeps: 1}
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
    - {type: robust, scenarios: [[1.0, 1.0, 1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 0.5, 1.0, 1.0, 1.0]]}
