# The fault campaign of docs/campaigns.md: actuator x magnitude x onset (24 scenarios),
# nominal / robust / adaptive NMPC, the paper's 40 s reference (72 runs).
#   toolbox sweep examples/sweeps/fault_grid.yaml --out runs/sweeps/fault_grid
base: ../configs/nominal_fault_sqp.yaml
set: {duration: 40.0}
grid:
  faults.0.actuator: [0, 1]
  faults.0.gain: [0.3, 0.5, 0.7, 0.9]
  faults.0.start_time: [5.0, 15.0, 25.0]
variants:
  nominal: {}
  # the robust scenarios cover a 50 % loss on either actuator
  robust: {controller.wrappers: [{type: robust, scenarios: [[1.0, 1.0], [0.5, 1.0], [1.0, 0.5]]}]}
  adaptive: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
