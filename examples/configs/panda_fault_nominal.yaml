# Nominal NMPC on the Franka Panda of example-robot-data (the robots extra:
# pip install -e ".[robots]"):
# a 10 deg sine on every joint around its "ready" posture, a 50 % loss on joint 4 from 3 s.
# The fingers are locked at 0 (closed); the zero posture is outside joint 4's range [-176, -4] deg.
#   toolbox run examples/configs/panda_fault_nominal.yaml
# What it shows: the disturbance observer alone (no fault-tolerant wrapper) keeps tracking after
# the loss, with a larger error on joint 4 while its estimated disturbance catches up: the
# baseline for panda_fault_robust.yaml and panda_fault_adaptive.yaml (same run, same settings).
# Real-time iteration (rti), compiled; step and compile times in docs/robots.md.
name: panda_fault_nominal
duration: 10.0
plant:
  type: urdf
  params: {robot: panda}
  n_substeps: 4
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
