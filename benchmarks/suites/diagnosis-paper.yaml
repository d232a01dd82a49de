# Fault diagnosis on the paper's two-link arm: FSMC, PD and SMC, each passive (the
# diagnosis watches) and active (NAME-ftc: the command compensates the estimated fault),
# on the same draws, 20 seeds. The momentum observer's fixed threshold is calibrated on
# fault-free runs under seeds 100-104 (apart from the evaluation's) for 0.01 false alarms
# per second over the arm; each seed draws the fault onsets and sizes and an unknown tip
# payload (a model error the residual sees), the same for every law.
#   fsmc-mj benchmark benchmarks/suites/diagnosis-paper.yaml --out logs/bench-diagnosis
description: "The paper's arm: fault diagnosis, passive vs active FTC, calibrated threshold"
controllers:
  fsmc: {kind: fsmc}
  pd: {kind: pd}
  smc: {kind: smc}
diagnosis: {observer: momentum}
compare_active: true
diagnosis_calibration: {seeds: [100, 101, 102, 103, 104], false_alarm_rate: 0.01}
scenarios:
  healthy:
    file: ../../scenarios/paper/cgf_20.yaml
    overrides: {duration: 4.0, metrics.steady_state_from: 3.0,
                plant.torque_limit: [2000.0, 2000.0], faults: []}
    tier: easy
    random:
      - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 1.0}
  gain_half:
    file: ../../scenarios/paper/cgf_40.yaml
    overrides: &faulty {duration: 4.0, metrics.steady_state_from: 3.0,
                        plant.torque_limit: [2000.0, 2000.0]}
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
seeds: 20
reference: fsmc
primary: norm.iae
metrics: [norm.iae, norm.max_steady_error, norm.recovery_time, arm.effort, arm.tv_per_s]
failure_bound: 1.0
