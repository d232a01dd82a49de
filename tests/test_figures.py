"""The torque figures (Figs. 6, 7 analogs): each law in its own panels and scale, with its
peak and total variation written in."""

from __future__ import annotations

import matplotlib.colors as mcolors
import numpy as np
import pytest

from fsmc_mj import paper
from fsmc_mj.core.result import JOINT_ARRAYS, RunResult
from fsmc_mj.paper import figures
from fsmc_mj.paper.figures import COLORS, TORQUE_LAWS, torque_note, torque_panels
from tests.conftest import PAPER_JOINTS

N = 2001


#: An arm other than the paper's: its joints have other names, and there are three.
OTHER_JOINTS = ("shoulder", "elbow", "wrist")


def _hardware_run(controller: str, tau: np.ndarray, joints: tuple[str, ...],
                  cell: tuple[str, str] = ("hardware", "GAIN80")) -> paper.CellRun:
    """A run of ``cell`` commanding ``tau`` (N, joints), its torque metrics computed
    from it and a run group after the joints', as `fsmc_mj.core.metrics.compute` has it."""
    t = np.linspace(0.0, 10.0, N)
    arrays = {name: np.zeros((N, len(joints))) for name in JOINT_ARRAYS}
    arrays["tau_cmd"] = arrays["e"] = tau
    result = RunResult(t=t, **arrays)
    result.metrics = {
        **{joint: {"peak_torque": float(np.abs(tau[:, j]).max()),
                   "tv_per_s": float(np.abs(np.diff(tau[:, j])).sum() / 10.0)}
           for j, joint in enumerate(joints)},
        "run": {"samples": N},
    }
    return paper.CellRun(paper.Cell(*cell, controller), result, None)


@pytest.fixture(scope="module", params=[PAPER_JOINTS, OTHER_JOINTS], ids=["paper", "three"])
def joints(request: pytest.FixtureRequest) -> tuple[str, ...]:
    return request.param


@pytest.fixture(scope="module")
def runs(joints: tuple[str, ...]) -> list[paper.CellRun]:
    scale = np.arange(len(joints), 0, -1)
    chatter = np.where(np.arange(N) % 2, 1.0, -1.0)[:, None] * 25_000.0 * scale
    smooth = np.sin(np.linspace(0.0, 10.0, N))[:, None] * 300.0 * scale
    return [_hardware_run("smc", chatter, joints), _hardware_run("fsmc", smooth, joints)]


def test_torque_note_states_peak_and_total_variation() -> None:
    note = torque_note({"peak_torque": 55_123.4, "tv_per_s": 6.9e7})
    assert note == "peak |τ| 5.51e+04 N·m\ntotal variation 6.9e+07 N·m/s"


def test_each_law_has_its_own_panels_scale_and_numbers(runs: list[paper.CellRun],
                                                       joints: tuple[str, ...]) -> None:
    fig = torque_panels(runs, "GAIN80", "Fig. 6 analog")
    by_law = {run.cell.controller: run.result for run in runs}
    axes = np.array(fig.axes).reshape(len(joints) * len(TORQUE_LAWS), 2)
    rows = [(joint, law) for joint in joints for law in TORQUE_LAWS]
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


def test_error_figures_have_an_axis_per_joint(tmp_path, joints: tuple[str, ...],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    drawn = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: drawn.append(fig) or path)
    error = np.sin(np.linspace(0.0, 10.0, N))[:, None] * np.arange(1, len(joints) + 1)
    columns = list(paper.EXPERIMENTS["table1"])
    figures.fig3([_hardware_run(law, error, joints, ("table1", column))
                  for column in columns for law in ("smc", "fsmc")],
                 tmp_path / "fig3.png", steady_from=5.0)
    (fig,) = drawn
    titles = [ax.get_title() for ax in fig.axes if ax.get_xlabel() == "t (s)"]
    assert titles == [f"{column}: tracking error of {joint}"
                      for column in columns for joint in joints]
