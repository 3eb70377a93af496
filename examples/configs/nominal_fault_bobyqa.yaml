# Nominal NMPC (paper Table 2 horizons and weights), analytic predictor, bobyqa.
# Change 'predictor: analytic' to 'predictor: fcc' or 'optimizer: bobyqa' to the other one; nothing else.
# th1 dips to about 7 deg near 27 s: the parallel model, fed the commanded torque that the
# fault halves, drifts from the arm (offset -304 deg at 27 s); see docs/results.md.
name: nominal_fault_bobyqa
duration: 40.0
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {actuator: 0, gain: 0.5, start_time: 8.0}   # 50 % loss on tau1 from 8 s
controller:
  predictor: analytic
  optimizer: bobyqa
  nmpc:
    horizon: 15
    control_horizon: 6
    move_weights: [0.01, 0.01]
    tracking_weights: [0.07, 1.4]
    change_weights: [900.0, 900.0]
    tracking_unit: deg    # SPEC A3: see docs/decisions.md
    change_unit: rad
    torque_min: [-120.0, -60.0]
    torque_max: [120.0, 60.0]
    move_max: [20.0, 20.0]
