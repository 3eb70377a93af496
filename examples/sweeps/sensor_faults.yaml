# Encoder faults against actuator losses (docs/diagnosis.md, Sensor faults): 12 step
# biases of an encoder (0.2 to 1 deg, either encoder, onset 3 to 12 s), noisy encoders
# (0.05 deg) and the EKF, 20 s runs; the adaptive NMPC with the momentum observer alone
# and with the sensor diagnoser around it. The drifts and the losses are
# sensor_faults_drift.yaml and sensor_faults_loss.yaml.
#   toolbox sweep examples/sweeps/sensor_faults.yaml --out runs/sweeps/sensor_bias --workers 1
base: ../configs/noise_ekf_sqp.yaml
set:
  duration: 20.0
  faults:
    - {type: sensor_bias, sensor: 0, offset: 0.00873, start_time: 5.0}
random:
  n: 12
  seed: 31
  uniform: {faults.0.offset: [0.00349, 0.01745], faults.0.start_time: [3.0, 12.0]}   # rad
  choice: {faults.0.sensor: [0, 1]}
variants:
  momentum: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]}
  sensor: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: sensor}]}
save: metrics
