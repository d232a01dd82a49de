"""The torque figures (Figs. 6, 7 analogs): each law in its own panels and scale, with its
peak and total variation written in."""

from __future__ import annotations

import matplotlib.colors as mcolors
import numpy as np
import pytest

from fsmc_mj import paper
from fsmc_mj.figures import COLORS, TORQUE_LAWS, torque_note, torque_panels
from fsmc_mj.plant import JOINT_NAMES
from fsmc_mj.result import JOINT_ARRAYS, RunResult

N = 2001


def _hardware_run(controller: str, tau: np.ndarray) -> paper.CellRun:
    """A GAIN80 run commanding ``tau`` (N, 2), its torque metrics computed from it."""
    t = np.linspace(0.0, 10.0, N)
    arrays = {name: np.zeros((N, 2)) for name in JOINT_ARRAYS}
    arrays["tau_cmd"] = tau
    result = RunResult(t=t, **arrays)
    result.metrics = {
        joint: {"peak_torque": float(np.abs(tau[:, j]).max()),
                "tv_per_s": float(np.abs(np.diff(tau[:, j])).sum() / 10.0)}
        for j, joint in enumerate(JOINT_NAMES)
    }
    return paper.CellRun(paper.Cell("hardware", "GAIN80", controller), result, None)


@pytest.fixture(scope="module")
def runs() -> list[paper.CellRun]:
    chatter = np.where(np.arange(N) % 2, 1.0, -1.0)[:, None] * [55_000.0, 25_000.0]
    smooth = np.sin(np.linspace(0.0, 10.0, N))[:, None] * [700.0, 300.0]
    return [_hardware_run("smc", chatter), _hardware_run("fsmc", smooth)]


def test_torque_note_states_peak_and_total_variation() -> None:
    note = torque_note({"peak_torque": 55_123.4, "tv_per_s": 6.9e7})
    assert note == "peak |τ| 5.51e+04 N·m\ntotal variation 6.9e+07 N·m/s"


def test_each_law_has_its_own_panels_scale_and_numbers(runs: list[paper.CellRun]) -> None:
    fig = torque_panels(runs, "GAIN80", "Fig. 6 analog")
    by_law = {run.cell.controller: run.result for run in runs}
    axes = np.array(fig.axes).reshape(len(JOINT_NAMES) * len(TORQUE_LAWS), 2)
    rows = [(joint, law) for joint in JOINT_NAMES for law in TORQUE_LAWS]
    for (joint, law), (whole, zoom) in zip(rows, axes, strict=True):
        result = by_law[law]
        for ax in (whole, zoom):
            (line,) = ax.get_lines()  # one law per panel
            assert mcolors.same_color(line.get_color(), COLORS[law])
        # Its own scale: the axis spans this law's torque, not the other's.
        low, high = whole.get_ylim()
        peak = result.metrics[joint]["peak_torque"]
        assert peak <= max(-low, high) < 1.5 * peak
        texts = [text.get_text() for text in whole.texts]
        assert texts == [torque_note(result.metrics[joint])]
        assert law.upper() in whole.get_ylabel() and joint in whole.get_ylabel()
