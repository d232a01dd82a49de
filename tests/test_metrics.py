"""Metrics on hand-made signals whose values are known."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.metrics import band_times, compute, hf_power_share, lyapunov_violation_share
from fsmc_mj.result import JOINT_ARRAYS, RunResult
from tests.conftest import base_scenario


def _result(t, e, tau=None, s=None) -> RunResult:
    n = len(t)
    arrays = {name: np.zeros((n, 2)) for name in JOINT_ARRAYS}
    arrays["e"] = e
    if tau is not None:
        arrays["tau_cmd"] = tau
    if s is not None:
        arrays["s"] = s
    return RunResult(t=t, **arrays)


def test_band_times():
    t = np.arange(0, 2, 0.01)
    e = np.exp(-5 * t)  # enters 5 % at ln(20)/5 = 0.599 s and stays
    entry, settle = band_times(t, e, 0.0, 1.0, 0.05)
    assert entry == pytest.approx(0.6, abs=0.011) and settle == pytest.approx(0.6, abs=0.011)
    e2 = e.copy()
    e2[(t > 1.0) & (t < 1.2)] = 0.2  # leaves the band again: settling is later, entry not
    entry2, settle2 = band_times(t, e2, 0.0, 1.0, 0.05)
    assert entry2 == entry and settle2 == pytest.approx(1.2, abs=0.011)
    assert band_times(t, np.ones_like(t), 0.0, 1.0, 0.05) == (math.inf, math.inf)
    assert math.isnan(band_times(t, e, 0.0, 0.0, 0.05)[0])


def test_error_metrics_on_known_signal():
    sc = load_scenario(base_scenario(duration=2.0, metrics={"steady_state_from": 1.0}))
    t = np.arange(2000) * 0.001
    e = np.stack([np.where(t < 1.0, 0.5, 0.1), -np.sin(2 * np.pi * t)], -1)
    m = compute(_result(t, e), sc)
    assert m["joint1"]["max_abs_error"] == 0.5
    assert m["joint1"]["max_steady_error"] == 0.1
    assert m["joint1"]["iae"] == pytest.approx(0.5 + 0.1, rel=1e-9)
    assert m["joint2"]["rmse"] == pytest.approx(1 / math.sqrt(2), rel=1e-6)
    assert m["joint1"]["itae"] == pytest.approx(0.5 * 0.5 + 0.1 * (4 - 1) / 2, rel=1e-3)


def test_chattering_measures():
    dt = 0.001
    t = np.arange(4000) * dt
    smooth = np.sin(2 * np.pi * 1.0 * t)
    chatter = smooth + 0.5 * np.sign(np.sin(2 * np.pi * 100.0 * t))
    assert hf_power_share(smooth, dt, 20.0) < 1e-6
    assert hf_power_share(chatter, dt, 20.0) > 0.3
    sc = load_scenario(base_scenario(duration=4.0))
    m = compute(_result(t, np.zeros((4000, 2)), tau=np.stack([smooth, chatter], -1)), sc)
    # TV of sin over 4 periods is 4·4 = 16 → 4 per second.
    assert m["joint1"]["tv_per_s"] == pytest.approx(4.0, rel=1e-3)
    assert m["joint2"]["tv_per_s"] > 50 * m["joint1"]["tv_per_s"]
    assert m["joint1"]["control_energy"] == pytest.approx(2.0, rel=1e-3)


def test_lyapunov_monitor():
    t = np.arange(1000) * 0.001
    decaying = np.stack([np.exp(-t), np.exp(-2 * t)], -1)
    assert lyapunov_violation_share(decaying, 0.01) == 0.0
    growing = decaying[::-1]
    assert lyapunov_violation_share(growing, 0.01) == 1.0
    assert lyapunov_violation_share(0.001 * growing, 0.01) == 0.0  # inside the layer


def test_a_diverged_run_s_overflowing_metrics_are_inf_without_a_warning():
    doc = base_scenario(duration=0.2, controller={"kind": "pd", "kp": 1.0e300, "kd": 1.0e300})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a NumPy overflow warning would raise here
        result = simulate(load_scenario(doc))
    assert result.status == "diverged"
    assert result.metrics["joint1"]["control_energy"] == float("inf")
