# A small campaign on the upright 3-DOF URDF arm (docs/urdf.md): two elbow-fault
# magnitudes x nominal / robust / adaptive NMPC, analytic and FCC predictors, 12 s runs
# (reference steps at 0, 5 and 10 s, the fault at 8 s), offset-free with the
# disturbance observer (docs/offset_free.md), SQP on CasADi's VM.
#   toolbox sweep examples/sweeps/arm3dof.yaml --out runs/sweeps/arm3dof
# The URDF path of the base config resolves against the base config's folder,
# whatever the working folder.
base: ../configs/arm3dof_nominal.yaml
set:
  duration: 12.0
grid:
  faults.0.gain: [0.3, 0.6]
variants:
  nominal: {}
  robust: {controller.wrappers: [{type: robust, scenarios: [[1.0, 1.0, 1.0], [1.0, 1.0, 0.5]]}]}
  adaptive: {controller.wrappers: [{type: adaptive, actuators: [2]}]}
  nominal_fcc: {controller.predictor: fcc, controller.fcc: {model: "pretrained:arm3dof"}}
  adaptive_fcc:
    controller.predictor: fcc
    controller.fcc: {model: "pretrained:arm3dof"}
    controller.wrappers: [{type: adaptive, actuators: [2]}]
