# Reproduces the shipped FCC model toolbox/data/fcc_arm.json:
#   toolbox train examples/configs/train_fcc.yaml --out runs/fcc
# Every key is optional (defaults in toolbox/training/config.py); unknown keys are errors.
data:
  seed: 0
  n_train: 40              # trajectories of `duration` s each
  n_val: 8
  n_test: 8
  duration: 20.0           # s
  angle_limit_deg: [60.0, 60.0]   # targets of th1, th2 in +-limit
  max_step_deg: 80.0       # largest change of a target angle between segments
  link2_limit_deg: 75.0    # |th1 + th2| of a target (constant torque cannot hold link 2 above ~90)
  hold_time: [0.2, 1.5]    # s a target is held after the move
  move_time: [0.3, 1.0]    # s of the accelerating + braking torque steps
  kick_gain: [0.5, 1.3]    # random factor on the bang-bang torque of a move
  noise_torque: [4.0, 1.5] # N m, std of the offset on the holding torque
  torque_limit: [80.0, 30.0]  # N m
  reject_beyond_deg: 100.0 # redraw trajectories that swing beyond this
  n_substeps: 20
network:
  n_hidden: 12
  output_activation: linear
  output_form: trapezoid
training:
  seed: 0
  max_epochs: 25
  lbfgs_iters: 20
  history_size: 50
  patience: 15
  rollout_steps: [15, 67]
  rollout_epochs: [5, 130]
  rollout_stride: [6, 80]
validation:
  horizon: 15
  long_horizon: 1.0
  stride: 5
  figure_duration: 10.0
