# The Kinova Jaco (its own torque limits, from its model) under gain, offset and stuck
# faults of three tiers, 20 seeds: each seed draws the onsets and sizes within the tier's
# ranges, the same for every law. Every law keeps the scenarios' nominal model
# (controller.model kind mujoco). Gains: each law's documented defaults,
# not tuned (--tune tunes them first: the tuning section below).
#   fsmc-mj benchmark benchmarks/suites/jaco.yaml --out logs/bench-jaco
description: "Kinova Jaco: eight laws under gain, offset and stuck faults, 3 tiers"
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
    file: ../../scenarios/jaco/healthy.yaml
    tier: easy
  gain_shoulder:
    file: ../../scenarios/jaco/gain50_joint2.yaml
    tier: medium
    random:
      - {key: faults.0.start, distribution: uniform, low: 1.0, high: 2.5}
      - {key: faults.0.value, distribution: uniform, low: 0.4, high: 0.7}
  offset_elbow:
    file: ../../scenarios/jaco/offset_joint3.yaml
    tier: medium
    random:
      - {key: faults.0.start, distribution: uniform, low: 1.0, high: 2.5}
      - {key: faults.0.value, distribution: uniform, low: 5.0, high: 12.0}
  stuck_wrist:
    file: ../../scenarios/jaco/stuck_joint5.yaml
    tier: hard
    random:
      - {key: faults.0.start, distribution: uniform, low: 1.0, high: 2.5}
seeds: 20
reference: fsmc
primary: norm.iae
metrics: [norm.iae, norm.ise, norm.itae, norm.max_steady_error, norm.recovery_time,
          norm.peak_error, ee.max_error, ee.rmse, arm.effort, arm.tv_per_s,
          arm.hf_power_share, arm.time_at_torque_limit]
failure_bound: 1.0
recovery: {band: 0.01, dwell: 0.5, window: 1.0}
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
