# Sensor fault diagnosis: th1's encoder drifts by 0.3 deg/s from 12 s on; angle readings
# with 0.05 deg noise, the EKF estimates the state. The adaptive NMPC's diagnoser is
# `sensor`: the momentum observer for actuator losses and a GLR test on the EKF's
# innovations that tells an encoder's bias or drift from a loss (docs/diagnosis.md,
# Sensor faults). It raises {type: sensor_alarm, sensor: 0, ...} and no fault alarm,
# and the NMPC keeps planning with healthy gains.
name: noise_ekf_sensor_faults
duration: 20.0
reference:
  times: [0.0, 10.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0]]
faults:
  - {type: sensor_drift, sensor: 0, rate: 0.00523599, start_time: 12.0}   # rad/s
plant:
  measurement:
    outputs: angles
    noise_std: [0.000872665, 0.000872665]   # 0.05 deg
    seed: 0
controller:
  predictor: analytic
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: true}
  estimator: {type: ekf, velocity_noise_std: 0.02}
  wrappers:
    - type: adaptive
      actuators: [0, 1]
      diagnoser: {type: sensor, false_alarm_rate: 0.01, isolation_odds: 100.0}
  nmpc:
    horizon: 15
    control_horizon: 6
    move_weights: [0.01, 0.01]
    tracking_weights: [0.07, 1.4]
    change_weights: [900.0, 900.0]
    tracking_unit: deg
    change_unit: rad
    torque_min: [-120.0, -60.0]
    torque_max: [120.0, 60.0]
    move_max: [20.0, 20.0]
