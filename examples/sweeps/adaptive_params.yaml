# The paper's future work: "a statistical analysis for the setting of such parameters is
# necessary". The gain search's n_s (n_samples), n_c (n_consecutive) and dg_init
# (step_init), each setting on the same 16 random losses (gain 0.3 to 0.9, either joint,
# onset 3 to 16 s), 20 s runs with a reference step every 5 s, exact states, SQP: 15
# settings x 16 faults = 240 runs. `paper` (n_s 20, n_c 5, dg_init 0.02, the paper's
# values and the default) comes first: every other setting is compared with it, pair by
# pair on the same faults (docs/diagnosis.md, "The search's parameters").
#   toolbox sweep examples/sweeps/adaptive_params.yaml --out runs/sweeps/adaptive_params
base: ../configs/nominal_fault_sqp.yaml
set:
  duration: 20.0
  reference:
    times: [0.0, 5.0, 10.0, 15.0]
    angles_deg: [[40.0, -30.0], [-20.0, 30.0], [30.0, -20.0], [-30.0, 40.0]]
random:
  n: 16
  seed: 7
  uniform: {faults.0.gain: [0.3, 0.9], faults.0.start_time: [3.0, 16.0]}
  choice: {faults.0.actuator: [0, 1]}
variants:
  paper: {controller.wrappers: [{type: adaptive, actuators: [0, 1]}]}
  ns10_nc5: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_samples: 10}]}
  ns40_nc5: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_samples: 40}]}
  ns20_nc3: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_consecutive: 3}]}
  ns20_nc10: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_consecutive: 10}]}
  ns10_nc3: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_samples: 10, n_consecutive: 3}]}
  ns10_nc10: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_samples: 10, n_consecutive: 10}]}
  ns40_nc3: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_samples: 40, n_consecutive: 3}]}
  ns40_nc10: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_samples: 40, n_consecutive: 10}]}
  dg0.01: {controller.wrappers: [{type: adaptive, actuators: [0, 1], step_init: 0.01}]}
  dg0.05: {controller.wrappers: [{type: adaptive, actuators: [0, 1], step_init: 0.05}]}
  # the second round: the best of the first (n_c 3, dg_init 0.05) combined, and a larger step
  ns20_nc3_dg0.05: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_consecutive: 3, step_init: 0.05}]}
  ns40_nc3_dg0.05: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_samples: 40, n_consecutive: 3, step_init: 0.05}]}
  dg0.1: {controller.wrappers: [{type: adaptive, actuators: [0, 1], step_init: 0.1}]}
  ns20_nc3_dg0.1: {controller.wrappers: [{type: adaptive, actuators: [0, 1], n_consecutive: 3, step_init: 0.1}]}
save: metrics
