"""Benchmarks: a standard fault suite for fault-tolerant controllers (docs/benchmark.md).

A suite file names controllers, scenarios (with their tier and random draws) and seeds;
every controller runs every scenario under every seed, with the same draws for every
controller (common random numbers), through the sweep's engine and table
(`fsmc_mj.sweep.run_points`). The runs are scored (`measures`), compared (`stats`:
bootstrap intervals, paired Wilcoxon with Holm, Friedman, Clopper–Pearson) and
reported (`report`); `tune` tunes every controller first with the same Optuna budget.
"""

from fsmc_mj.benchmark.study import run_benchmark
from fsmc_mj.benchmark.suite import load_suite

__all__ = ["load_suite", "run_benchmark"]
