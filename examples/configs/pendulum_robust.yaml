# Robust NMPC on the damped pendulum plugin: min-max over a healthy and a 50 % loss model.
# The rest is pendulum_nominal.yaml (examples/plugins/pendulum.py is the plugin).
# 'plugins' lists modules or .py files (relative to this file) that register components;
# they are imported before the rest of the config is read, so 'damped_pendulum' resolves.
# Run: toolbox run examples/configs/pendulum_nominal.yaml
# Compare: toolbox compare examples/configs/pendulum_{nominal,robust,adaptive}.yaml
name: pendulum_robust
duration: 6.0
plugins: [../plugins/pendulum.py]
plant:
  type: damped_pendulum
  dt: 0.02
  n_substeps: 4
  params: {mass: 1.0, length: 0.5, damping: 0.5, torque_max: 10.0}
reference:                      # three steps: chi intervals a, b, c
  times: [0.0, 2.0, 4.0]
  angles_deg: [[30.0], [-20.0], [45.0]]
faults:                         # 50 % loss of the one actuator from 1 s on
  - {actuator: 0, gain: 0.5, start_time: 1.0}     # type: loss, the default
controller:
  predictor: analytic
  optimizer: sqp
  nmpc: {horizon: 10, control_horizon: 3}   # weights and bounds sized from the plant
  wrappers: [{type: robust, scenarios: [[1.0], [0.5]]}]
