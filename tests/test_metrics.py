"""Metrics on hand-made signals whose values are known, and the online accumulator
against the whole-run definitions of docs/metrics.md."""

from __future__ import annotations

import math
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core import scenario as scn
from fsmc_mj.core.metrics import BLOCK, Accumulator, compute, hf_power_share
from fsmc_mj.core.result import JOINT_ARRAYS, RunResult
from tests.conftest import SCENARIOS, base_scenario

THREE_LINK_XML = Path(__file__).parent / "models" / "three_link.xml"
STEP = {"kind": "step", "initial": [0.0, 0.0], "final": [1.0, 1.0], "at": 0.0}


def _result(t, e=None, tau=None, s=None, joints: int = 2) -> RunResult:
    n = len(t)
    arrays = {name: np.zeros((n, joints)) for name in JOINT_ARRAYS}
    for name, value in (("e", e), ("tau_cmd", tau), ("s", s)):
        if value is not None:
            arrays[name] = value
    return RunResult(t=t, **arrays)


def _fed(scenario, result: RunResult, size: int) -> dict:
    acc = Accumulator(scenario)
    for start in range(0, len(result), size):
        acc.add(result.window(start, start + size))
    return acc.metrics(result.status)


def test_band_times():
    sc = load_scenario(base_scenario(reference=STEP))
    t = np.arange(0, 2, 0.01)
    e = np.exp(-5 * t)  # enters 5 % at ln(20)/5 = 0.599 s and stays
    e2 = e.copy()
    e2[(t > 1.0) & (t < 1.2)] = 0.2  # leaves the band again: settling is later, entry not
    m = compute(_result(t, np.stack([e, e2], -1)), sc)
    entry, settle = m["joint1"]["band_entry_time"], m["joint1"]["settling_time"]
    assert entry == pytest.approx(0.6, abs=0.011) and settle == pytest.approx(0.6, abs=0.011)
    assert m["joint2"]["band_entry_time"] == entry
    assert m["joint2"]["settling_time"] == pytest.approx(1.2, abs=0.011)
    never = compute(_result(t, np.ones((len(t), 2))), sc)["joint1"]
    assert (never["band_entry_time"], never["settling_time"]) == (math.inf, math.inf)
    zero = load_scenario(base_scenario(reference={**STEP, "final": [0.0, 1.0]}))
    assert math.isnan(compute(_result(t, np.stack([e, e], -1)), zero)["joint1"]["settling_time"])


def test_band_exit_and_entry_across_block_boundaries():
    # One sample outside the band as the last of an internal block, then inside: settled
    # from the first sample of the next block. A run that ends outside never settles.
    sc = load_scenario(base_scenario(reference=STEP, duration=10.0))
    t = np.arange(3 * BLOCK) * 0.001
    e = np.zeros((len(t), 2))
    e[: BLOCK - 5] = 1.0           # joint 1 enters 5 samples before the first boundary
    e[BLOCK - 1, 0] = 1.0          # ... and leaves on the last sample of block 0
    e[2 * BLOCK - 1:, 1] = 1.0     # joint 2 leaves at the end of block 1 and stays out
    m = compute(_result(t, e), sc)
    assert m["joint1"]["band_entry_time"] == t[BLOCK - 5]
    assert m["joint1"]["settling_time"] == t[BLOCK]
    assert m["joint2"]["band_entry_time"] == t[BLOCK - 5]
    assert m["joint2"]["settling_time"] == math.inf
    assert _fed(sc, _result(t, e), 1) == m


