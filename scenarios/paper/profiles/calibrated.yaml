# Written by `fsmc-mj calibrate`; regenerate with the command in fit.command,
# do not edit by hand. `fsmc-mj paper --profile THIS_FILE` runs it.
name: calibrated
description: values the paper omits fitted to its Tables 1 and 2 by `fsmc-mj calibrate` (docs/reproduction.md);
  everything the paper states as printed
overrides:
  smc:
    controller.lambda: 7.37692823598546
    controller.k: 956.0285037877071
  fsmc:
    controller.alpha: 0.9003898908706188
    controller.epsilon: 578.4933691312398
    controller.phi: 2.8147246823363887
  step:
    reference.final:
    - 0.6268430902116007
    - 0.6268430902116007
fit:
  command: fsmc-mj calibrate --trials 200 --seed 0
  optimiser: optuna 5.1.0 TPESampler(seed=0)
  objective: mean over cells and joints of ln(ours/paper)^2; a missing or non-finite value counts as ln(100)^2,
    and so does each cell and joint where FSMC is not better than SMC
  metric:
    table1: max_steady_error
    table2: band_entry_time
  fitted_cells:
  - table1.CGF60.SMC
  - table1.CGF60.FSMC
  - table1.CGF20.SMC
  - table1.CGF20.FSMC
  - table2.CDF50.SMC
  - table2.CDF50.FSMC
  - table2.CDF300.SMC
  - table2.CDF300.FSMC
  held_out_cells:
  - table1.CGF40.SMC
  - table1.CGF40.FSMC
  - table2.CDF100.SMC
  - table2.CDF100.FSMC
  - table2.CDF200.SMC
  - table2.CDF200.FSMC
  fit_objective: 2.053898316978106
  held_out_objective: 2.1390036436558386
  search_space:
    controller.lambda:
      group: smc
      low: 1.0
      high: 100.0
      log: true
      why: surface slope (1/s); paper prints 1
    controller.k:
      group: smc
      low: 1.0
      high: 1000.0
      log: true
      why: switching gain (rad/s²); paper prints 1
    controller.alpha:
      group: fsmc
      low: 0.05
      high: 0.95
      log: false
      why: fractional order; not given
    controller.epsilon:
      group: fsmc
      low: 0.1
      high: 1000.0
      log: true
      why: tanh gain (rad/s²); not given
    controller.phi:
      group: fsmc
      low: 0.001
      high: 10.0
      log: true
      why: tanh width; not given
    reference.final:
      group: step
      low: 0.1
      high: 2.0
      log: false
      why: step amplitude (rad); not given
  best_values:
    controller.lambda: 7.37692823598546
    controller.k: 956.0285037877071
    controller.alpha: 0.9003898908706188
    controller.epsilon: 578.4933691312398
    controller.phi: 2.8147246823363887
    reference.final: 0.6268430902116007
