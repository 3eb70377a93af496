# The momentum observer on the upright 3-DOF URDF arm (docs/diagnosis.md): 8 random losses
# (gain 0.3 to 0.9, any joint, onset 2 to 5 s), 7 s runs, exact readings and the EKF with
# disturbance states of the base config, CasADi's VM (compile: false).
#   toolbox sweep examples/sweeps/diagnosis_arm3dof.yaml --out runs/sweeps/diagnosis_arm3dof
base: ../configs/arm3dof_nominal.yaml
set:
  duration: 7.0
random:
  n: 8
  seed: 3
  uniform: {faults.0.gain: [0.3, 0.9], faults.0.start_time: [2.0, 5.0]}
  choice: {faults.0.actuator: [0, 1, 2]}
variants:
  momentum:
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1, 2], diagnoser: {type: momentum, compile: false}}
save: full