def test_time_at_limit_counts_the_samples_at_or_beyond_a_range_limit():
    # The Jaco: joint_2 in [0.820305, 5.462881], joint_3 in [0.331613, 5.951573], the
    # others unlimited. Any cut into blocks gives the same numbers, bit for bit.
    sc = load_scenario({"name": "j", "duration": 10.0, "plant": {"builtin": "jaco"},
                        "initial": {"from_reference": True},
                        "reference": {"kind": "constant", "value": [0, 2.4, 1.6, 0, 0, 0]},
                        "controller": {"kind": "pd", "model": {"kind": "mujoco"}}})
    n = 3 * BLOCK + 17
    t = np.arange(n) * 0.001
    q = np.tile([0.0, 2.4, 1.6, 0.0, 0.0, 0.0], (n, 1))
    q[100:400, 1] = 0.820305    # at the lower limit: 300 samples
    q[5000:5010, 1] = 0.7       # beyond it: 10
    q[6000:6500, 1] = 0.8204    # near it, inside: not at the limit
    q[BLOCK - 3: BLOCK + 4, 2] = 6.0  # beyond the upper limit, across a block boundary: 7
    q[:, 0] = 1e3               # unlimited joints are never at a limit
    q[:50, 3] = -np.inf
    result = RunResult(t=t, **{name: q if name == "q" else np.zeros((n, 6))
                               for name in JOINT_ARRAYS})
    m = compute(result, sc)
    got = [m[j]["time_at_limit"] for j in sc.joint_names]
    assert got == [0.0, 310 * 0.001, 7 * 0.001, 0.0, 0.0, 0.0]
    for size in (1, 999, BLOCK, n):
        assert repr(_fed(sc, result, size)) == repr(m), size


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
    m = compute(_result(t, tau=np.stack([smooth, chatter], -1)), sc)
    # TV of sin over 4 periods is 4·4 = 16 → 4 per second.
    assert m["joint1"]["tv_per_s"] == pytest.approx(4.0, rel=1e-3)
    assert m["joint2"]["tv_per_s"] > 50 * m["joint1"]["tv_per_s"]
    assert m["joint1"]["control_energy"] == pytest.approx(2.0, rel=1e-3)
    assert m["joint1"]["hf_power_share"] < 1e-6 and m["joint2"]["hf_power_share"] > 0.3


def test_lyapunov_monitor():
    sc = load_scenario(base_scenario())
    t = np.arange(1000) * 0.001
    decaying = np.stack([np.exp(-t), np.exp(-2 * t)], -1)

    def share(s):
        return compute(_result(t, s=s), sc)["run"]["lyapunov_violation_share"]

    assert share(decaying) == 0.0
    assert share(decaying[::-1]) == 1.0
    assert share(0.001 * decaying[::-1]) == 0.0  # inside the layer


def test_runs_of_no_sample_and_of_one_sample():
    sc = load_scenario(base_scenario())
    empty = compute(_result(np.zeros(0)), sc)
    assert math.isnan(empty["joint1"]["max_abs_error"]) and math.isnan(empty["joint2"]["rmse"])
    assert empty["joint1"]["iae"] == 0.0 and empty["joint1"]["tv_per_s"] == 0.0
    assert math.isnan(empty["run"]["lyapunov_violation_share"])
    assert empty["run"]["samples"] == 0
    one = compute(_result(np.zeros(1), e=np.array([[0.5, -2.0]])), sc)
    assert one["joint2"]["max_abs_error"] == 2.0 and one["joint1"]["rmse"] == 0.5
    assert one["run"]["samples"] == 1 and math.isnan(one["run"]["lyapunov_violation_share"])


def test_metrics_are_keyed_by_the_plant_s_joints():
    # The three-link arm's MJCF and a step of three values, each joint's band its own
    # step's size (built unvalidated: only the plant file and the reference matter here).
    paper = load_scenario(base_scenario(duration=1.0))
    step = scn.StepReference.model_construct(kind="step", initial=(0.0, 0.0, 0.0),
                                             final=(1.0, 1.0, 0.0), at=0.5)
    sc = paper.model_copy(update={
        "plant": paper.plant.model_copy(update={"model": str(THREE_LINK_XML)}),
        "reference": step})
    assert sc.joint_names == ("joint1", "joint2", "joint3")
    t = np.arange(1000) * 0.001
    e = np.stack([np.where(t < 0.7, 1.0, 0.0), np.where(t < 0.7, 1.0, 0.0), t], -1)
    m = compute(_result(t, e, joints=3), sc)
    assert set(m) == {"joint1", "joint2", "joint3", "run"}
    assert m["joint3"]["max_abs_error"] == t[-1]
    assert m["joint2"]["band_entry_time"] == pytest.approx(0.2)
    assert math.isnan(m["joint3"]["band_entry_time"])  # a zero step
    with pytest.raises(ValueError, match="2 joints for 3 joints"):
        Accumulator(sc).add(_result(t))


