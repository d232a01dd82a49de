"""The generalised-momentum observer against its equation: the residual of a healthy run is
the discretisation's alone, a constant unmodelled torque shows on its joint alone through
the first-order filter r_k = (1 − kT) r_{k−1} + kT τ_un, on the paper's arm (eq. 8) and on a
three-link chain with a MuJoCo model of its own (damping and Cᵀq̇ by differences)."""

from __future__ import annotations

import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.controllers import make_controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.observers import MomentumObserver
from fsmc_mj.core.result import RunResult
from tests.conftest import SCENARIOS

PAPER = SCENARIOS / "paper" / "cgf_20.yaml"
THREE_LINK = SCENARIOS.parent / "tests" / "scenarios" / "three_link.yaml"


def residuals(result: RunResult, model: DynamicsModel, gain: float) -> np.ndarray:
    """The observer run over a recorded run: sample k with the command of period k − 1."""
    observer = MomentumObserver(model, result.t[1] - result.t[0], np.full(model.n, gain))
    previous = np.zeros(model.n)
    out = []
    for q, qdot, tau in zip(result.q_measured, result.qdot_measured, result.tau_cmd,
                            strict=True):
        out.append(observer.step(q, qdot, previous))
        previous = tau
    return np.array(out)


def filtered_step(size: np.ndarray, gain: float, period: float, samples: int) -> np.ndarray:
    """r after ``samples`` periods of a constant τ_un = ``size`` from r = 0."""
    return size * (1.0 - (1.0 - gain * period) ** samples)


@pytest.mark.parametrize("gain", [20.0, 200.0])
def test_an_offset_fault_shows_on_its_joint_with_the_observer_time_constant(gain: float) -> None:
    sc = load_scenario(PAPER, ["duration=2.0", "metrics.steady_state_from=1.5",
                               "controller.kind=pd",
                               "faults=[{joint: joint1, kind: offset, value: 50.0, start: 1.0}]"])
    result = simulate(sc)
    r = residuals(result, PAPER_DYNAMICS, gain)
    onset = int(np.flatnonzero(result.t >= 1.0 - 1e-9)[0])
    assert np.abs(r[:onset]).max() < 1e-3  # healthy: the discretisation's residual alone
    for multiple in (1, 3):
        n = round(multiple / gain / sc.period)
        expected = filtered_step(50.0, gain, sc.period, n)
        # The fault acts over period `onset` on: sample onset + n has seen n periods of it.
        assert abs(r[onset + n, 0] - expected) < 1e-3 * 50.0
    assert abs(r[-1, 0] - 50.0) < 1e-3
    assert np.abs(r[:, 1]).max() < 1e-3  # joint 2 sees nothing: the alarm names joint 1


def test_on_a_three_link_chain_with_its_own_mujoco_model_it_finds_a_constant_torque() -> None:
    d = np.array([0.5, -0.3, 0.2])
    sc = load_scenario(THREE_LINK, [
        "duration=1.0", "faults=[]", "controller={kind: pd, model: {kind: mujoco}}",
        f"disturbance={{kind: constant, value: {d.tolist()}}}"])
    result = simulate(sc)
    model = make_controller(sc.controller, sc.period, sc.nominal_mjcf).model
    gain = 50.0
    r = residuals(result, model, gain)
    n = round(1.0 / gain / sc.period)
    np.testing.assert_allclose(r[n], filtered_step(d, gain, sc.period, n), rtol=0,
                               atol=2e-3 * np.abs(d).max())
    np.testing.assert_allclose(r[-1], d, rtol=0, atol=1e-3 * np.abs(d).max())
    healthy = simulate(load_scenario(THREE_LINK, [
        "duration=1.0", "faults=[]", "controller={kind: pd, model: {kind: mujoco}}"]))
    assert np.abs(residuals(healthy, model, gain)).max() < 1e-3 * np.abs(d).max()


def test_a_batch_of_rows_is_each_row_alone() -> None:
    rng = np.random.default_rng(1)
    q, qdot, tau = rng.normal(size=(3, 30, 2))
    gains = np.array([[30.0, 60.0], [100.0, 10.0]])
    stacked = MomentumObserver(PAPER_DYNAMICS, 1e-3, gains)
    alone = [MomentumObserver(PAPER_DYNAMICS, 1e-3, g) for g in gains]
    for k in range(30):
        rows = stacked.step(np.stack([q[k]] * 2), np.stack([qdot[k]] * 2),
                            np.stack([tau[k]] * 2))
        for i, one in enumerate(alone):
            assert np.array_equal(rows[i], one.step(q[k], qdot[k], tau[k]))
    stacked.reset()
    assert not stacked.estimate.any()


@pytest.mark.parametrize(("gain", "said"), [([0.0, 1.0], "gain must be in \\(0, 2/T\\)"),
                                            ([1.0, 2500.0], "gain must be in \\(0, 2/T\\)"),
                                            ([1.0], "gain must have shape")])
def test_a_gain_out_of_range_is_refused(gain, said) -> None:
    with pytest.raises(ValueError, match=said):
        MomentumObserver(PAPER_DYNAMICS, 1e-3, gain)
