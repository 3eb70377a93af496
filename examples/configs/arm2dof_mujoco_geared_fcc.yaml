# arm2dof_mujoco_geared.yaml with an FCC network trained on the geared MuJoCo plant's own
# data (examples/configs/train_fcc_mujoco_geared.yaml; the model file in examples/models/),
# in place of the analytic predictor of arm2dof.urdf, which has no armature. docs/urdf.md,
# "MuJoCo plant", compares the two:
#   toolbox compare examples/configs/arm2dof_mujoco_geared.yaml examples/configs/arm2dof_mujoco_geared_fcc.yaml
name: arm2dof_mujoco_geared_fcc
duration: 40.0
plant:
  type: mujoco
  params: {model: ../robots/arm2dof_geared.xml, nominal: ../robots/arm2dof.urdf}
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {actuator: 0, gain: 0.5, start_time: 8.0}   # 50 % loss on tau1 from 8 s
controller:
  predictor: fcc
  fcc: {model: ../models/fcc_arm2dof_geared.json}   # relative to this file
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: true}
  nmpc:
    horizon: 15
    control_horizon: 6
    move_weights: [0.01, 0.01]
    tracking_weights: [0.07, 1.4]
    change_weights: [900.0, 900.0]
    tracking_unit: deg
    change_unit: rad
    move_max: [20.0, 20.0]         # torque bounds: the URDF's efforts (120, 60 N m)
