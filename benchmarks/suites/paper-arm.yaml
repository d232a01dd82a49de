# The paper's two-link arm under gain and offset faults of three tiers, 20 seeds.
# Each seed draws the fault onsets and sizes within the tier's ranges and an unknown tip
# payload (model mismatch), the same for every law. Torques saturate at 2000 N·m per
# joint (the paper's arm needs about 1400 N·m on its references). Gains: each law's
# documented defaults, not tuned (--tune tunes them first: the tuning section below).
#   fsmc-mj benchmark benchmarks/suites/paper-arm.yaml --out logs/bench-paper-arm
description: "The paper's arm: eight laws under gain and offset faults, 3 tiers"
controllers:
  smc: {kind: smc}
  fsmc: {kind: fsmc}
  pd: {kind: pd}
  super_twisting: {kind: super_twisting}
  terminal_smc: {kind: terminal_smc}
  adaptive_smc: {kind: adaptive_smc}
  fopid: {kind: fopid}
  ndob_smc: {kind: ndob_smc}
scenarios:
  healthy:
    file: ../../scenarios/paper/cgf_20.yaml
    overrides: &short {duration: 5.0, metrics.steady_state_from: 3.0,
                       plant.torque_limit: [2000.0, 2000.0], faults: []}
    tier: easy
    random:
      - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 1.0}
  gain_mild:
    file: ../../scenarios/paper/cgf_20.yaml
    overrides: &faulty {duration: 5.0, metrics.steady_state_from: 3.0,
                        plant.torque_limit: [2000.0, 2000.0]}
    tier: easy
    random:
      - {key: faults.0.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.1.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.0.value, distribution: uniform, low: 0.7, high: 0.9}
      - {key: faults.1.value, distribution: uniform, low: 0.7, high: 0.9}
      - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 1.0}
  gain_half:
    file: ../../scenarios/paper/cgf_40.yaml
    overrides: *faulty
    tier: medium
    random:
      - {key: faults.0.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.1.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.0.value, distribution: uniform, low: 0.5, high: 0.7}
      - {key: faults.1.value, distribution: uniform, low: 0.5, high: 0.7}
      - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 1.0}
  offset_medium:
    file: ../../scenarios/paper/cdf_100.yaml
    overrides: *faulty
    tier: medium
    random:
      - {key: faults.0.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.1.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.0.value, distribution: uniform, low: 50.0, high: 150.0}
      - {key: faults.1.value, distribution: uniform, low: 50.0, high: 150.0}
      - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 1.0}
  gain_severe:
    file: ../../scenarios/paper/cgf_60.yaml
    overrides: *faulty
    tier: hard
    random:
      - {key: faults.0.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.1.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.0.value, distribution: uniform, low: 0.3, high: 0.5}
      - {key: faults.1.value, distribution: uniform, low: 0.3, high: 0.5}
      - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 1.0}
  offset_large:
    file: ../../scenarios/paper/cdf_300.yaml
    overrides: *faulty
    tier: hard
    random:
      - {key: faults.0.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.1.start, distribution: uniform, low: 0.5, high: 1.5}
      - {key: faults.0.value, distribution: uniform, low: 250.0, high: 350.0}
      - {key: faults.1.value, distribution: uniform, low: 250.0, high: 350.0}
      - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 1.0}
seeds: 20
reference: fsmc
primary: norm.iae
metrics: [norm.iae, norm.ise, norm.itae, norm.max_steady_error, norm.recovery_time,
          norm.peak_error, ee.max_error, ee.rmse, arm.effort, arm.tv_per_s,
          arm.hf_power_share, arm.time_at_torque_limit]
failure_bound: 1.0
recovery: {band: 0.05, dwell: 0.5, window: 1.0}
# `--tune`: the same budget for every law, ten Optuna trials each on seeds 1000-1001
# (kept apart from the evaluation seeds 0-19), then the evaluation with the best gains.
tuning:
  trials: 10
  seeds: [1000, 1001]
  space:
    smc: {lambda: [0.5, 50.0], k: [0.1, 100.0]}
    fsmc: {C: [2.0, 80.0], K: [0.5, 50.0]}
    pd: {kp: [50.0, 5000.0], kd: [5.0, 200.0]}
    super_twisting: {lambda: [2.0, 80.0], k1: [1.0, 300.0], k2: [10.0, 3000.0]}
    terminal_smc: {k2: [0.005, 0.5], kappa: [10.0, 3000.0]}
    adaptive_smc: {lambda: [2.0, 80.0], gamma: [10.0, 2000.0]}
    fopid: {kp: [50.0, 5000.0], ki: [10.0, 5000.0], kd: [5.0, 200.0]}
    ndob_smc: {C: [2.0, 80.0], observer: [10.0, 5000.0]}
