# A small suite for CI and tests: the paper's arm, two laws, three seeds, 2 s runs.
#   fsmc-mj benchmark benchmarks/suites/quick.yaml --out logs/bench-quick
description: "Quick: SMC vs FSMC on the paper's arm, a random gain fault and a healthy run"
controllers:
  smc: {kind: smc, lambda: 5.0, k: 10.0}
  fsmc: {kind: fsmc}
scenarios:
  gain:
    file: ../../scenarios/paper/cgf_60.yaml
    overrides: {duration: 2.0, metrics.steady_state_from: 1.5, plant.torque_limit: [2000.0, 2000.0]}
    tier: hard
    random:
      - {key: faults.0.start, distribution: uniform, low: 0.3, high: 0.8}
      - {key: faults.0.value, distribution: uniform, low: 0.3, high: 0.6}
  healthy:
    file: ../../scenarios/paper/cgf_60.yaml
    overrides: {duration: 2.0, metrics.steady_state_from: 1.5, faults: [],
                plant.torque_limit: [2000.0, 2000.0]}
    tier: easy
seeds: 3
reference: smc
primary: norm.iae
recovery: {band: 0.05, dwell: 0.3, window: 0.5}
# `--tune`: three Optuna trials per law on seed 100 (kept apart from seeds 0-2).
tuning:
  trials: 3
  seeds: [100]
  space:
    smc: {lambda: [1.0, 20.0], k: [1.0, 50.0]}
    fsmc: {C: [5.0, 40.0], K: [1.0, 20.0]}
