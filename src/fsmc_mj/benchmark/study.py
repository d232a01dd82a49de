"""Running a suite: the sweep's engine and table, then results, statistics and report.

`run_benchmark` runs every (controller, scenario, seed) not yet in ``DIR/runs.csv``
through `fsmc_mj.sweep.run_points` (the sweep's jobs, executors, batched engine and
resume; the benchmark's metrics added by `BenchMetrics`), then writes
``results.csv`` (and ``.parquet``): the runs in suite order with the failure flag and
the provenance, and from it ``summary.json``, ``report.md`` and ``report.html``.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from fsmc_mj.benchmark.calibration import calibrate, roc
from fsmc_mj.benchmark.measures import BenchMetrics
from fsmc_mj.benchmark.report import write_report
from fsmc_mj.benchmark.stats import diagnosis_summary, summarize
from fsmc_mj.benchmark.suite import AXES, Suite
from fsmc_mj.core import provenance
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import output_dir, write_atomic
from fsmc_mj.sweep import (
    ID_COLUMN,
    SCENARIO_COLUMN,
    STATUS_COLUMNS,
    check_options,
    has_pyarrow,
    parse_cell,
    read_table,
    run_points,
    write_table,
)

RUNS_NAME = "runs.csv"
RESULTS_NAME = "results.csv"
#: The recovery settings the run table's rows were scored with.
SCORING_NAME = "scoring.json"
#: Columns of ``results.csv`` after the metrics: where every row came from.
PROVENANCE = ("suite_sha", "fsmc_mj_version", "git_commit")
#: Columns of ``results.csv`` read back as text.
TEXT = frozenset({*AXES[:3], ID_COLUMN, "status", "status_reason", SCENARIO_COLUMN,
                  *PROVENANCE})


def failed(row: dict[str, Any], bound: float) -> bool:
    """A run fails when it did not end ``ok`` or its steady-state ‖e‖ exceeds ``bound``."""
    error = row.get("norm.max_steady_error")
    return row["status"] != "ok" or not (isinstance(error, int | float) and error <= bound)


def results_rows(suite: Suite, table: Path) -> tuple[list[str], list[dict[str, Any]]]:
    """The columns and rows of ``results.csv`` from the run table: the suite's runs in
    suite order (scenario, controller, seed), with ``failed`` and `PROVENANCE`."""
    columns, runs = read_table(table)
    by_id = {r[ID_COLUMN]: r for r in runs}
    metrics = columns[columns.index(STATUS_COLUMNS[-1]) + 1 : -1]
    meta = {"suite_sha": suite.sha, "fsmc_mj_version": provenance.version(),
            "git_commit": provenance.git_commit()}
    scenarios, controllers = list(suite.spec.scenarios), list(suite.spec.entries)
    points = sorted(suite.points, key=lambda p: (scenarios.index(p.values["scenario"]),
                                                 controllers.index(p.values["controller"]),
                                                 p.values["seed"]))
    rows = []
    for point in points:
        row = dict(by_id[point.run_id])
        row["failed"] = failed(row, suite.spec.failure_bound)
        rows.append({**row, **meta})
    out = [*AXES, ID_COLUMN, *STATUS_COLUMNS, "failed", *metrics, SCENARIO_COLUMN, *PROVENANCE]
    return out, rows


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a ``results.csv``, values typed back (`TEXT` columns stay text)."""
    with open(path, newline="", encoding="utf-8") as f:
        return [{c: (t if c in TEXT else parse_cell(c, t)) for c, t in row.items()}
                for row in csv.DictReader(f)]


def extra_metrics(suite: Suite) -> BenchMetrics:
    """The benchmark's metric columns of a run, scored with the suite's ``recovery``."""
    recovery = suite.spec.recovery
    return BenchMetrics(recovery.band, recovery.dwell, recovery.window)


def _scoring(suite: Suite) -> str:
    return json.dumps(suite.spec.recovery.model_dump()) + "\n"


