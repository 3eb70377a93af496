# The Franka Panda's tool centre point draws a circle of 0.10 m radius in 4 s (a vertical
# plane in front of the arm, starting and ending at rest), and joint 4 locks half-way
# round, while it moves. The lock-aware adaptive NMPC: the lock diagnoser finds the
# joint at rest that its model says should move, and the NMPC then plans with that joint
# held (the prediction model's lock mask), the six others tracking the tool's path.
# Exact state readings. Needs the robots extra (pip install -e ".[robots]").
#   toolbox run examples/configs/panda_circle_lock.yaml --out runs/panda_circle_lock
#   python examples/joint_lock_study.py      (against nominal, joints 2 and 4; docs/joint_lock.md)
name: panda_circle_lock
duration: 5.0
plant:
  type: urdf
  dt: 0.01
  params: {robot: panda}
  # Franka's "ready" posture, inside every joint limit; the tool at (0.307, 0, 0.487) m
  initial_state: [0.0, -0.7854, 0.0, -2.3562, 0.0, 1.5708, 0.7854,
                  0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
reference:
  type: circle
  frame: panda_hand_tcp
  radius_m: 0.10
  period_s: 4.0
  start_time: 0.5
  plane: yz
  phase_deg: 0.0          # the tool starts on the circle, its centre 0.10 m to the -y side
faults:
  - {type: lock, joint: 3, start_time: 2.5}   # panda_joint4, half-way round
controller:
  predictor: analytic
  analytic: {lock_mask: true, n_substeps: 1}
  optimizer: rti                  # one Gauss-Newton QP per sample (docs/concepts/optimizer.md)
  nmpc:
    horizon: 15
    control_horizon: 3
    prediction_start: measured      # exact readings; no parallel model to lag the lock
    offset_correction: false
    joint_limits: urdf
  wrappers:
    - {type: adaptive, diagnoser: lock}
