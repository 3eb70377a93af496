# FCC of the UR5 of example-robot-data (the robots extra: pip install -e ".[robots]");
# makes toolbox/data/fcc_ur5.json:
#   toolbox train examples/configs/train_fcc_ur5.yaml --out runs/fcc_ur5
# Under gravity the arm falls away from most postures under a constant torque, so the data
# come from a stabilizing feedback: PD + gravity compensation (the plant's holding torque at
# the current angles) around random targets near the UR home posture, with exploration noise
# on top (docs/fcc.md, "Real arms"). Per-joint lists have one entry per joint: shoulder_pan,
# shoulder_lift, elbow, wrist_1, wrist_2, wrist_3.
plant:
  type: urdf
  dt: 0.015
  params: {robot: ur5}
data:
  excitation: feedback
  seed: 0
  n_train: 48
  n_val: 10
  n_test: 12
  duration: 10.0
  angle_center_deg: [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]   # the UR home (ur5_nominal.yaml)
  angle_limit_deg: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0]     # targets in center +-limit
  max_step_deg: 30.0
  link2_limit_deg: null
  hold_time: [0.3, 1.5]                  # s per target
  feedback_frequency: [2.5, 7.0]        # rad/s of the PD loop, drawn per target
  feedback_damping: [0.6, 1.0]
  noise_torque: [2.0, 4.0, 1.3, 0.36, 0.38, 0.025]    # N m, offset per target (1.5 M_ii rad/s^2)
  dither_torque: [1.3, 2.6, 0.85, 0.24, 0.25, 0.017]   # N m, white noise per sample (M_ii rad/s^2)
  torque_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]     # N m, the URDF's efforts
  torque_rate_limit: [20.0, 20.0, 20.0, 5.0, 5.0, 5.0]      # N m per sample
  reject_beyond_deg: 70.0
  n_substeps: 20
network:
  n_hidden: 24
  output_activation: linear
  output_form: trapezoid
training:
  seed: 0
  max_epochs: 60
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
