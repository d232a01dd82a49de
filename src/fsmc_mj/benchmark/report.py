"""The benchmark's report: ``report.md`` and a self-contained ``report.html``.

Tables come from `fsmc_mj.benchmark.stats.summarize` (the leaderboard, per tier
the mean and 95 % interval of every reported metric with Holm-corrected significance
marks against the reference); the HTML adds a box plot per metric and, per scenario,
the traces of the first seed (true ‖e‖ and ‖τ_cmd‖ of every controller, simulated
again: a run is deterministic). Plots are PNG embedded as base64: no file beside
the page, no network.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from fsmc_mj.benchmark.stats import ALPHA, DIAGNOSIS_ROWS, scored
from fsmc_mj.benchmark.suite import TIERS, Suite
from fsmc_mj.core.io import write_atomic
from fsmc_mj.core.metrics import format_value

#: Marks of a controller significantly better / worse than the reference (Holm p < α).
BETTER, WORSE = "▼", "▲"


def _png(fig: Any) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, metadata={"Software": None})
    return base64.b64encode(buffer.getvalue()).decode()


def _cell(cell: dict[str, Any], test: dict[str, Any] | None) -> str:
    """``mean [low, high]`` with the significance mark and the runs not counted."""
    if cell["mean"] is None:
        text = "n/a" if cell["missing"] and not cell["nonfinite"] else "—"
    elif cell["note"]:
        text = f"{format_value(cell['mean'])} ({cell['note']})"
    else:
        text = (f"{format_value(cell['mean'])} [{format_value(cell['low'])}, "
                f"{format_value(cell['high'])}]")
    if test is not None and test["p_holm"] is not None and test["p_holm"] < ALPHA:
        text += " " + (BETTER if test["direction"] < 0 else WORSE)
    if cell["nonfinite"]:
        text += f" ({cell['nonfinite']} never)"
    return text


def _rate(f: dict[str, Any]) -> str:
    if f["rate"] is None:
        return "—"
    return (f"{f['k']}/{f['n']} = {format_value(f['rate'])} "
            f"[{format_value(f['low'])}, {format_value(f['high'])}]")


def _sections(suite: Suite) -> dict[str, dict[str, Any]]:
    """Each controller's section as its runs got it (tuned ones included), from the
    ``controller=`` override of its first run."""
    out: dict[str, dict[str, Any]] = {}
    for point in suite.points:
        name = point.values["controller"]
        if name not in out:
            text = next(o for o in point.overrides if o.startswith("controller="))
            section = json.loads(text.partition("=")[2])
            if "model" not in suite.spec.controllers[suite.spec.entries[name]]:
                section.pop("model", None)  # the scenario's own, not the suite's
            out[name] = section
    return out


def tables(suite: Suite, summary: dict[str, Any]) -> list[tuple[str, list[str], list[list[str]]]]:
    """The report's tables as (title, header, rows): the leaderboard, then one per
    scenario (a row per metric, a column per controller), grouped by tier."""
    spec = suite.spec
    rank = summary["ranking"]
    board = [[str(i + 1), c, format_value(rank["mean_rank"][c]),
              _rate(summary["failures_all"][c])] for i, c in enumerate(rank["order"])]
    friedman = (f"Friedman χ² = {format_value(rank['statistic'])}, p = "
                f"{format_value(rank['p'])}" if rank["p"] is not None else rank["note"])
    out = [(f"Leaderboard: mean rank on {spec.primary} over {rank['blocks']} "
            f"(scenario, seed) blocks, failures ranked worst ({friedman})",
            ["rank", "controller", "mean rank", "failures [95 % CI]"], board),
           ("Controllers as run (without the scenario's nominal model)", ["controller", "section"],
            [[c, json.dumps(section)] for c, section in _sections(suite).items()])]
    if "calibration" in summary:
        cal = summary["calibration"]
        out.append((f"Detection thresholds calibrated on {cal['runs']} fault-free runs "
                    f"(seeds {cal['seeds']}, {format_value(cal['quiet_time'])} s scored) for "
                    f"{format_value(cal['false_alarm_rate'])} false alarms per s over the arm",
                    ["joint", "threshold h0, N·m", "false alarms per s at h0"],
                    [[str(j + 1), format_value(h), format_value(r)] for j, (h, r) in
                     enumerate(zip(cal["threshold"], cal["rate"], strict=True))]))
        out.append(("ROC of the calibrated threshold: detection on the faulty runs (passive) "
                    "against false alarms on the calibration runs",
                    ["controller", "AUC", "faults"],
                    [[c, format_value(r["auc"]), str(r["faults"])]
                     for c, r in summary["roc"].items()]))
    for tier in TIERS:
        for s, entry in spec.scenarios.items():
            if entry.tier != tier:
                continue
            tests, cells = summary["tests"][s], summary["cells"][s]
            names = [f"{c} (reference)" if c == spec.reference else c for c in spec.entries]
            rows = [["failures", *(_rate(summary["failures"][s][c]) for c in spec.entries)]]
            rows += [[m, *(_cell(cells[c][m], tests[m].get(c)) for c in spec.entries)]
                     for m in spec.reported]
            out.append((f"{tier}: {s}", ["metric", *names], rows))
            if "diagnosis" in summary:
                out.append((f"{tier}: {s}, fault diagnosis", ["score", *spec.entries],
                            _diagnosis_rows(summary["diagnosis"][s], list(spec.entries))))
    return out


#: The diagnosis table's row labels (`fsmc_mj.benchmark.stats.DIAGNOSIS_ROWS`).
DIAGNOSIS_LABELS = {
    "detection": "detection rate (detected / observable) [95 % CI]",
    "delay": "delay of the detected, s",
    "false_alarms_per_s": "false alarms per s",
    "isolation": "isolation accuracy (own joint / detected) [95 % CI]",
    "rho_error": "mean |ρ̂ − ρ|",
    "offset_error": "mean |T̂_off − T_off|, N·m",
}


def _diagnosis_rows(cells: dict[str, Any], entries: list[str]) -> list[list[str]]:
    """A row per `DIAGNOSIS_ROWS` score, a column per entry: rates as `_rate`, the rest
    as `_cell`."""
    rows = []
    for key in DIAGNOSIS_ROWS:
        text = [(_rate if key in ("detection", "isolation") else _diagnosis_value)(
            cells[c][key]) for c in entries]
        rows.append([DIAGNOSIS_LABELS[key], *text])
    return rows


def _diagnosis_value(cell: dict[str, Any]) -> str:
    return _cell({**cell, "missing": 0, "nonfinite": 0}, None)


def _markdown(suite: Suite, summary: dict[str, Any]) -> str:
    lines = [f"# Benchmark: {suite.path.name}", "", suite.spec.description or "", "",
             f"Seeds: {len(suite.seeds)}; reference: {suite.spec.reference}; primary "
             f"metric: {suite.spec.primary}; suite sha256 {suite.sha[:12]}. Cells: mean "
             f"[95 % bootstrap interval]; {BETTER}/{WORSE}: lower/higher than the "
             f"reference, paired Wilcoxon, Holm p < {ALPHA}.", ""]
    for title, header, rows in tables(suite, summary):
        lines += [f"## {title}", "", "| " + " | ".join(header) + " |",
                  "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    return "\n".join(lines)


def _boxes(suite: Suite, rows: list[dict[str, Any]], metric: str) -> str:
    from matplotlib.figure import Figure

    spec = suite.spec
    scenarios = list(spec.scenarios)
    fig = Figure(figsize=(min(3.2 * len(scenarios), 16), 3.8), layout="constrained")
    axes = fig.subplots(1, len(scenarios), squeeze=False)[0]
    for ax, s in zip(axes, scenarios, strict=True):
        data = [[v for r in rows if r["scenario"] == s and r["controller"] == c
                 and (v := scored(r, metric)) is not None] for c in spec.entries]
        if any(data):
            ax.boxplot([d if d else [np.nan] for d in data], tick_labels=list(spec.entries))
        else:
            ax.text(0.5, 0.5, "no finite value", ha="center", va="center",
                    transform=ax.transAxes)
            ax.set_xticks([])
        ax.set_title(s, fontsize=9)
        ax.tick_params(labelsize=8)
        ax.tick_params(axis="x", labelrotation=60)  # several names side by side
    axes[0].set_ylabel(metric)
    return _png(fig)


def _traces(suite: Suite, scenario: str) -> str:
    from matplotlib.figure import Figure

    from fsmc_mj.core.sim import simulate

    fig = Figure(figsize=(10, 3.4), layout="constrained")
    ax_e, ax_t = fig.subplots(1, 2)
    seed = suite.seeds[0]
    for point in suite.points:
        v = point.values
        if v["scenario"] != scenario or v["seed"] != seed:
            continue
        run = simulate(point.scenario)
        ax_e.plot(run.t, np.linalg.norm(run.e, axis=1), label=v["controller"], lw=1)
        ax_t.plot(run.t, np.linalg.norm(run.tau_cmd, axis=1), label=v["controller"], lw=0.8)
        for onset in {f.start for f in point.scenario.faults}:  # equal for every controller
            ax_e.axvline(onset, color="0.6", lw=0.6, ls="--")
    ax_e.set(xlabel="t, s", ylabel="‖e‖ (true), rad", yscale="log",
             title=f"{scenario}, seed {seed}: tracking error")
    ax_t.set(xlabel="t, s", ylabel="‖τ_cmd‖, N·m", title="commanded torque")
    ax_e.legend(fontsize=8)
    return _png(fig)


def _roc(summary: dict[str, Any]) -> str:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 4.0), layout="constrained")
    ax = fig.subplots()
    for law, curve in summary["roc"].items():
        ax.plot(curve["false_alarm_rate"], curve["detection"], marker=".", lw=1,
                label=f"{law} (AUC {format_value(curve['auc'])})")
    ax.axvline(summary["calibration"]["false_alarm_rate"], color="0.6", lw=0.6, ls="--")
    ax.set(xlabel="false alarms per s (calibration runs)", ylabel="detection rate",
           title="ROC; dashed: the calibrated rate")
    ax.legend(fontsize=8)
    return _png(fig)


def _html_table(title: str, header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<h2>{html.escape(title)}</h2><table><tr>{head}</tr>{body}</table>"


STYLE = """body{font-family:DejaVu Sans,sans-serif;margin:2em;max-width:1400px}
table{border-collapse:collapse;margin-bottom:1.5em;font-size:13px}
td,th{border:1px solid #bbb;padding:3px 8px;text-align:left}th{background:#eee}
img{max-width:100%}h2{font-size:17px;margin-top:1.6em}"""


def write_report(suite: Suite, rows: list[dict[str, Any]], summary: dict[str, Any],
                 out_dir: Path) -> Path:
    """Write ``report.md`` and ``report.html`` into ``out_dir``; returns the HTML's path."""
    markdown = _markdown(suite, summary)
    write_atomic(out_dir / "report.md", markdown + "\n")
    parts = [f"<h1>Benchmark: {html.escape(suite.path.name)}</h1>",
             f"<p>{html.escape(markdown.splitlines()[4])}</p>"]
    parts += [_html_table(*t) for t in tables(suite, summary)]
    if "roc" in summary:
        parts.append(f"<h2>ROC</h2><img alt='ROC' src='data:image/png;base64,{_roc(summary)}'>")
    parts.append("<h2>Box plots (runs not failed)</h2>")
    parts += [f"<h3>{html.escape(m)}</h3><img alt='{html.escape(m)}' "
              f"src='data:image/png;base64,{_boxes(suite, rows, m)}'>"
              for m in suite.spec.reported]
    parts.append(f"<h2>Time traces (seed {suite.seeds[0]})</h2>")
    parts += [f"<h3>{html.escape(s)}</h3><img alt='{html.escape(s)}' "
              f"src='data:image/png;base64,{_traces(suite, s)}'>"
              for s in suite.spec.scenarios]
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Benchmark "
            f"{html.escape(suite.path.name)}</title><style>{STYLE}</style></head><body>"
            + "\n".join(parts) + "</body></html>\n")
    return write_atomic(out_dir / "report.html", page)
