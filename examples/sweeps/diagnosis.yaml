# Diagnosis campaign (docs/diagnosis.md): 40 random losses (gain 0.3 to 0.9, either joint,
# onset 3 to 16 s) on the 2-DOF arm with noisy encoders and the EKF, 20 s runs,
# nominal NMPC / adaptive with the gain search / with the momentum observer / with the
# EKF's augmented gain states, and the momentum observer on that EKF's estimate (with
# its default test, and with the CUSUM test).
#   toolbox sweep examples/sweeps/diagnosis.yaml --out runs/sweeps/diagnosis --workers 1
base: ../configs/noise_ekf_sqp.yaml
set:
  duration: 20.0
  # the base's first two steps only: a step at the end of a run would be scored by its
  # anticipation (the NMPC previews it over its horizon) and never by its tracking
  reference: {times: [0.0, 10.0], angles_deg: [[40.0, -30.0], [-20.0, 30.0]]}
random:
  n: 40
  seed: 19
  uniform: {faults.0.gain: [0.3, 0.9], faults.0.start_time: [3.0, 16.0]}
  choice: {faults.0.actuator: [0, 1]}
variants:
  nominal: {}
  search: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
  momentum: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]}
  # the momentum observer on the estimate of an EKF that also carries gain states (not
  # used for planning): its estimate is not biased by the fault it has not been told of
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
  momentum_gain_ekf_cusum:
    controller.estimator.gains: [0, 1]
    controller.estimator.plan_with_gains: false
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1], diagnoser: {type: momentum, test: cusum}}
  ekf:
    controller.estimator.gains: [0, 1]
    controller.estimator.plan_with_gains: false
    controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: ekf}]
save: full
