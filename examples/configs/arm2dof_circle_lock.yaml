# The paper's 2-DOF arm: its tip draws a circle of 0.05 m radius in 2 s in the arm's
# vertical plane, and the elbow locks a quarter of the way round. With one joint left the
# tip can only move on a circle about the shoulder: the lock-aware NMPC tracks the
# nearest reachable path (examples/joint_lock_study.py reports how far it is).
#   python examples/joint_lock_study.py examples/configs/arm2dof_circle_lock.yaml --joints 0 1
name: arm2dof_circle_lock
duration: 3.0
plant:
  initial_state: [0.4, 0.6, 0.0, 0.0]
reference:
  type: circle
  frame: tip
  radius_m: 0.05
  period_s: 2.0
  start_time: 0.3
  plane: xz
  phase_deg: 180.0
faults:
  - {type: lock, joint: 1, start_time: 0.8}
controller:
  predictor: analytic
  analytic: {lock_mask: true}
  optimizer: sqp
  nmpc: {horizon: 10, control_horizon: 3, prediction_start: measured, offset_correction: false}
  wrappers:
    - {type: adaptive, diagnoser: lock}
