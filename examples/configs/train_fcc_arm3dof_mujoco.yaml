# FCC of the upright 3-DOF arm trained on MuJoCo data (optional extra: pip install -e ".[mujoco]"):
#   toolbox train examples/configs/train_fcc_arm3dof_mujoco.yaml --out runs/fcc3_mujoco
# train_fcc_arm3dof.yaml with the MuJoCo plant (docs/urdf.md, "MuJoCo plant"): the trajectories
# are MuJoCo's; the PD + gravity compensation that excites the arm uses the nominal UrdfArm's
# statics (rhs_symbolic). MuJoCo's arm3dof equals UrdfArm's to 1e-14, so these data equal
# train_fcc_arm3dof.yaml's to about that: give `model` an MJCF file (with `nominal` the URDF)
# to learn dynamics that the URDF does not describe.
plant:
  type: mujoco
  dt: 0.015
  params: {model: ../robots/arm3dof.urdf}   # relative to this file; nominal: the same URDF
data:
  excitation: feedback
  seed: 0
  n_train: 24
  n_val: 6
  n_test: 6
  duration: 20.0
  angle_limit_deg: [90.0, 60.0, 70.0]    # targets in +-limit around upright
  angle_center_deg: [0.0, 0.0, 0.0]
  max_step_deg: 80.0
  link2_limit_deg: null                  # the paper's planar-arm bound; not for this arm
  hold_time: [0.3, 1.5]                  # s per target
  feedback_frequency: [3.0, 10.0]        # rad/s of the PD loop, drawn per target
  feedback_damping: [0.4, 1.0]
  noise_torque: [2.0, 4.0, 1.5]          # N m, offset per target
  dither_torque: [1.0, 2.0, 0.7]         # N m, white noise per sample
  torque_limit: [40.0, 80.0, 30.0]       # N m, the URDF's efforts
  torque_rate_limit: [20.0, 20.0, 20.0]  # N m per sample, the NMPC's move bound
  reject_beyond_deg: 120.0
  n_substeps: 20
network:
  n_hidden: 16
  output_activation: linear
  output_form: trapezoid
training:
  seed: 0
  max_epochs: 15
  lbfgs_iters: 20
  history_size: 50
  patience: 15
  rollout_steps: [15, 40]
  rollout_epochs: [4, 30]
  rollout_stride: [8, 80]
validation:
  horizon: 15
  long_horizon: 0.5
  stride: 5
  figure_duration: 1.5                    # s: the free run of an unstable arm diverges
