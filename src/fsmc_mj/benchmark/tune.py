"""Gain tuning with an equal budget for every controller (the suite's ``tuning:``).

Each controller gets the same number of Optuna trials (TPE sampler, seeded, trials one
after another, as `fsmc_mj.paper.calibrate`), each trial a run of every scenario under
the tuning seeds, which the suite keeps apart from the evaluation seeds. The runs go
through the sweep's machinery into one resumable table, ``DIR/tuning.csv`` (a rerun
replays the done trials from it); the best sections are written to ``DIR/tuned.yaml``
and replace the suite's controllers for the evaluation (docs/benchmark.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import yaml

from fsmc_mj.benchmark.study import check_scoring, extra_metrics, failed
from fsmc_mj.benchmark.suite import AXES, Suite
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import write_atomic
from fsmc_mj.sweep import ID_COLUMN, read_table, run_points

TUNING_NAME = "tuning.csv"
TUNING_AXES = ["trial", *AXES]


def objective(rows: list[dict[str, Any]], metric: str, bound: float) -> float:
    r"""A trial's score, lower is better: its failures first, then its mean ``metric``.

    .. math:: J = n_{\mathrm{failed}} + n_{\mathrm{non\text{-}finite}}
              + \frac{\bar m}{1 + \bar m}

    with :math:`\bar m` the mean of ``metric`` (≥ 0) over the runs that did not fail and
    have a finite value (0 if none); the last term is below 1, so fewer failures (and
    runs without a finite value) always win.
    """
    values = [r[metric] for r in rows if not failed(r, bound)]
    finite = [v for v in values if isinstance(v, int | float) and math.isfinite(v)]
    mean = sum(finite) / len(finite) if finite else 0.0
    return sum(failed(r, bound) for r in rows) + mean / (1 + mean) + len(values) - len(finite)


def tune(
    suite: Suite,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    executor: str = "local",
    progress: Callable[[Iterable[dict[str, Any]], int], Iterable[dict[str, Any]]] | None = None,
) -> dict[str, dict[str, Any]]:
    """Tune every controller of ``suite`` with its ``tuning:`` budget.

    Returns
    -------
    dict
        Controller name → its tuned section (the suite's, with the best trial's values),
        also written to ``out_dir/tuned.yaml`` with each best objective.

    Raises
    ------
    UserError
        A suite without ``tuning:``, Optuna not installed, or a run error as
        `fsmc_mj.sweep.run_sweep`.
    """
    spec = suite.spec
    if spec.tuning is None:
        raise UserError("--tune needs a tuning: section in the suite", file=str(suite.path))
    try:
        import optuna
    except ImportError:
        raise UserError("--tune needs Optuna: pip install 'fsmc-mj[calibrate]'") from None
    tuning, table = spec.tuning, Path(out_dir) / TUNING_NAME
    check_scoring(suite, Path(out_dir))
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    tuned: dict[str, dict[str, Any]] = {}
    record: dict[str, Any] = {}
    for name, section in spec.controllers.items():
        study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(
            seed=tuning.sampler_seed))
        for n in range(tuning.trials):
            trial = study.ask()
            values = {key: trial.suggest_float(key, low, high, log=True)
                      for key, (low, high) in tuning.space[name].items()}
            points = suite.expand({name: {**section, **values}}, tuning.seeds,
                                  tag={"trial": n}, blame=("tuning", "space", name))
            run_points(points, TUNING_AXES, table, workers=workers, executor=executor,
                       progress=progress, extra=extra_metrics(suite), what="the tuning")
            ids = {p.run_id for p in points}
            rows = [r for r in read_table(table)[1] if r[ID_COLUMN] in ids]
            study.tell(trial, objective(rows, spec.primary, spec.failure_bound))
        tuned[name] = {**section, **study.best_params}
        record[name] = {"section": tuned[name], "objective": float(study.best_value),
                        "trial": study.best_trial.number}
    write_atomic(Path(out_dir) / "tuned.yaml", yaml.safe_dump(
        {"optimiser": f"optuna {optuna.__version__} TPESampler(seed={tuning.sampler_seed})",
         "trials": tuning.trials, "seeds": tuning.seeds, "controllers": record},
        sort_keys=False))
    return tuned
