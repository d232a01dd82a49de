"""Closed-loop behaviour of the paper's laws, fault-free, on the exact nominal model."""

from __future__ import annotations

import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.controllers import FSMC, PD, SMC
from fsmc_mj.core.dynamics import PaperDynamics
from fsmc_mj.core.model import ModelParams, computed_torque
from fsmc_mj.core.references import ReferenceSample, paper_sinusoid
from tests.conftest import base_scenario


def _run(controller: dict, **changes):
    return simulate(load_scenario(base_scenario(controller=controller, **changes)))


def test_pd_tracks_the_paper_sinusoid():
    r = _run({"kind": "pd"}, duration=5.0, metrics={"steady_state_from": 1.0})
    assert r.status == "ok"
    assert max(r.metrics[j]["max_steady_error"] for j in ("joint1", "joint2")) < 1e-3


def test_smc_tracks_the_paper_sinusoid_with_paper_gains():
    # λ = k = 1: s reaches 0 after |s(0)|/k = π s, then e decays like e^(-t).
    r = _run({"kind": "smc"}, duration=10.0, metrics={"steady_state_from": 8.0})
    assert r.status == "ok"
    assert max(r.metrics[j]["max_steady_error"] for j in ("joint1", "joint2")) < 0.02
    late = r.t > 5.0
    assert np.abs(r.s[late]).max() < 0.01  # on the surface (chattering band ~ k·T)


def test_smc_reaching_phase_follows_minus_k_sign_s():
    # Joint 2 starts off the surface (s = π); joint 1 starts on it and chatters,
    # which couples a few per cent of zero-order-hold error into joint 2.
    r = _run({"kind": "smc", "k": [2.0, 2.0]}, duration=1.0)
    s2 = r.s[:, 1]
    sdot = np.diff(s2) / 0.001
    reaching = np.abs(s2[:-1]) > 0.05
    assert reaching.sum() > 900
    assert np.abs(sdot[reaching] + 2.0 * np.sign(s2[:-1][reaching])).max() < 0.2


@pytest.mark.parametrize("derivative", ["caputo", "difference"])
def test_fsmc_sdot_follows_the_reaching_law(derivative):
    # Constant set point away from the start, ė(0) = 0: both D^(1+α) forms are exact.
    cfg = {"kind": "fsmc", "alpha": 0.5, "K": [5.0, 5.0], "epsilon": [2.0, 2.0],
           "phi": [0.5, 0.5], "fractional": {"method": "l1", "derivative": derivative}}
    r = _run(cfg, duration=1.0, reference={"kind": "constant", "value": [1.2, 0.3]},
             initial={"q": [1.0, 0.0], "qdot": [0.0, 0.0]})
    s = r.s
    sdot = np.diff(s, axis=0) / 0.001
    law = -(5.0 * s + 2.0 * np.tanh(s / 0.5))
    # Forward difference of s against the law at the mid-point of each period.
    mid = 0.5 * (law[1:] + law[:-1])
    scale = np.abs(mid).max()
    assert scale > 1.0
    assert np.abs(sdot[5:] - mid[5:]).max() < 0.02 * scale


def test_fsmc_tracks_the_paper_sinusoid():
    r = _run({"kind": "fsmc"}, duration=4.0, metrics={"steady_state_from": 3.0})
    assert r.status == "ok"
    assert max(r.metrics[j]["max_steady_error"] for j in ("joint1", "joint2")) < 0.05


def test_controllers_use_their_own_nominal_model():
    ref = paper_sinusoid()(0.3)
    q, qdot = np.array([0.9, 0.2]), np.array([0.1, 2.5])
    wrong = ModelParams(q01=5.0, gc1=12.0)
    for cls in (SMC, PD):
        exact = cls(0.001).compute(0.3, q, qdot, ref).tau
        mismatched = cls(0.001, model=PaperDynamics(wrong)).compute(0.3, q, qdot, ref).tau
        assert not np.allclose(exact, mismatched)
    # And a mismatched model changes the closed loop of a whole run.
    a = _run({"kind": "pd"}, duration=1.0)
    b = _run({"kind": "pd", "model": {"q01": 5.0}}, duration=1.0)
    assert np.abs(a.e - b.e).max() > 1e-3


def test_smc_torque_is_the_printed_law():
    ref = ReferenceSample(np.array([1.0, 0.5]), np.array([0.2, -0.1]), np.array([0.0, 1.0]))
    q, qdot = np.array([0.8, 0.7]), np.array([0.0, 0.3])
    tau = SMC(0.001, lam=(1.0, 1.0), k=(1.0, 1.0)).compute(0.0, q, qdot, ref).tau
    e, edot = ref.q - q, ref.qdot - qdot
    accel = ref.qddot + edot + np.sign(edot + e)
    assert np.allclose(tau, computed_torque(q, qdot, accel))


def test_fsmc_rejects_bad_arguments():
    with pytest.raises(ValueError, match="alpha"):
        FSMC(0.001, alpha=1.2)
    with pytest.raises(ValueError, match="derivative"):
        FSMC(0.001, derivative="nope")
