"""PNG analogs of the paper's Figs. 3, 4, 6 and 7 from the runs of ``fsmc-mj paper``.

Plotting only: every number drawn comes from a `RunResult`.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI or servers
import matplotlib.pyplot as plt
import numpy as np

from fsmc_mj.core.io import write_atomic
from fsmc_mj.core.metrics import joints_of
from fsmc_mj.paper import EXPERIMENTS, FIGURE_FILES, LABELS, CellRun

COLORS = {"smc": "tab:red", "fsmc": "tab:blue", "pd": "tab:gray"}


def _by_cell(runs: Sequence[CellRun]) -> dict[tuple[str, str], dict[str, CellRun]]:
    out: dict[tuple[str, str], dict[str, CellRun]] = {}
    for run in runs:
        out.setdefault((run.cell.table, run.cell.column), {})[run.cell.controller] = run
    return out


def _save(fig: plt.Figure, path: Path) -> Path:
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=110)
    plt.close(fig)
    return write_atomic(path, png.getvalue())


def _error_grid(runs: Sequence[CellRun], table: str, path: Path, row_height: float,
                draw: Callable[[plt.Axes, dict[str, CellRun], int], str], legend: str) -> Path:
    """One row per column of ``table``, one axis per joint; ``draw`` plots a cell and
    returns its title suffix."""
    cells = _by_cell(runs)
    columns = list(EXPERIMENTS[table])
    joints = joints_of(runs[0].result.metrics)
    fig, axes = plt.subplots(len(columns), len(joints),
                             figsize=(5.5 * len(joints), row_height * len(columns)),
                             squeeze=False)
    for row, column in enumerate(columns):
        for j, joint in enumerate(joints):
            ax = axes[row, j]
            suffix = draw(ax, cells[(table, column)], j)
            ax.set_title(f"{column}: tracking error of {joint}{suffix}", fontsize=9)
            ax.set_xlabel("t (s)")
            ax.set_ylabel("e (rad)")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc=legend, fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def fig3(runs: Sequence[CellRun], path: Path, steady_from: float) -> Path:
    """Joint tracking errors under each CGF, SMC vs FSMC (and PD), with a steady-state inset."""

    def draw(ax: plt.Axes, cell: dict[str, CellRun], j: int) -> str:
        inset = ax.inset_axes([0.55, 0.55, 0.42, 0.4])
        for ctrl, run in cell.items():
            r = run.result
            ax.plot(r.t, r.e[:, j], color=COLORS[ctrl], lw=0.8, label=LABELS[ctrl])
            late = r.t >= steady_from
            inset.plot(r.t[late], r.e[late, j], color=COLORS[ctrl], lw=0.6)
        # Zoom on the FSMC's steady-state band, as the paper's yellow insets do.
        fsmc = cell["fsmc"].result
        late = fsmc.t >= steady_from
        bound = 1.5 * float(np.abs(fsmc.e[late, j]).max()) if late.any() else 0.0
        if bound > 0:
            inset.set_ylim(-bound, bound)
        inset.set_title(f"t ≥ {steady_from:g} s (zoom on FSMC)", fontsize=7)
        inset.tick_params(labelsize=6)
        return ""

    return _error_grid(runs, "table1", path, 3.0, draw, "lower left")


def fig4(runs: Sequence[CellRun], path: Path, band: float, horizon: float = 2.0) -> Path:
    """Joint errors after the step under each CDF with the ±band·step lines drawn."""

    def draw(ax: plt.Axes, cell: dict[str, CellRun], j: int) -> str:
        for ctrl, run in cell.items():
            r = run.result
            shown = r.t <= horizon
            ax.plot(r.t[shown], r.e[shown, j], color=COLORS[ctrl], lw=0.9, label=LABELS[ctrl])
        r = cell["fsmc"].result
        size = float(abs(r.q_ref[-1, j] - r.q[0, j])) or 1.0  # the step, from rest
        for sign in (1, -1):
            ax.axhline(sign * band * size, color="k", ls=":", lw=0.8)
        return f" ({band:.0%} band dotted)"

    return _error_grid(runs, "table2", path, 2.6, draw, "upper right")


#: The laws compared in Figs. 6 and 7, each drawn in its own panels.
TORQUE_LAWS = ("smc", "fsmc")


def torque_note(metrics: dict[str, float]) -> str:
    """What a torque panel states about one joint's torque: its peak |τ| and its total
    variation per second (the run's ``peak_torque`` and ``tv_per_s`` metrics)."""
    return (f"peak |τ| {metrics['peak_torque']:.3g} N·m\n"
            f"total variation {metrics['tv_per_s']:.3g} N·m/s")


def torque_panels(runs: Sequence[CellRun], column: str, title: str,
                  zoom: tuple[float, float] = (5.0, 5.2)) -> plt.Figure:
    """Commanded torque of each joint under each of `TORQUE_LAWS` (Figs. 6, 7 show the
    voltage): a row per joint and law, each on its own scale (the calibrated SMC
    switches tens of kN·m, which would flatten the FSMC's torque on a shared axis), the
    whole run on the left with `torque_note` written in, a short steady-state window
    on the right so the ripple of each law is visible."""
    cells = _by_cell(runs)[("hardware", column)]
    joints = joints_of(cells[TORQUE_LAWS[0]].result.metrics)
    rows = [(j, joint, ctrl) for j, joint in enumerate(joints) for ctrl in TORQUE_LAWS]
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 2.3 * len(rows)), sharex="col",
                             gridspec_kw={"width_ratios": (2, 1)}, squeeze=False)
    for row, (j, joint, ctrl) in enumerate(rows):
        r = cells[ctrl].result
        for col, window in enumerate((None, zoom)):
            ax = axes[row, col]
            shown = slice(None) if window is None else (r.t >= window[0]) & (r.t <= window[1])
            ax.plot(r.t[shown], r.tau_cmd[shown, j], color=COLORS[ctrl], lw=0.7)
            ax.grid(alpha=0.3)
        axes[row, 0].set_ylabel(f"{LABELS[ctrl]}: τ {joint}\n(N·m)", fontsize=9)
        axes[row, 0].text(0.01, 0.95, torque_note(r.metrics[joint]),
                          transform=axes[row, 0].transAxes, va="top", fontsize=8,
                          bbox={"boxstyle": "round", "fc": "white", "alpha": 0.85})
    axes[0, 0].set_title(f"{title} (each law on its own scale)", fontsize=10)
    axes[0, 1].set_title(f"zoom: {zoom[0]:g}–{zoom[1]:g} s", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def torque_figure(runs: Sequence[CellRun], column: str, path: Path, title: str,
                  zoom: tuple[float, float] = (5.0, 5.2)) -> Path:
    """`torque_panels` saved to ``path``."""
    return _save(torque_panels(runs, column, title, zoom), path)


def write_figures(runs: Sequence[CellRun], out: Path, steady_from: float, band: float
                  ) -> list[Path]:
    """The `FIGURE_FILES` in ``out``."""
    path3, path4, path6, path7 = (out / name for name in FIGURE_FILES)
    return [
        fig3(runs, path3, steady_from),
        fig4(runs, path4, band),
        torque_figure(runs, "GAIN80", path6,
                      "Fig. 6 analog: commanded torque, actuators at 80 % output"),
        torque_figure(runs, "OFFSET300", path7,
                      "Fig. 7 analog: commanded torque, 300 N·m deviation fault"),
    ]
