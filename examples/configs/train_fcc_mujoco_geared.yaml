# FCC of the paper's arm with geared motors, trained on MuJoCo data (optional extra:
# pip install -e ".[mujoco]"):
#   toolbox train examples/configs/train_fcc_mujoco_geared.yaml --out runs/fcc_geared
# train_fcc.yaml with the MuJoCo plant examples/robots/arm2dof_geared.xml (joint armature
# 0.05 kg m^2, which the URDF cannot express; docs/urdf.md, "MuJoCo plant"), and half its
# data and a quarter of its long-rollout epochs (sized for a short training run). The
# excitation's statics come from the nominal URDF (the armature changes no static torque).
plant:
  type: mujoco
  dt: 0.015
  params: {model: ../robots/arm2dof_geared.xml, nominal: ../robots/arm2dof.urdf}
data:
  seed: 0
  n_train: 20              # trajectories of `duration` s each (half the shipped network's)
  n_val: 4
  n_test: 4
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
  # closed-loop-like moves: half of the moves take 0.15-0.35 s with torques up to
  # the NMPC's bounds, and every torque ramps by at most the NMPC's move bound per sample
  fast_fraction: 0.5
  fast_move_time: [0.15, 0.35]
  fast_torque_limit: [120.0, 60.0]
  torque_rate_limit: [20.0, 20.0]
network:
  n_hidden: 12
  output_activation: linear
  output_form: trapezoid
training:
  seed: 1                  # see docs/fcc.md: seed 0 gave a less accurate closed-loop model
  max_epochs: 25
  lbfgs_iters: 20
  history_size: 50
  patience: 15
  rollout_steps: [15, 67]
  rollout_epochs: [5, 30]   # the shipped 2-DOF network: [5, 130]
  rollout_stride: [6, 80]
validation:
  horizon: 15
  long_horizon: 1.0
  stride: 5
  figure_duration: 10.0
