# A waypoint trajectory on the paper's 2-DOF arm with the paper's fault (50 % loss on tau1
# from 8 s): minimum-jerk moves between the rows, each reached at its time and held, the NMPC
# previewing angles and velocities over its horizon (docs/trajectories.md).
#   toolbox run examples/configs/waypoints_fault_nominal.yaml
# waypoints_fault_adaptive.yaml is the same with the paper's adaptive gain search.
name: waypoints_fault_nominal
duration: 24.0
reference:
  type: waypoints
  profile: min_jerk
  times: [1.0, 4.0, 7.0, 10.0, 13.0, 16.0, 19.0, 22.0]
  angles_deg: [[0, 0], [40, -30], [-20, 30], [30, -20], [-30, 40], [40, -30], [-20, 30], [0, 0]]
faults:
  - {actuator: 0, gain: 0.5, start_time: 8.0}   # 50 % loss on tau1 from 8 s
controller:
  predictor: analytic
  optimizer: sqp
  sqp: {max_iter: 30, xtol: 1.0e-4, ftol_rel: 1.0e-10, model_tol: 0.01, compile: true}
  nmpc:
    horizon: 15
    control_horizon: 6
    move_weights: [0.01, 0.01]
    tracking_weights: [0.07, 1.4]
    change_weights: [900.0, 900.0]
    velocity_weights: [0.01, 0.01]   # on the velocity error in deg/s (tracking_unit per s)
    tracking_unit: deg
    change_unit: rad
    torque_min: [-120.0, -60.0]
    torque_max: [120.0, 60.0]
    move_max: [20.0, 20.0]
