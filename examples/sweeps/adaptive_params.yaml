# The paper's future work: the adaptive NMPC's parameters n_s (n_samples), n_c
# (n_consecutive) and dg_init (step_init) over a fault grid on tau1 (27 settings x
# 4 faults = 108 runs of 40 s). The heat maps are over the first two swept axes.
#   toolbox sweep examples/sweeps/adaptive_params.yaml --out runs/sweeps/adaptive_params
base: ../configs/nominal_fault_sqp.yaml
set:
  duration: 40.0
  controller.wrappers: [{type: adaptive, actuators: [0]}]
grid:
  controller.wrappers.0.n_samples: [10, 20, 40]
  controller.wrappers.0.n_consecutive: [3, 5, 10]
  controller.wrappers.0.step_init: [0.01, 0.02, 0.05]
  faults.0.gain: [0.3, 0.7]
  faults.0.start_time: [8.0, 20.0]
variants:
  adaptive: {}
