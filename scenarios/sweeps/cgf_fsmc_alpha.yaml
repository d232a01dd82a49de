# FSMC under a constant gain fault on joint 1: fault size (rho, the torque kept) x fractional
# order alpha, 6 x 5 = 30 runs of 3 s (about 6 s on 2 cores). Joint 2 keeps the base's rho = 0.6.
#   fsmc-mj sweep scenarios/sweeps/cgf_fsmc_alpha.yaml --plot --metric joint1.max_steady_error
description: "FSMC: CGF on joint 1 (rho) x alpha, paper sinusoid references"
base: paper/cgf_40
overrides:
  duration: 3.0
  metrics.steady_state_from: 1.5
axes:
  - {key: faults.0.value, values: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2]}
  - {key: controller.alpha, range: {start: 0.1, stop: 0.9, num: 5}}
