# The diagnosers on the upright 3-DOF URDF arm with noisy encoders while every joint moves
# (docs/diagnosis.md). The step campaign (diagnosis_arm3dof_noisy.yaml) holds the arm at
# rest until 5 s, where the yaw joint, whose axis is vertical, carries no torque: a loss
# on it shows only once it moves. Here a sine on every joint (yaw +-30 deg at 0.5 Hz, the
# pitch joints +-15 and +-20 deg at 0.3 and 0.4 Hz, about the base config's posture) keeps
# every joint under torque, so that every loss is observable from its onset. 40 random
# losses (gain 0.3 to 0.9, any joint, onset 2 to 6 s), 8 s runs, encoders with 0.05 deg
# noise and the EKF estimating the velocities and the disturbance torques, compiled.
#   toolbox sweep examples/sweeps/diagnosis_arm3dof_moving.yaml --out runs/sweeps/diagnosis_arm3dof_moving
base: ../configs/arm3dof_nominal.yaml
set:
  duration: 8.0
  reference:
    type: sine
    amplitude_deg: [30.0, 15.0, 20.0]
    frequency_hz: [0.5, 0.3, 0.4]
    offset_deg: [0.0, 20.0, -30.0]     # the initial posture
    phase_deg: [0.0, 0.0, 0.0]
  plant.measurement:
    outputs: angles
    noise_std: [0.000872665, 0.000872665, 0.000872665]   # 0.05 deg per angle, rad
    seed: 0
  controller.sqp.compile: true
  controller.estimator: {type: ekf, velocity_noise_std: 0.02}
random:
  n: 40
  seed: 3
  uniform: {faults.0.gain: [0.3, 0.9], faults.0.start_time: [2.0, 6.0]}
  choice: {faults.0.actuator: [0, 1, 2]}
variants:
  nominal: {}
  search:
    controller.wrappers: [{type: adaptive, actuators: [0, 1, 2]}]
  momentum:
    controller.wrappers:
      - {type: adaptive, actuators: [0, 1, 2], diagnoser: momentum}
save: full
