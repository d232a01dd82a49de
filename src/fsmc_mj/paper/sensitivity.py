"""How far each reading of the paper moves each cell of Tables 1 and 2.

``fsmc-mj paper --study sensitivity`` reruns the SMC and FSMC cells of Tables 1
and 2 once per `VARIANTS` entry (one interpretation flipped against the chosen
profile) and reports ours / baseline per cell. ``--study timestep`` does the same
for the physics step alone (the 1 kHz controller kept: integration error) and for
the physics step and control period together (1e-3, 5e-4, 2.5e-4 s): the reported
numbers must not be artefacts of the step. ``--study finestep`` reruns a few
cells (`FINE_CELLS`) with the physics step and control period refined together to
1e-4 and 1e-5 s (RK4): what the variable-step solver of the template the paper's
model comes from would have given.

`compare_readings` (``fsmc-mj paper --compare-readings``) runs the same cells under
every fault-model reading (`fsmc_mj.paper.READINGS`) and ranks the readings by their
distance to the paper: the geometric mean over cells and joints of
max(ours/paper, paper/ours).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from fsmc_mj import paper
from fsmc_mj.core import metrics


@dataclass(frozen=True)
class Variant:
    """One alternative reading: extra overrides for a cell, and the metric to read."""

    name: str
    what: str
    overrides: Callable[[paper.Cell], list[str]]
    metric: dict[str, str] | None = None  # table -> metric, when it differs


def _only(table: str | None = None, controller: str | None = None, *items: str):
    def pick(cell: paper.Cell) -> list[str]:
        hit = (table is None or cell.table == table) and (
            controller is None or cell.controller == controller)
        return list(items) if hit else []
    return pick


def _remaining_gain(cell: paper.Cell) -> list[str]:
    return paper.reading_overrides(cell, paper.Reading(cgf="remaining"))


VARIANTS: tuple[Variant, ...] = (
    Variant("cgf_as_remaining_gain", "CGF read as the remaining gain: ρ = CGF", _remaining_gain),
    Variant("alpha_0.3", "FSMC α = 0.3", _only(None, "fsmc", "controller.alpha=0.3")),
    Variant("alpha_0.8", "FSMC α = 0.8", _only(None, "fsmc", "controller.alpha=0.8")),
    Variant("start_on_reference", "sinusoid runs start on q_d(0), q̇_d(0)",
            _only("table1", None, "initial.from_reference=true")),
    Variant("step_amplitude_0.5", "step of 0.5 rad", _only("table2", None,
                                                           "reference.final=[0.5, 0.5]")),
    Variant("steady_from_5s", "steady state from t = 5 s",
            _only("table1", None, "metrics.steady_state_from=5.0")),
    Variant("band_settling", "Table 2 time = settling (last exit) instead of first entry",
            lambda cell: [], {"table2": "settling_time"}),
    Variant("euler", "semi-implicit Euler instead of RK4", lambda cell: ["integrator=euler"]),
    Variant("fractional_l1", "full-memory L1 instead of SOE",
            _only(None, "fsmc", "controller.fractional.method=l1")),
    Variant("fractional_gl", "Grünwald–Letnikov (on e − e(0))",
            _only(None, "fsmc", "controller.fractional.method=gl")),
    Variant("fractional_oustaloup", "Oustaloup N = 5, 1e-3..1e3 rad/s",
            _only(None, "fsmc", "controller.fractional.method=oustaloup")),
    Variant("derivative_difference", "D^(1+α)e as the difference of D^α e",
            _only(None, "fsmc", "controller.fractional.derivative=difference")),
)

TIMESTEPS: tuple[float, ...] = (1e-3, 5e-4, 2.5e-4)
#: Steps of ``--study finestep`` (physics and control together, RK4) and its cells.
FINE_STEPS: tuple[float, ...] = (1e-3, 1e-4, 1e-5)
FINE_CELLS: tuple[paper.Cell, ...] = tuple(
    paper.Cell(table, column, ctrl)
    for table, column in (("table1", "CGF60"), ("table2", "CDF50")) for ctrl in ("smc", "fsmc"))
STUDIES = ("sensitivity", "timestep", "finestep")
#: The penalty of `distance` for a missing or non-finite value (as in calibrate).
MISSING_RATIO = 100.0
#: Relative agreement under which `readings_markdown` calls two readings' cells the
#: same: a sign-switching law turns rounding-level differences into chattering that
#: differs in the last digits.
SAME = 1e-6


def fine_step(dt: float) -> list[str]:
    """Overrides of ``--study finestep``: physics step and control period ``dt``, RK4."""
    return [f"timestep={dt!r}", f"control_period={dt!r}", "integrator=rk4"]


def _cells() -> list[paper.Cell]:
    return [c for c in paper.all_cells(("smc", "fsmc")) if c.table != "hardware"]


def _values(runs: Sequence[paper.CellRun], metric: dict[str, str]) -> dict[str, float]:
    out = {}
    for run in runs:
        for joint in metrics.joints_of(run.result.metrics):
            ok = run.result.status == "ok"
            value = run.result.metrics[joint][metric[run.cell.table]] if ok else math.nan
            out[f"{run.cell.key}.{joint}"] = value
    return out


def _run(profile, extra, workers, metric, cells: Sequence[paper.Cell] | None = None
         ) -> dict[str, float]:
    runs = paper.run_cells(list(cells or _cells()), profile, workers=workers, extra=extra)
    return _values(runs, metric)


def study(kind: str, profile: paper.Profile, expected: paper.Expected,
          workers: int | None = None) -> dict[str, dict[str, float]]:
    """Values per variant (``baseline`` first): ``{variant: {cell.joint: value}}``."""
    metric = dict(expected.metric)
    if kind == "finestep":
        results = {"baseline": _run(profile, None, workers, metric, FINE_CELLS)}
        for dt in FINE_STEPS[1:]:
            step = fine_step(dt)
            results[f"rk4 {dt:g}"] = _run(profile, lambda cell, s=step: s, workers, metric,
                                          FINE_CELLS)
        return results
    results = {"baseline": _run(profile, None, workers, metric)}
    if kind == "sensitivity":
        for v in VARIANTS:
            results[v.name] = _run(profile, v.overrides, workers, {**metric, **(v.metric or {})})
    elif kind == "timestep":
        # Physics step alone (the 1 kHz controller kept): integration error. Both
        # together: the sampled-data controller itself changes.
        for dt in TIMESTEPS[1:]:
            for name, step in ((f"physics {dt:g}", [f"timestep={dt}",
                                                    f"control_period={TIMESTEPS[0]}"]),
                               (f"both {dt:g}", [f"timestep={dt}", f"control_period={dt}"])):
                results[name] = _run(profile, lambda cell, s=step: s, workers, metric)
    else:
        raise ValueError(f"unknown study {kind!r}")
    return results


def markdown(kind: str, results: dict[str, dict[str, float]]) -> str:
    """One row per cell and joint: the baseline value and each variant's ratio to it
    (``= value`` where either is not finite, e.g. a run that never enters the band)."""
    names = [n for n in results if n != "baseline"]
    what = {v.name: v.what for v in VARIANTS}
    head = ["cell", "baseline", *names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, base in results["baseline"].items():
        cols = [key, f"{base:.3g}"]
        for n in names:
            v = results[n][key]
            ratio = v / base if base and math.isfinite(base) and math.isfinite(v) else math.nan
            # No ratio (a baseline or value that is inf or missing): show the value itself.
            cols.append(f"= {v:.3g}" if math.isnan(ratio) else f"×{ratio:.3g}")
        lines.append("| " + " | ".join(cols) + " |")
    legend = [f"- `{n}`: {what.get(n, n)}" for n in names]
    title = {
        "sensitivity": "Sensitivity: value under each reading divided by the baseline",
        "timestep": "Time-step convergence: value / value at 1 ms (physics step alone, or "
                    "physics step and control period together)",
        "finestep": "Fine-step check: value / value at 1 ms, physics step and control period "
                    "refined together (RK4)",
    }[kind]
    return "\n".join([f"## {title}", "", *legend, "", *lines, ""])


# ------------------------------------------------------------ fault-model readings


def distance(values: dict[str, float], expected: paper.Expected) -> float:
    """Geometric mean over cells and joints of max(ours/paper, paper/ours).

    ``values`` maps ``table.column.LAW.joint`` to ours; a missing, non-finite or
    non-positive value counts as a ratio of `MISSING_RATIO`. 1 is the paper exactly;
    NaN when there are no values.
    """
    logs = []
    for key, ours in values.items():
        ratio = expected.log_ratio(ours, *key.split("."))
        logs.append(math.log(MISSING_RATIO) if ratio is None else abs(ratio))
    return math.exp(sum(logs) / len(logs)) if logs else math.nan


def compare_readings(profile: paper.Profile, expected: paper.Expected,
                     workers: int | None = None) -> dict[str, dict[str, float]]:
    """Values of the Table 1 and 2 cells under each `fsmc_mj.paper.READINGS` entry,
    in place of the profile's own reading: ``{reading: {cell.joint: value}}``."""
    metric = dict(expected.metric)
    return {name: _run(profile.model_copy(update={"reading": reading}), None, workers, metric)
            for name, reading in paper.READINGS.items()}