@pytest.fixture(scope="module")
def long_run() -> tuple[scn.Scenario, RunResult]:
    """A paper step scenario under offset faults from 5 s, 20 000 samples (5 blocks):
    joint 1 settles after two block boundaries, joint 2 ends outside the band."""
    sc = load_scenario(SCENARIOS / "paper" / "cdf_200.yaml",
                       ["duration=20.0", "faults.0.start=5.0", "faults.1.start=5.0"])
    result = simulate(sc)
    assert len(result) == 20_000 and result.status == "ok"
    return sc, result


def test_the_metrics_do_not_depend_on_how_the_run_is_cut(long_run):
    sc, result = long_run
    # repr is exact for floats (shortest round trip) and writes NaN as nan.
    expected = repr(result.metrics)
    for size in (1, 7, 1000, len(result)):
        assert repr(_fed(sc, result, size)) == expected, size
    acc = Accumulator(sc)
    for start in range(0, len(result), 3000):  # asking on the way changes nothing
        acc.add(result.window(start, start + 3000))
        acc.add(result.window(0, 0))
        acc.metrics(result.status)
    assert repr(acc.metrics(result.status)) == expected


def _whole_run(result: RunResult, sc: scn.Scenario) -> dict[str, np.ndarray]:
    """docs/metrics.md's definitions on the whole arrays, per joint."""
    t, e, tau, s = result.t, np.abs(result.e), result.tau_cmd, result.s
    dt, steady = sc.period, t >= sc.steady_state_from
    onset = min(f.start for f in sc.faults)
    after, size = t >= sc.reference.at, np.abs(np.subtract(sc.reference.final,
                                                            sc.reference.initial))
    inside = e[after] <= sc.metrics.band * size
    last_out = np.array([np.flatnonzero(~col)[-1] for col in inside.T])
    v = 0.5 * np.sum(s**2, axis=1)
    outside = np.abs(s[:-1]).max(axis=1) > sc.metrics.boundary_layer
    return {
        "max_abs_error": e.max(0), "max_steady_error": e[steady].max(0),
        "rmse": np.sqrt(np.mean(e**2, 0)), "iae": e.sum(0) * dt,
        "itae": ((t - onset)[:, None] * e)[t >= onset].sum(0) * dt,
        "tv_per_s": np.abs(np.diff(tau, axis=0)).sum(0) / (len(t) * dt),
        "hf_power_share": [hf_power_share(c, dt, sc.metrics.chatter_cutoff)
                           for c in tau[steady].T],
        "control_energy": (tau**2).sum(0) * dt, "peak_torque": np.abs(tau).max(0),
        "band_entry_time": t[after][np.argmax(inside, 0)] - sc.reference.at,
        "settling_time": [t[after][k + 1] - sc.reference.at if col[-1] else math.inf
                          for k, col in zip(last_out, inside.T, strict=True)],
        "lyapunov_violation_share": np.mean(np.diff(v)[outside] > 0),
    }


def test_each_metric_is_its_whole_run_definition(long_run):
    sc, result = long_run
    whole = _whole_run(result, sc)
    assert result.metrics["run"]["lyapunov_violation_share"] == whole.pop(
        "lyapunov_violation_share")
    for j, name in enumerate(sc.joint_names):
        for metric, values in whole.items():
            got = result.metrics[name][metric]
            assert got == pytest.approx(values[j], rel=1e-12, abs=0), (name, metric)


def test_memory_grows_only_by_the_steady_window_torque():
    block = _result(np.arange(1000) * 1e-3, tau=np.ones((1000, 2)))

    def held(steady_from: float, blocks: int) -> int:
        sc = load_scenario(base_scenario(duration=1000.0,
                                         metrics={"steady_state_from": steady_from}))
        tracemalloc.start()
        try:
            acc = Accumulator(sc)
            for _ in range(blocks):
                acc.add(block)
            return tracemalloc.get_traced_memory()[0]
        finally:
            tracemalloc.stop()

    # Before the steady window (t < 500 s): nothing grows with the run.
    assert held(500.0, 200) - held(500.0, 20) < 4096
    # In it: 8 bytes per joint and sample (2 joints), to within the blocks' headers.
    grown = held(0.0, 200) - held(0.0, 20)
    assert grown == pytest.approx(16 * 180_000, rel=0.01)


