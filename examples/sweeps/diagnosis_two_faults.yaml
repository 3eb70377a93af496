# Two simultaneous losses (docs/diagnosis.md): one on each joint, random sizes (gain 0.3
# to 0.9) and onsets (3 to 16 s each, so in either order), noisy encoders and the
# EKF, 20 s runs; the nominal NMPC, and the adaptive one with the gain search, with the
# momentum observer, and with the momentum observer on an EKF that carries gain states.
#   toolbox sweep examples/sweeps/diagnosis_two_faults.yaml --out runs/sweeps/two_faults
base: ../configs/noise_ekf_sqp.yaml
set:
  duration: 20.0
  # the base's first two steps only (see diagnosis.yaml)
  reference: {times: [0.0, 10.0], angles_deg: [[40.0, -30.0], [-20.0, 30.0]]}
  faults:
    - {type: loss, actuator: 0, gain: 0.5, start_time: 5.0}
    - {type: loss, actuator: 1, gain: 0.5, start_time: 12.0}
random:
  n: 12
  seed: 2
  uniform:
    faults.0.gain: [0.3, 0.9]
    faults.1.gain: [0.3, 0.9]
    faults.0.start_time: [3.0, 16.0]
    faults.1.start_time: [3.0, 16.0]
variants:
  nominal: {}
  search: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
  momentum: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]}
  momentum_gain_ekf:
    controller.estimator.gains: [0, 1]
    controller.estimator.plan_with_gains: false
    controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]
  momentum_innovation:
    controller.estimator.gains: [0, 1]
    controller.estimator.plan_with_gains: false
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1], diagnoser: {type: momentum, innovation_test: true}}
save: full