def check_scoring(suite: Suite, out_dir: Path) -> None:
    """A `UserError` when ``out_dir``'s runs were scored with other recovery settings:
    their rows carry the recovery metrics of those (the scenario hashes do not see it).
    Else records the suite's settings in ``out_dir/scoring.json``, before any row."""
    written = out_dir / SCORING_NAME
    if written.is_file() and written.read_text() != _scoring(suite):
        raise UserError(f"these runs were scored with recovery {written.read_text().strip()}, "
                        f"the suite sets {_scoring(suite).strip()}; choose another output "
                        "directory", file=str(written))
    write_atomic(output_dir(out_dir) / SCORING_NAME, _scoring(suite))  # before any row


def run_benchmark(
    suite: Suite,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    executor: str = "local",
    engine: str = "batch",
    progress: Callable[[Iterable[dict[str, Any]], int], Iterable[dict[str, Any]]] | None = None,
) -> Path:
    """Run a suite's pending runs and write its results, statistics and report; with
    ``diagnosis_calibration``, first the calibration runs (`calibrate`), whose thresholds
    the evaluation uses (``calibration.json``).

    Parameters
    ----------
    suite : Suite
        From `load_suite`.
    out_dir : str or Path
        Where ``runs.csv``, ``results.csv``, ``results.parquet``, ``summary.json``,
        ``report.md`` and ``report.html`` go.
    workers, executor, engine, progress
        As `fsmc_mj.sweep.run_sweep`.

    Returns
    -------
    Path
        ``out_dir/report.html``.

    Raises
    ------
    UserError
        As `fsmc_mj.sweep.run_sweep`, or for an ``out_dir`` whose runs were scored with
        other ``recovery`` settings.
    """
    check_options(engine, executor)
    out_dir = Path(out_dir)
    check_scoring(suite, out_dir)
    calibration = edges = None
    if suite.spec.diagnosis_calibration is not None:  # before the evaluation, which uses it
        suite, calibration, edges = calibrate(suite)
        write_atomic(out_dir / "calibration.json", json.dumps(calibration, indent=1) + "\n")
    table = run_points(suite.points, AXES, out_dir / RUNS_NAME, workers=workers,
                       progress=progress, engine=engine, executor=executor,
                       extra=extra_metrics(suite), what="the benchmark")
    try:
        return _write_outputs(suite, table, out_dir, calibration, edges)
    except BaseException:
        # All or none: a directory with some of them would look like a finished one. The
        # run table stays, and a rerun writes them again.
        for name in DERIVED:
            (out_dir / name).unlink(missing_ok=True)
        raise


#: What `run_benchmark` derives from the run table, each time it is called.
DERIVED = (RESULTS_NAME, "results.parquet", "summary.json", "report.md", "report.html")


def _write_outputs(suite: Suite, table: Path, out_dir: Path, calibration: Any, edges: Any
                   ) -> Path:
    """``results.csv`` (and .parquet), ``summary.json`` and the report, from the table."""
    columns, rows = results_rows(suite, table)
    write_table(out_dir / RESULTS_NAME, columns, rows, has_pyarrow())
    rows = read_results(out_dir / RESULTS_NAME)  # the report is a function of the file
    spec = suite.spec
    summary = summarize(rows, list(spec.entries), list(spec.scenarios), spec.reported,
                        spec.reference, spec.bootstrap_resamples, spec.stats_seed)
    if spec.diagnosis is not None:
        summary["diagnosis"] = diagnosis_summary(rows, list(spec.entries), list(spec.scenarios),
                                                 spec.bootstrap_resamples, spec.stats_seed)
    if calibration is not None and edges is not None:
        summary["calibration"] = calibration
        summary["roc"] = roc(calibration, edges, rows, list(spec.controllers))
    write_atomic(out_dir / "summary.json", json.dumps(_plain(summary), indent=1,
                                                      allow_nan=False) + "\n")
    return write_report(suite, rows, summary, out_dir)


def _plain(value: Any) -> Any:
    """JSON without NaN: a non-finite float as its text (``inf``)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value
