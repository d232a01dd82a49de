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


def test_fault_active_records_each_entry_per_period(tmp_path):
    from fsmc_mj.recorders.mcap_log import McapRecorder, load_log, log_summary

    faults = [
        {"joint": "joint1", "kind": "gain", "value": 0.4, "start": 0.5, "end": 1.2},
        {"joint": "joint2", "kind": "offset", "value": 5.0, "start": 0.25},
        {"joint": "joint1", "kind": "float", "start": 1.5, "when": "abs(q1) > 5"},  # never
        {"joint": "joint2", "kind": "intermittent", "period": 0.4, "duty": 0.5,
         "fault": {"kind": "gain", "value": 0.5}},
    ]
    recorder = McapRecorder(tmp_path)
    r = simulate(load_scenario(base_scenario(faults=faults)), recorders=[recorder])
    t = r.t
    assert r.fault_active.shape == (len(t), 4) and r.fault_active.dtype == bool
    np.testing.assert_array_equal(r.fault_active[:, 0], (t >= 0.5 - 1e-12) & (t < 1.2 - 1e-12))
    np.testing.assert_array_equal(r.fault_active[:, 1], t >= 0.25 - 1e-12)
    assert not r.fault_active[:, 2].any()
    on = r.fault_active[:, 3]
    np.testing.assert_array_equal(on, np.mod(t + 1e-12, 0.4) < 0.2)
    np.testing.assert_array_equal(r.fault_gain[:, 1], np.where(on, 0.5, 1.0))
    # The log keeps the flags and names the entries.
    assert load_log(recorder.path).equal_arrays(r)
    labels = log_summary(recorder.path)["faults"]
    assert labels[0] == "0: gain joint1 [0.5, 1.2) s"
    assert labels[2] == "2: float joint1 [1.5, ∞) s when abs(q1) > 5"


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


# ----------------------------------------------------------------- the other kinds (issue 9)

START, END, PERIOD = 0.5, 1.2, 0.002
EPS = 1e-9


def _window(t):
    return (t >= START - EPS) & (t < END - EPS)


def _phase(t, period=0.1, duty=0.3):
    return _window(t) & ((t - START + EPS) % period < duty * period)


def _clip(x, limit):
    return np.clip(x, -limit, limit)


def _held_before_onset(r, on):
    return r.tau_applied[int(np.argmax(on)) - 1, 0]


# (fault parameters on joint1 in [START, END), when it is on, T_a from the run while on)
KINDS = {
    "float": ({"kind": "float"}, _window, lambda r, on: 0.0),
    "stuck at onset": ({"kind": "stuck"}, _window, _held_before_onset),
    "stuck at value": ({"kind": "stuck", "value": -7.5}, _window, lambda r, on: -7.5),
    "saturation": ({"kind": "saturation", "limit": 20.0}, _window,
                   lambda r, on: _clip(r.tau_cmd[on, 0], 20.0)),
    "drift": ({"kind": "drift", "rate": -30.0}, _window,
              lambda r, on: r.tau_cmd[on, 0] - 30.0 * (r.t[on] - START)),
    "drift capped": ({"kind": "drift", "rate": 30.0, "cap": 6.0}, _window,
                     lambda r, on: r.tau_cmd[on, 0] + np.minimum(30.0 * (r.t[on] - START), 6.0)),
    "noise": ({"kind": "noise", "std": 3.0}, _window,
              lambda r, on: r.tau_cmd[on, 0] + r.fault_offset[on, 0]),
    "delay": ({"kind": "delay", "value": 0.01}, _window,
              lambda r, on: r.tau_cmd[np.flatnonzero(on) - 5, 0]),
    "delay between periods": ({"kind": "delay", "value": 0.005}, _window,
                              lambda r, on: r.tau_cmd[np.flatnonzero(on) - 3, 0]),
    "intermittent gain": (
        {"kind": "intermittent", "period": 0.1, "duty": 0.3,
         "fault": {"kind": "gain", "value": 0.25}},
        _phase, lambda r, on: 0.25 * r.tau_cmd[on, 0]),
    "intermittent windows": (
        {"kind": "intermittent", "windows": [[0.6, 0.7], [0.9, 1.5]],
         "fault": {"kind": "offset", "value": 9.0}},
        lambda t: _window(t) & (((t >= 0.6 - EPS) & (t < 0.7 - EPS)) | (t >= 0.9 - EPS)),
        lambda r, on: r.tau_cmd[on, 0] + 9.0),
}


