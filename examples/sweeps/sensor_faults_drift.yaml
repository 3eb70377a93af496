# Encoder drifts (docs/diagnosis.md, Sensor faults): 12 drifts of an encoder (0.05 to
# 0.5 deg/s, either encoder, onset 3 to 12 s), noisy encoders (0.05 deg) and the EKF,
# 20 s runs; the adaptive NMPC with the momentum observer alone and with the sensor
# diagnoser around it.
#   toolbox sweep examples/sweeps/sensor_faults_drift.yaml --out runs/sweeps/sensor_drift --workers 1
base: ../configs/noise_ekf_sqp.yaml
set:
  duration: 20.0
  faults:
    - {type: sensor_drift, sensor: 0, rate: 0.00175, start_time: 5.0}
random:
  n: 12
  seed: 32
  uniform: {faults.0.rate: [0.000873, 0.00873], faults.0.start_time: [3.0, 12.0]}   # rad/s
  choice: {faults.0.sensor: [0, 1]}
variants:
  momentum: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: momentum}]}
  sensor: {controller.wrappers: [{type: adaptive, actuators: [0, 1], diagnoser: sensor}]}
save: metrics
