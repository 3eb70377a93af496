# The paper's arm simulated by MuJoCo (optional extra: pip install -e ".[mujoco]"), controlled
# by nominal NMPC whose analytic predictor integrates UrdfArm's equations of the same URDF
# (the plant's `nominal`, docs/urdf.md "MuJoCo plant"): the controller's model is no
# longer the plant's own code. Same loop as nominal_fault_sqp.yaml (Table 2 weights, SQP,
# 50 % loss on tau1 from 8 s); arm2dof_mujoco_urdf_plant.yaml is this config on the
# UrdfArm plant, for comparison:
#   toolbox compare examples/configs/arm2dof_mujoco.yaml examples/configs/arm2dof_mujoco_urdf_plant.yaml
name: arm2dof_mujoco
duration: 40.0
plant:
  type: mujoco
  params: {model: ../robots/arm2dof.urdf}   # relative to this file; nominal: the same URDF
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {actuator: 0, gain: 0.5, start_time: 8.0}   # 50 % loss on tau1 from 8 s
controller:
  predictor: analytic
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
