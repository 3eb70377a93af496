# Nominal NMPC on a plant from a plugin: the damped pendulum of examples/plugins/pendulum.py.
# 'plugins' lists modules or .py files (relative to this file) that register components;
# they are imported before the rest of the config is read, so 'damped_pendulum' resolves.
# Run: toolbox run examples/configs/pendulum_nominal.yaml
# Compare: toolbox compare examples/configs/pendulum_{nominal,robust,adaptive}.yaml
name: pendulum_nominal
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
# What this run shows: the nominal NMPC does NOT hold the 45 deg step (it ends near
# -7 deg, chi c = 20.1 rad^2). Its parallel model (offset: parallel_model, the default)
# runs open loop on the commanded torque, which the 50 % loss halves at the plant:
# from 4.5 s it is given 5.2 to 5.6 N m, more than m g l = 4.9 N m, so the model pendulum
# swings over the top, the offset e(k) (measured minus modelled angle) ramps to -285
# deg by 5.9 s, and the controller, seeing the pendulum far above the reference,
# lowers the torque to 0: the pendulum falls. Compare pendulum_robust.yaml and
# pendulum_adaptive.yaml; 'offset: disturbance_observer' here gives chi c = 8.6
# (it reaches 45 deg and oscillates about it, at the torque limit).
  wrappers: []
