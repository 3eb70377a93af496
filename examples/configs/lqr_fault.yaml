# LQR baseline (python-control dlqr on the arm linearized at each reference, integral
# action, gravity feed-forward), same reference profile and fault as nominal_fault_bobyqa.
# Non-predictive (preview 0); chi_shift 15 scores the same intervals as the NMPC's N = 15.
name: lqr_fault
duration: 40.0
chi_shift: 15
reference:
  times: [0.0, 10.0, 20.0, 30.0]
  angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
faults:
  - {actuator: 0, gain: 0.5, start_time: 8.0}   # 50 % loss on tau1 from 8 s
controller:
  type: lqr
  lqr:
    state_weights: [2000.0, 2000.0, 10.0, 10.0]   # th1, th2 (rad), dth1, dth2 (rad/s)
    input_weights: [0.01, 0.01]                   # tau1, tau2 (N m)
    integral_weights: [1000.0, 1000.0]            # integral of th1, th2 errors (rad s)
    torque_min: [-120.0, -60.0]
    torque_max: [120.0, 60.0]