def _same(a: dict[str, float], b: dict[str, float]) -> bool:
    """Whether two studies' values agree to `SAME` (relative) in every cell."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or math.isclose(a[k], b[k], rel_tol=SAME) for k in a)


def ranking(results: dict[str, dict[str, float]], expected: paper.Expected
            ) -> list[tuple[str, float]]:
    """(reading, `distance`) pairs, closest to the paper first."""
    return sorted(((name, distance(values, expected)) for name, values in results.items()),
                  key=lambda item: item[1])


def readings_markdown(profile: paper.Profile, results: dict[str, dict[str, float]],
                      expected: paper.Expected) -> str:
    """Every cell's paper value and its value under each reading, then the ranking."""
    names = list(results)
    head = ["cell", "paper", *names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in results[names[0]]:
        target = expected.paper(*key.split("."))
        lines.append("| " + " | ".join([key, f"{target:g}", *(
            f"{results[n][key]:.3g}" for n in names)]) + " |")
    ranked = ranking(results, expected)
    rank_lines = ["| rank | reading | distance to the paper | Table 1 only | Table 2 only "
                  "| same values as |", "|---|---|---|---|---|---|"]
    for i, (name, d) in enumerate(ranked, 1):
        per_table = [distance({k: v for k, v in results[name].items() if k.startswith(t)},
                              expected) for t in ("table1", "table2")]
        same = [f"`{n}`" for n in names if n != name and _same(results[n], results[name])]
        shown = ["—" if math.isnan(x) else f"×{x:.4g}" for x in (d, *per_table)]
        rank_lines.append(f"| {i} | `{name}` | {' | '.join(shown)} | "
                          f"{', '.join(same) or '—'} |")
    legend = [f"- `{n}`: {json.dumps(r.model_dump())}" for n, r in paper.READINGS.items()]
    return "\n".join([
        f"### Profile `{profile.name}`: every cell under each fault-model reading", "",
        *legend, "", *lines, "",
        "Distance: geometric mean over the 28 cells and joints of max(ours/paper, "
        f"paper/ours); a missing value counts as ×{MISSING_RATIO:g}.", "", *rank_lines, ""])