def test_a_diverged_run_s_overflowing_metrics_are_inf_without_a_warning():
    doc = base_scenario(duration=0.2, controller={"kind": "pd", "kp": 1.0e300, "kd": 1.0e300})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a NumPy overflow warning would raise here
        result = simulate(load_scenario(doc))
        assert result.status == "diverged"
        assert result.metrics["joint1"]["control_energy"] == float("inf")
        # Over several blocks: the compensated sum of an overflowed sum stays inf.
        t = np.arange(3 * BLOCK) * 1e-3
        huge = compute(_result(t, e=np.full((len(t), 2), 1e200), tau=np.full((len(t), 2), 1e200)),
                       load_scenario(base_scenario(duration=20.0)))
    assert huge["joint1"]["control_energy"] == math.inf
    assert huge["joint2"]["rmse"] == math.inf and huge["joint2"]["iae"] == 3 * BLOCK * 1e197


@pytest.mark.parametrize("bad", [np.nan, -1e308, 1e200])
def test_a_non_finite_torque_power_has_no_high_frequency_share(bad) -> None:
    x = np.full(64, 1.0)
    x[7] = bad
    with np.errstate(all="ignore"):
        assert math.isnan(hf_power_share(x, 1e-3, 20.0))


MEASURED_METRICS = ("measured_max_abs_error", "measured_max_steady_error", "measured_rmse")


@pytest.fixture(scope="module")
def sensed_run() -> tuple[scn.Scenario, RunResult]:
    """The paper's arm under a position bias from 0.5 s and a velocity noise, 9000
    samples (three blocks)."""
    sc = load_scenario(SCENARIOS / "paper" / "cgf_60.yaml", [
        "duration=9.0", "controller.kind=pd",
        "faults=[{joint: joint1, sensor: position, kind: bias, value: 0.05, start: 0.5}, "
        "{joint: joint2, sensor: velocity, kind: noise, std: 0.1}]"])
    result = simulate(sc)
    assert len(result) == 9000 and result.status == "ok"
    return sc, result


def test_a_sensor_faulted_run_reports_the_measured_error_beside_the_true_one(sensed_run):
    sc, result = sensed_run
    measured = np.abs(result.q_ref - result.q_measured)
    steady = result.t >= sc.steady_state_from
    truth = {"max_abs_error": np.abs(result.e).max(0),
             "max_steady_error": np.abs(result.e[steady]).max(0),
             "rmse": np.sqrt(np.mean(result.e**2, 0))}
    for j, name in enumerate(sc.joint_names):
        m = result.metrics[name]
        assert m["measured_max_abs_error"] == measured[:, j].max()
        assert m["measured_max_steady_error"] == measured[steady, j].max()
        assert m["measured_rmse"] == pytest.approx(np.sqrt(np.mean(measured[:, j]**2)),
                                                   rel=1e-13, abs=0)
        for metric, values in truth.items():  # the true ones stay on q_d − q
            assert m[metric] == pytest.approx(values[j], rel=1e-13, abs=0), metric
    # The bias moves the measured error of joint 1 off the true one by about b.
    j1 = result.metrics["joint1"]
    assert abs(j1["measured_max_steady_error"] - j1["max_steady_error"]) > 0.04
    for size in (1, 1000, 4097):
        assert repr(_fed(sc, result, size)) == repr(result.metrics), size


def test_a_run_without_sensor_faults_has_the_true_metrics_only(long_run):
    sc, result = long_run
    for name in sc.joint_names:
        assert not set(MEASURED_METRICS) & set(result.metrics[name])
    # The same metrics, bit for bit, once the measured state differs: it is not read.
    shifted = RunResult(**{**result.arrays(), "q_measured": result.q + 1.0})
    assert repr(compute(shifted, sc)) == repr(compute(result, sc))
