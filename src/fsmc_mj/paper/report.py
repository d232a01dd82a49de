"""The report of a suite run: the tables beside the paper's values (`build_report`),
the claims, `check` against the tolerances, and the files it is written to."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fsmc_mj.core import metrics, shipped
from fsmc_mj.core.io import json_text, write_atomic
from fsmc_mj.paper.cells import Cell, CellRun
from fsmc_mj.paper.claims import CLAIMS, claims
from fsmc_mj.paper.experiments import (
    CONTROLLERS,
    EXPERIMENTS,
    FIGURE_FILES,
    HARDWARE_METRICS,
    LABELS,
    REPORT_FILES,
)
from fsmc_mj.paper.profiles import Expected, Profile, reading_name


def _value(x: float) -> float | None:
    """A metric for the report: None when missing or NaN; ±inf kept (a band never
    reached), shown as ``inf`` in the tables and ``"inf"`` in the JSON
    (`fsmc_mj.core.io.json_text`)."""
    return None if x is None or math.isnan(x) else float(x)


def _ratio(ours: float | None, paper: float | None) -> float | None:
    if ours is None or paper is None or paper == 0:
        return None
    return ours / paper


def _entry(runs: dict[str, CellRun], cell: Cell, metric: str, expected: Expected) -> dict:
    out = {}
    result = runs[cell.key].result
    for joint in metrics.joints_of(result.metrics):
        ours = result.metrics[joint][metric] if result.status == "ok" else math.nan
        paper = expected.paper(cell.table, cell.column, cell.label, joint)
        ours_v = _value(ours)
        out[joint] = {"paper": paper, "ours": ours_v, "ratio": _ratio(ours_v, paper)}
        if math.isinf(ours):
            out[joint]["note"] = "never inside the band"
    return out


def build_report(profile: Profile, runs: Sequence[CellRun], expected: Expected) -> dict[str, Any]:
    """The JSON-shaped report (the contract of ``fsmc-mj paper --json``)."""
    by_key = {r.cell.key: r for r in runs}
    report: dict[str, Any] = {"profile": profile.name, "description": profile.description,
                              "overrides": profile.overrides,
                              "reading": {"name": reading_name(profile.reading),
                                          **profile.reading.model_dump()},
                              "sources": profile.sources, "metric": dict(expected.metric)}
    for table in ("table1", "table2"):
        report[table] = {
            column: {
                LABELS[c]: _entry(by_key, Cell(table, column, c), expected.metric[table], expected)
                for c in CONTROLLERS
            }
            for column in EXPERIMENTS[table]
        }
    def hardware(cell: Cell) -> dict[str, dict[str, float | None]]:
        measured = by_key[cell.key].result.metrics
        return {joint: {m: _value(measured[joint][m]) for m in HARDWARE_METRICS}
                for joint in metrics.joints_of(measured)}

    report["hardware"] = {
        column: {LABELS[c]: hardware(Cell("hardware", column, c)) for c in CONTROLLERS}
        for column in EXPERIMENTS["hardware"]
    }
    report["claims"] = claims(report)
    report["claim_texts"] = dict(CLAIMS)
    report["runs"] = [
        {"scenario": r.cell.scenario, "controller": r.cell.controller, "cell": r.cell.key,
         "status": r.result.status, "status_time": r.result.status_time, "log": r.log}
        for r in runs
    ]
    return report


#: Claims ``--check`` requires in the calibrated profile.
REQUIRED_CLAIMS = ("table1_fsmc_error_below_smc", "table2_fsmc_faster")


def check(report: dict[str, Any], expected: Expected) -> list[str]:
    """Why the report fails the CI comparison (empty when it passes)."""
    failures = [
        f"claim not held: {CLAIMS[name]}"
        for name in REQUIRED_CLAIMS
        if not report["claims"][name]
    ]
    for table in ("table1", "table2"):
        for column, row in report[table].items():
            for label in ("SMC", "FSMC"):
                for joint, cell in row[label].items():
                    key = f"{table}.{column}.{label}.{joint}"
                    tol = expected.tolerance_of(key)
                    ratio = cell["ratio"]
                    if ratio is None or not 1 / tol <= ratio <= tol:
                        shown = "no value" if ratio is None else f"ratio {ratio:.3g}"
                        failures.append(f"{key}: {shown} outside x{tol:g} "
                                        f"(paper {cell['paper']}, ours {cell['ours']})")
    failures += [f"{r['cell']}: run {r['status']}" for r in report["runs"] if r["status"] != "ok"]
    return failures


# -------------------------------------------------------------------- writers


def _fmt(x: float | None, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}g}"


def table_rows(report: dict[str, Any], table: str) -> list[list[str]]:
    """Rows ``[column, law, joint, paper, ours, ratio]`` of Table 1 or 2."""
    rows = []
    for column, row in report[table].items():
        for label, joints in row.items():
            for joint, cell in joints.items():
                rows.append([column, label, joint, _fmt(cell["paper"]), _fmt(cell["ours"]),
                             _fmt(cell["ratio"])])
    return rows


def hardware_rows(report: dict[str, Any]) -> list[list[str]]:
    return [
        [column, label, joint, *(_fmt(vals[m]) for m in HARDWARE_METRICS)]
        for column, row in report["hardware"].items()
        for label, joints in row.items()
        for joint, vals in joints.items()
    ]


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


TABLE_HEADER = ("fault", "law", "joint", "paper", "ours", "ours/paper")


def markdown(report: dict[str, Any], failures: Sequence[str] | None = None) -> str:
    metric = report["metric"]
    parts = [
        f"# fsmc-mj paper reproduction — profile `{report['profile']}`",
        report["description"],
        f"Overrides: `{json.dumps(report['overrides'])}`" if report["overrides"] else "",
        f"Fault-model reading: `{report['reading']['name']}`",
        _md_table(("override", "where it comes from"),
                  [[f"`{k}`", v] for k, v in report["sources"].items()])
        if report["sources"] else "",
        f"## Table 1 — max steady-state error (rad), metric `{metric['table1']}`",
        _md_table(TABLE_HEADER, table_rows(report, "table1")),
        f"## Table 2 — time to the 5 % band (s), metric `{metric['table2']}`",
        _md_table(TABLE_HEADER, table_rows(report, "table2")),
        "## Hardware extremes (Figs. 6, 7 analog) — torque ripple",
        _md_table(("case", "law", "joint", *HARDWARE_METRICS), hardware_rows(report)),
        "## The paper's claims",
        _md_table(("claim", "held"), [[CLAIMS[name], "held" if held else "**not held**"]
                                      for name, held in report["claims"].items()]),
        "## Runs",
        _md_table(("cell", "status", "log"),
                  [[r["cell"], r["status"], r["log"] or "—"] for r in report["runs"]]),
    ]
    if failures is not None:
        parts += ["## Check", "passed" if not failures else
                  "\n".join(f"- {f}" for f in failures)]
    return "\n\n".join(p for p in parts if p) + "\n"


def write_outputs(report: dict[str, Any], out: Path, failures: Sequence[str] | None) -> list[Path]:
    """`REPORT_FILES` (report.md, report.json, cells.csv) in ``out``, each written then
    renamed."""
    rows = [[t, *r] for t in ("table1", "table2") for r in table_rows(report, t)]
    cells = io.StringIO(newline="")
    w = csv.writer(cells)
    w.writerow(["table", *TABLE_HEADER])
    w.writerows(rows)
    texts = (markdown(report, failures), json_text(report), cells.getvalue())
    return [write_atomic(out / name, text) for name, text in zip(REPORT_FILES, texts, strict=True)]


def remove_figures(out: Path) -> None:
    """Remove the `FIGURE_FILES` a previous run left in ``out`` (a run without figures
    must not show another run's)."""
    for name in FIGURE_FILES:
        if (out / name).is_file():
            (out / name).unlink()


def _generated_markers(name: str) -> tuple[str, str]:
    return (f"<!-- generated: {name} (fsmc-mj writes this section; do not edit) -->",
            f"<!-- end generated: {name} -->")


def write_generated_section(name: str, text: str, doc: Path | None = None) -> Path | None:
    """Replace the section between the ``generated: NAME`` markers of ``doc``
    (default: docs/reproduction.md of the source tree) by ``text``.

    Returns the file written, or None when there is no such file or it has no
    such markers (an installed package, or a section nobody asked for): tables
    in the docs come from runs, never typed.
    """
    doc = doc or shipped.path("docs", "reproduction.md")
    if not doc.is_file():
        return None
    start, end = _generated_markers(name)
    current = doc.read_text()
    head, sep, rest = current.partition(start)
    _, sep2, tail = rest.partition(end)
    if not (sep and sep2):
        return None
    return write_atomic(doc, f"{head}{start}\n{text.rstrip()}\n{end}{tail}")


def write_profile_section(profile: Profile, name: str, text: str,
                          doc: Path | None = None) -> Path | None:
    """`write_generated_section` for a result of ``profile``, only when it is a shipped
    profile loaded by name: the tracked docs describe the shipped profiles, never a
    user's file of the same name. None when nothing is written."""
    return write_generated_section(name, text, doc) if profile._shipped else None
