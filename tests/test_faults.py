"""The fault layer: applied torque = ρ·cmd + T_off inside the window, = cmd outside."""

from __future__ import annotations

import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from tests.conftest import base_scenario


def _run(faults, **changes):
    return simulate(load_scenario(base_scenario(faults=faults, **changes)))


def test_gain_and_offset_exact_inside_window_and_switch_within_one_period():
    faults = [
        {"joint": "joint1", "kind": "gain", "value": 0.4, "start": 0.5, "end": 1.2},
        {"joint": "joint2", "kind": "offset", "value": 50.0, "start": 0.25},
    ]
    r = _run(faults, control_period=0.002)
    t = r.t
    on1 = (t >= 0.5 - 1e-12) & (t < 1.2 - 1e-12)
    on2 = t >= 0.25 - 1e-12
    assert on1.any() and (~on1).any() and on2.any() and (~on2).any()
    expected = r.tau_cmd.copy()
    expected[on1, 0] *= 0.4
    expected[on2, 1] += 50.0
    assert np.allclose(r.tau_applied, expected, rtol=0, atol=1e-12)
    # The first period at or after the switching time is already faulty, the one before is not.
    k_on = int(np.argmax(on1))
    assert r.fault_gain[k_on, 0] == 0.4 and r.fault_gain[k_on - 1, 0] == 1.0
    assert t[k_on] - 0.5 < 0.002 + 1e-12


def test_mixed_and_stacked_faults_combine():
    faults = [
        {"joint": "joint1", "kind": "mixed", "gain": 0.5, "offset": 10.0},
        {"joint": "joint1", "kind": "gain", "value": 0.8, "start": 1.0},
        {"joint": "joint2", "kind": "offset", "value": -5.0},
        {"joint": "joint2", "kind": "offset", "value": 7.0, "start": 1.0},
    ]
    r = _run(faults)
    late = r.t >= 1.0 - 1e-12
    gain1 = np.where(late, 0.5 * 0.8, 0.5)
    off2 = np.where(late, 2.0, -5.0)
    assert np.allclose(r.tau_applied[:, 0], gain1 * r.tau_cmd[:, 0] + 10.0, rtol=0, atol=1e-12)
    assert np.allclose(r.tau_applied[:, 1], r.tau_cmd[:, 1] + off2, rtol=0, atol=1e-12)
    assert np.array_equal(r.fault_offset[:, 1], off2)


def test_no_fault_applied_equals_commanded():
    r = _run([])
    assert np.array_equal(r.tau_applied, r.tau_cmd)
    assert np.all(r.fault_gain == 1.0) and np.all(r.fault_offset == 0.0)


def test_fault_changes_the_motion():
    healthy = _run([])
    faulty = _run([{"joint": "joint1", "kind": "gain", "value": 0.4}])
    assert np.abs(faulty.e[:, 0]).max() > 10 * np.abs(healthy.e[:, 0]).max()


@pytest.mark.parametrize("kind", ["constant", "sinusoid"])
def test_disturbance_reaches_the_joints(kind):
    dist = ({"kind": "constant", "value": [20.0, -10.0]} if kind == "constant"
            else {"kind": "sinusoid", "amplitude": [20.0, 10.0], "frequency": 2.0})
    r = _run([], disturbance=dist)
    assert np.abs(r.disturbance).max() > 9.0
    clean = _run([])
    assert not np.allclose(r.q, clean.q)
