# Actuator losses beside the encoder faults (docs/diagnosis.md, Sensor faults): 12 losses
# (gain 0.3 to 0.9, either joint, onset 3 to 12 s), noisy encoders (0.05 deg) and the
# EKF, 20 s runs; the adaptive NMPC with the momentum observer alone and with the sensor
# diagnoser around it (its sensor alarms here are false).
#   toolbox sweep examples/sweeps/sensor_faults_loss.yaml --out runs/sweeps/sensor_loss --workers 1
base: ../configs/noise_ekf_sqp.yaml
set: {duration: 20.0}
random:
  n: 12
  seed: 33
  uniform: {faults.0.gain: [0.3, 0.9], faults.0.start_time: [3.0, 12.0]}
  choice: {faults.0.actuator: [0, 1]}
variants:
  momentum: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]}
  sensor: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: sensor}]}
save: metrics
