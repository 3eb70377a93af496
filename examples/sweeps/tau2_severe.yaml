# The investigation of docs/campaigns.md ("Why adaptive loses on severe tau2 faults"):
# the three fault_grid scenarios with tau2 at 0.3, nominal and adaptive, with the
# paper's tracking weights (th1 0.07, th2 1.4 per deg^2) and with equal ones (1.4, 1.4);
# save: full keeps the trajectories and the identified gains (12 runs of 40 s).
#   toolbox sweep examples/sweeps/tau2_severe.yaml --out runs/sweeps/tau2_severe
base: ../configs/nominal_fault_sqp.yaml
set: {duration: 40.0, faults.0.actuator: 1, faults.0.gain: 0.3}
grid:
  faults.0.start_time: [5.0, 15.0, 25.0]
variants:
  nominal: {}
  adaptive: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
  nominal_equal: {controller.nmpc.tracking_weights: [1.4, 1.4]}
  adaptive_equal:
    controller.nmpc.tracking_weights: [1.4, 1.4]
    controller.wrappers: [{type: adaptive, actuators: [0, 1]}]
save: full
