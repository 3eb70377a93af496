# Validation of the diagnosis campaign (docs/diagnosis.md): diagnosis.yaml's setup on 40
# other random losses (seed 23), which no setting of the diagnosers was chosen on.
# Nominal NMPC, the adaptive one with the gain search, with the momentum observer, and
# with the momentum observer on an EKF that also carries gain states.
#   toolbox sweep examples/sweeps/diagnosis_validation.yaml --out runs/sweeps/diagnosis_validation
base: ../configs/noise_ekf_sqp.yaml
set:
  duration: 20.0
  reference: {times: [0.0, 10.0], angles_deg: [[40.0, -30.0], [-20.0, 30.0]]}
random:
  n: 40
  seed: 23
  uniform: {faults.0.gain: [0.3, 0.9], faults.0.start_time: [3.0, 16.0]}
  choice: {faults.0.actuator: [0, 1]}
variants:
  nominal: {}
  search: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
  momentum: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]}
  momentum_gain_ekf:
    controller.estimator.gains: [0, 1]
    controller.estimator.plan_with_gains: false
    controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]
  # and with the test of the loss signatures in that EKF's innovations beside it
  momentum_innovation:
    controller.estimator.gains: [0, 1]
    controller.estimator.plan_with_gains: false
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1], diagnoser: {type: momentum, innovation_test: true}}
save: full