@pytest.mark.parametrize(("params", "when", "equation"), KINDS.values(), ids=KINDS.keys())
def test_kind_follows_its_equation_inside_the_window_and_the_command_outside(params, when,
                                                                             equation):
    r = _run([{"joint": "joint1", "start": START, "end": END, **params}], control_period=PERIOD)
    on = when(r.t)
    assert on.any() and (~on).any()
    assert np.allclose(r.tau_applied[on, 0], equation(r, on), rtol=0, atol=1e-9)
    assert np.array_equal(r.tau_applied[~on, 0], r.tau_cmd[~on, 0])
    assert np.array_equal(r.tau_applied[:, 1], r.tau_cmd[:, 1])
    # The first sample at or after the onset is faulty, and lies within one period of it.
    onset = max(START, params.get("windows", [[START]])[0][0])
    k_on = int(np.argmax(on))
    assert 0 <= r.t[k_on] - onset < PERIOD and not on[k_on - 1]


def test_stuck_and_float_record_the_bias_written():
    faults = [{"joint": "joint1", "kind": "stuck", "value": 4.0, "start": START},
              {"joint": "joint2", "kind": "float", "start": START}]
    r = _run(faults)
    on = r.t >= START - EPS
    assert np.all(r.fault_gain[on] == 0.0) and np.all(r.fault_gain[~on] == 1.0)
    assert np.all(r.fault_offset[on, 0] == 4.0) and np.all(r.fault_offset[on, 1] == 0.0)


def test_intermittent_stuck_freezes_again_at_each_onset():
    fault = {"joint": "joint1", "kind": "intermittent", "period": 0.2, "duty": 0.5,
             "start": START, "fault": {"kind": "stuck"}}
    r = _run([fault], control_period=PERIOD)
    on = _phase(r.t, 0.2, 0.5) | (r.t >= END)  # the wrapper has no end here
    on &= r.t >= START - EPS
    onsets = np.flatnonzero(on & ~np.roll(on, 1))
    assert len(onsets) >= 3
    frozen = [r.tau_applied[k - 1, 0] for k in onsets]
    assert len(set(frozen)) == len(frozen)  # each phase holds its own torque
    for k, held in zip(onsets, frozen, strict=True):
        phase = np.arange(k, k + int(0.1 / PERIOD))
        assert np.all(r.tau_applied[phase, 0] == held)


def _noise_run(seed, std=(2.0, 2.0)):
    faults = [{"joint": joint, "kind": "noise", "std": s}
              for joint, s in zip(("joint1", "joint2"), std, strict=True)]
    return _run(faults, seed=seed, duration=1.0)


def test_noise_is_deterministic_per_seed_and_independent():
    a, b, other = _noise_run(3), _noise_run(3), _noise_run(4)
    assert np.array_equal(a.tau_applied, b.tau_applied)
    assert np.array_equal(a.fault_offset, b.fault_offset)
    n = a.fault_offset / 2.0
    assert not np.allclose(n, other.fault_offset / 2.0)
    # Two noise entries draw from independent streams; each is N(0, 1) once scaled.
    assert abs(np.corrcoef(n[:, 0], n[:, 1])[0, 1]) < 0.1
    assert abs(np.corrcoef(n[:, 0], other.fault_offset[:, 0] / 2.0)[0, 1]) < 0.1
    assert np.all(np.abs(n.mean(axis=0)) < 0.1) and np.allclose(n.std(axis=0), 1.0, atol=0.1)


