# FCC of the Franka Panda of example-robot-data (the robots extra: pip install -e ".[robots]");
# its fingers are locked at 0. Made benchmarks/data/fcc_panda.json, which is not shipped: it
# misses the accuracy bars and does not track in closed loop (docs/fcc.md, "Real arms"):
#   toolbox train examples/configs/train_fcc_panda.yaml --out runs/fcc_panda
# Data from a stabilizing feedback (PD + gravity compensation at the current angles) around
# random targets near Franka's "ready" posture (UrdfArm.from_robot("panda").home), every
# target inside the joint limits (joint 4: [-176, -4] deg, joint 6: [-1, 215] deg), with
# exploration noise on top (docs/fcc.md, "Real arms"). Per-joint lists: panda_joint1 ... 7.
plant:
  type: urdf
  dt: 0.015
  params: {robot: panda}
data:
  excitation: feedback
  seed: 0
  n_train: 48
  n_val: 10
  n_test: 12
  duration: 10.0
  angle_center_deg: [0.0, -45.0, 0.0, -125.0, 0.0, 90.0, 45.0]   # home; joint 4 10 deg inwards
  angle_limit_deg: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0]   # targets in center +-limit
  max_step_deg: 30.0
  link2_limit_deg: null
  hold_time: [0.3, 1.5]                  # s per target
  feedback_frequency: [2.5, 7.0]        # rad/s of the PD loop, drawn per target
  feedback_damping: [0.6, 1.0]
  noise_torque: [1.2, 2.3, 1.5, 1.4, 0.07, 0.08, 0.012]    # N m, offset per target (1.5 M_ii rad/s^2)
  dither_torque: [0.8, 1.5, 1.0, 1.0, 0.05, 0.05, 0.008]   # N m, white noise per sample (M_ii rad/s^2)
  torque_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]     # N m, the URDF's efforts
  torque_rate_limit: [20.0, 20.0, 20.0, 20.0, 5.0, 5.0, 5.0]   # N m per sample
  reject_beyond_deg: 60.0
  n_substeps: 20
network:
  n_hidden: 24
  output_activation: linear
  output_form: trapezoid
training:
  seed: 0
  max_epochs: 45
  lbfgs_iters: 20
  history_size: 50
  patience: 15
  rollout_steps: [15]
  rollout_epochs: [5]
  rollout_stride: [8]
validation:
  horizon: 15
  long_horizon: 1.0
  stride: 5
  figure_duration: 1.5
