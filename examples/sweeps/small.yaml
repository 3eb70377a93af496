# A small campaign (about a minute on 2 cores): 3 fault magnitudes x 2 onsets on tau1,
# nominal / robust / adaptive, 4.5 s runs with three reference steps, analytic
# predictor and Gauss-Newton SQP.
#   toolbox sweep examples/sweeps/small.yaml --out runs/sweeps/small
base: ../configs/nominal_fault_sqp.yaml
set:
  duration: 4.5
  reference: {times: [0.0, 1.5, 3.0], angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0]]}
grid:
  faults.0.gain: [0.3, 0.6, 0.9]
  faults.0.start_time: [0.5, 2.0]
variants:
  nominal: {}
  robust: {controller.wrappers: [{type: robust}]}
  adaptive: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