COMBINED = {
    "drift and gain": (
        [{"kind": "drift", "rate": 40.0, "start": 0.5}, {"kind": "gain", "value": 0.5}],
        lambda r: 0.5 * r.tau_cmd[:, 0] + 40.0 * np.maximum(r.t - 0.5, 0.0)),
    "offset then saturation": (
        [{"kind": "offset", "value": 60.0}, {"kind": "saturation", "limit": 300.0}],
        lambda r: _clip(r.tau_cmd[:, 0] + 60.0, 300.0)),
    "two saturations and a gain": (
        [{"kind": "saturation", "limit": 350.0}, {"kind": "saturation", "limit": 450.0},
         {"kind": "gain", "value": 1.5}],
        lambda r: _clip(1.5 * r.tau_cmd[:, 0], 350.0)),
    "delay from the start, gain and offset": (
        [{"kind": "delay", "value": 0.003}, {"kind": "gain", "value": 0.5},
         {"kind": "offset", "value": 7.0}],
        lambda r: 0.5 * np.concatenate([np.zeros(3), r.tau_cmd[:-3, 0]]) + 7.0),
    "stuck over offset": (
        [{"kind": "offset", "value": 50.0}, {"kind": "stuck", "value": 100.0, "start": 0.5}],
        lambda r: np.where(r.t >= 0.5 - EPS, 100.0, r.tau_cmd[:, 0] + 50.0)),
}


@pytest.mark.parametrize(("faults", "equation"), COMBINED.values(), ids=COMBINED.keys())
def test_kinds_combine_on_one_joint(faults, equation):
    r = _run([{"joint": "joint1", **f} for f in faults], initial={"from_reference": True},
             plant={"torque_limit": [400.0, 150.0]})
    # The plant's own torque_limit (forcerange) still clips after the faults.
    assert np.allclose(r.tau_applied[:, 0], _clip(equation(r), 400.0), rtol=0, atol=1e-9)
    assert np.array_equal(r.tau_applied[:, 1], _clip(r.tau_cmd[:, 1], 150.0))


def _omega(disturbance: dict, **changes) -> tuple[np.ndarray, np.ndarray]:
    r = simulate(load_scenario(base_scenario(duration=0.5, disturbance=disturbance, **changes)))
    return r.t, r.disturbance


def test_step_and_impulse_disturbances_are_exact():
    t, omega = _omega({"kind": "step", "value": [10.0, -4.0], "at": 0.2})
    on = t >= 0.2 - 1e-12
    assert np.array_equal(omega, np.where(on[:, None], [10.0, -4.0], 0.0))
    t, omega = _omega({"kind": "impulse", "value": [50.0, 0.0], "at": 0.1, "duration": 0.005})
    assert np.flatnonzero(omega[:, 0]).tolist() == [100, 101, 102, 103, 104]
    t, omega = _omega({"kind": "impulse", "value": 7.0, "at": 0.3})  # one control period
    assert np.flatnonzero(omega[:, 1]).tolist() == [300] and omega[300, 1] == 7.0


def test_noise_disturbance_is_seeded_and_has_its_statistics():
    noise = {"kind": "noise", "std": [2.0, 0.5], "mean": [1.0, 0.0]}
    _, a = _omega(noise)
    _, b = _omega(noise)
    _, c = _omega(noise, seed=1)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert abs(a[:, 0].mean() - 1.0) < 0.3 and abs(a[:, 0].std() - 2.0) < 0.3
    assert abs(a[:, 1].std() - 0.5) < 0.08
    # Its stream is not the fault layer's: a noise fault with the same seed differs.
    r = simulate(load_scenario(base_scenario(duration=0.5, faults=[
        {"joint": "joint1", "kind": "noise", "std": 2.0}])))
    assert not np.allclose(r.tau_applied[:, 0] - r.tau_cmd[:, 0], a[:, 0] - 1.0)


@pytest.mark.parametrize("latch", [False, True])
def test_state_triggered_fault_follows_its_condition(latch):
    # A gain fault on joint 2 while its error exceeds 0.05 rad: joint 2 starts 3.14 rad/s
    # off its reference, so the condition switches on and (without latch) off again.
    fault = {"joint": "joint2", "kind": "gain", "value": 0.5, "when": "abs(e2) > 0.05",
             "latch": latch, "start": 0.01}
    r = _run([fault], duration=2.0, controller={"kind": "pd", "kp": 100.0, "kd": 20.0})
    cond = (np.abs(r.e[:, 1]) > 0.05) & (r.t >= 0.01 - 1e-12)
    on = np.maximum.accumulate(cond) if latch else cond
    switches = np.flatnonzero(np.diff(on.astype(int))).size
    assert switches == (1 if latch else 4)
    assert np.array_equal(r.fault_gain[:, 1], np.where(on, 0.5, 1.0))
    expected = np.where(on, 0.5, 1.0) * r.tau_cmd[:, 1]
    assert np.allclose(r.tau_applied[:, 1], expected, rtol=0, atol=1e-12)
