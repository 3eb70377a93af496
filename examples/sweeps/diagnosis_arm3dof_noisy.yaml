# The diagnosers on the upright 3-DOF URDF arm with noisy encoders (docs/diagnosis.md): 40
# random losses (gain 0.3 to 0.9, any joint, onset 2 to 5 s), 7 s runs, encoders with
# 0.05 deg noise and the EKF estimating the velocities and the disturbance torques,
# CasADi's VM (compile: false). Nominal, the gain search, the
# momentum observer (its broken-line test, and the CUSUM), each also with the test of the
# loss signatures in the EKF's innovations.
#   toolbox sweep examples/sweeps/diagnosis_arm3dof_noisy.yaml --out runs/sweeps/diagnosis_arm3dof_noisy
base: ../configs/arm3dof_nominal.yaml
set:
  duration: 7.0
  plant.measurement:
    outputs: angles
    noise_std: [0.000872665, 0.000872665, 0.000872665]   # 0.05 deg per angle, rad
    seed: 0
  controller.estimator: {type: ekf, compile: false, velocity_noise_std: 0.02}
random:
  n: 40
  seed: 3
  uniform: {faults.0.gain: [0.3, 0.9], faults.0.start_time: [2.0, 5.0]}
  choice: {faults.0.actuator: [0, 1, 2]}
variants:
  nominal: {}
  search:
    controller.wrappers: [{type: adaptive, actuators: [0, 1, 2], compile: false}]
  momentum:
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1, 2], diagnoser: {type: momentum, compile: false}}
  momentum_cusum:
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1, 2], diagnoser: {type: momentum, test: cusum, compile: false}}
  momentum_innovation:
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1, 2], diagnoser: {type: momentum, innovation_test: true, compile: false}}
  momentum_cusum_innovation:
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1, 2], diagnoser: {type: momentum, test: cusum, innovation_test: true, compile: false}}
save: full
