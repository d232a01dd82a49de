"""``fsmc-mj calibrate``: fit what the paper leaves open to its Tables 1 and 2.

One set of controller values serves every cell, as in the paper (the same SMC and
the same FSMC for all fault sizes); only what the paper itself varies (reference,
fault) changes between cells. The optimiser is Optuna's TPE sampler with a fixed
seed, trials run one after another (each trial's cells in parallel), so a rerun
with the same arguments finds the same values.

Objective: the mean over cells and joints of ln(ours / paper)², where a run that
never enters the band, diverges or has no value counts as ln(100)², plus the same
penalty wherever the FSMC is not better than the SMC (the two claims ``paper
--check`` requires). Only the `FIT_COLUMNS` enter the fit; the other columns are
held out and reported, to show whether the fit generalises across fault sizes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from fsmc_mj import paper
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import write_atomic
from fsmc_mj.core.scenario import load_scenario


@dataclass(frozen=True)
class Param:
    """One fitted value: the scenario key it sets, for which group, and its range."""

    group: str
    key: str
    low: float
    high: float
    log: bool
    why: str

    def value(self, x: float) -> Any:
        # The step amplitude is one number for both joints.
        return [x, x] if self.key == "reference.final" else x


#: The declared, physically plausible ranges. Accelerations above 1000 rad/s² (the
#: switching gains act as accelerations) would need kN·m torques on this 10 kg arm.
SEARCH_SPACE: tuple[Param, ...] = (
    Param("smc", "controller.lambda", 1.0, 100.0, True, "surface slope (1/s); paper prints 1"),
    Param("smc", "controller.k", 1.0, 1000.0, True, "switching gain (rad/s²); paper prints 1"),
    Param("fsmc", "controller.alpha", 0.05, 0.95, False, "fractional order; not given"),
    Param("fsmc", "controller.epsilon", 0.1, 1000.0, True, "tanh gain (rad/s²); not given"),
    Param("fsmc", "controller.phi", 1e-3, 10.0, True, "tanh width; not given"),
    Param("step", "reference.final", 0.1, 2.0, False, "step amplitude (rad); not given"),
)
#: Columns the fit uses; the rest of Tables 1 and 2 are held out.
FIT_COLUMNS: dict[str, tuple[str, ...]] = {
    "table1": ("CGF60", "CGF20"),
    "table2": ("CDF50", "CDF300"),
}
PENALTY = math.log(100.0) ** 2


def cells(columns: dict[str, Sequence[str]]) -> list[paper.Cell]:
    return [paper.Cell(table, column, ctrl)
            for table, cols in columns.items() for column in cols for ctrl in ("smc", "fsmc")]


def held_out_columns() -> dict[str, tuple[str, ...]]:
    return {t: tuple(c for c in paper.EXPERIMENTS[t] if c not in FIT_COLUMNS[t])
            for t in FIT_COLUMNS}


def profile_from(values: dict[str, float], fit: dict[str, Any] | None = None,
                 reading: paper.Reading | None = None) -> paper.Profile:
    """A profile whose overrides set each `SEARCH_SPACE` key to ``values[key]``, under
    the fault-model ``reading`` (default: the paper's text)."""
    overrides: dict[str, dict[str, Any]] = {}
    for p in SEARCH_SPACE:
        overrides.setdefault(p.group, {})[p.key] = p.value(values[p.key])
    return paper.Profile(
        name="calibrated",
        description="values the paper omits fitted to its Tables 1 and 2 by `fsmc-mj "
        "calibrate` (docs/reproduction.md); everything the paper states as printed",
        overrides=overrides,
        reading=reading or paper.Reading(),
        fit=fit or {},
    )


def _joints(scenario: str) -> tuple[str, ...]:
    """The joints of the paper scenario ``scenario`` (its plant's MJCF)."""
    return load_scenario(paper.paper_dir() / f"{scenario}.yaml").joint_names


def _ours(run: paper.CellRun, metric: str, joint: str) -> float:
    return run.result.metrics[joint][metric] if run.result.status == "ok" else math.nan


def objective(runs: Sequence[paper.CellRun], expected: paper.Expected) -> float:
    """Mean of ln(ours/paper)² over the runs' cells and joints, plus `PENALTY` for each
    cell and joint where the FSMC is not better than the SMC (the claims `paper
    --check` requires: smaller steady-state error, earlier band entry)."""
    terms = []
    by_cell = {(r.cell.table, r.cell.column, r.cell.controller): r for r in runs}
    for run in runs:
        metric = expected.metric[run.cell.table]
        for joint in _joints(run.cell.scenario):
            ours = _ours(run, metric, joint)
            ratio = expected.log_ratio(ours, run.cell.table, run.cell.column, run.cell.label,
                                       joint)
            terms.append(PENALTY if ratio is None else ratio**2)
            smc = by_cell.get((run.cell.table, run.cell.column, "smc"))
            # NaN compares False: a missing value counts as a broken claim.
            if run.cell.controller == "fsmc" and smc is not None and not (
                ours < _ours(smc, metric, joint)
            ):
                terms.append(PENALTY)
    return sum(terms) / len(terms)


def calibrate(trials: int = 60, seed: int = 0, workers: int | None = None,
              progress=None, reading: paper.Reading | None = None) -> paper.Profile:
    """Fit `SEARCH_SPACE` with Optuna's TPE sampler, every run under the fault-model
    ``reading`` (default: the paper's text), and return the calibrated profile."""
    reading = reading or paper.Reading()
    try:
        import optuna
    except ImportError:
        raise UserError("calibrate needs Optuna: pip install 'fsmc-mj[calibrate]'") from None
    expected = paper.load_expected()
    fit_cells, held_cells = cells(FIT_COLUMNS), cells(held_out_columns())

    def evaluate(trial: optuna.Trial) -> float:
        values = {p.key: trial.suggest_float(p.key, p.low, p.high, log=p.log)
                  for p in SEARCH_SPACE}
        runs = paper.run_cells(fit_cells, profile_from(values, reading=reading),
                               workers=workers)
        return objective(runs, expected)

    # A trial's exception ends the study and reaches the caller (an interruption: one
    # line from the CLI); Optuna's warning with its traceback would only repeat it.
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    study = optuna.create_study(direction="minimize",
                                sampler=optuna.samplers.TPESampler(seed=seed))
    callbacks = [progress] if progress else []
    study.optimize(evaluate, n_trials=trials, callbacks=callbacks)
    best = study.best_params
    held = paper.run_cells(held_cells, profile_from(best, reading=reading), workers=workers)
    name = paper.reading_name(reading)
    fit = {
        "command": f"fsmc-mj calibrate --trials {trials} --seed {seed}"
                   + ("" if name == "paper_text" else f" --reading {name}"),
        "optimiser": f"optuna {optuna.__version__} TPESampler(seed={seed})",
        "objective": "mean over cells and joints of ln(ours/paper)^2; a missing or "
                     "non-finite value counts as ln(100)^2, and so does each cell and "
                     "joint where FSMC is not better than SMC",
        "metric": dict(expected.metric),
        "fitted_cells": [c.key for c in fit_cells],
        "held_out_cells": [c.key for c in held_cells],
        "fit_objective": float(study.best_value),
        "held_out_objective": float(objective(held, expected)),
        "search_space": {p.key: {"group": p.group, "low": p.low, "high": p.high,
                                 "log": p.log, "why": p.why} for p in SEARCH_SPACE},
        "best_values": {k: float(v) for k, v in best.items()},
    }
    return profile_from(best, fit, reading)


def write_profile(profile: paper.Profile, path: Path) -> Path:
    """Write the profile YAML (to ``.part`` first, then rename)."""
    header = ("# Written by `fsmc-mj calibrate`; regenerate with the command in fit.command,\n"
              "# do not edit by hand. `fsmc-mj paper --profile THIS_FILE` runs it.\n")
    body = yaml.safe_dump(profile.model_dump(mode="json"), sort_keys=False, width=100,
                          allow_unicode=True)
    return write_atomic(path, header + body)
