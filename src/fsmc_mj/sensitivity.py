"""How far each reading of the paper moves each cell of Tables 1 and 2.

``fsmc-mj paper --study sensitivity`` reruns the SMC and FSMC cells of Tables 1
and 2 once per `VARIANTS` entry (one interpretation flipped against the chosen
profile) and reports ours / baseline per cell. ``--study timestep`` does the same
for the physics step alone (the 1 kHz controller kept: integration error) and for
the physics step and control period together (1e-3, 5e-4, 2.5e-4 s): the reported
numbers must not be artefacts of the step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from fsmc_mj import paper
from fsmc_mj.plant import JOINT_NAMES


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
    if cell.table != "table1":
        return []
    rho = int(cell.column.removeprefix("CGF")) / 100
    return [f"faults.0.value={rho}", f"faults.1.value={rho}"]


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


def _cells() -> list[paper.Cell]:
    return [c for c in paper.all_cells(("smc", "fsmc")) if c.table != "hardware"]


def _values(runs: Sequence[paper.CellRun], metric: dict[str, str]) -> dict[str, float]:
    out = {}
    for run in runs:
        for joint in JOINT_NAMES:
            ok = run.result.status == "ok"
            value = run.result.metrics[joint][metric[run.cell.table]] if ok else math.nan
            out[f"{run.cell.key}.{joint}"] = value
    return out


def _run(profile, extra, workers, metric) -> dict[str, float]:
    cells = _cells()
    runs = paper.run_cells(cells, profile, workers=workers, extra=extra)
    return _values(runs, metric)


def study(kind: str, profile: paper.Profile, expected: paper.Expected,
          workers: int | None = None) -> dict[str, dict[str, float]]:
    """Values per variant (``baseline`` first): ``{variant: {cell.joint: value}}``."""
    metric = dict(expected.metric)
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
    """One row per cell and joint: the baseline value and each variant's ratio to it."""
    names = [n for n in results if n != "baseline"]
    what = {v.name: v.what for v in VARIANTS}
    head = ["cell", "baseline", *names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, base in results["baseline"].items():
        cols = [key, f"{base:.3g}"]
        for n in names:
            v = results[n][key]
            ratio = v / base if base and math.isfinite(base) and math.isfinite(v) else math.nan
            cols.append("—" if math.isnan(ratio) else f"×{ratio:.3g}")
        lines.append("| " + " | ".join(cols) + " |")
    legend = [f"- `{n}`: {what.get(n, n)}" for n in names]
    title = ("Sensitivity: value under each reading divided by the baseline"
             if kind == "sensitivity" else
             "Time-step convergence: value / value at 1 ms (physics step alone, or physics "
             "step and control period together)")
    return "\n".join([f"## {title}", "", *legend, "", *lines, ""])
