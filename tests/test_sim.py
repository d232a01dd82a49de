"""The loop: determinism, divergence and interruption end with a status, never a crash."""

from __future__ import annotations

import numpy as np
import pytest

from fsmc_mj import UserError, load_scenario, simulate
from fsmc_mj.core.controllers import Command, Controller
from tests.conftest import SCENARIOS, base_scenario


def test_same_scenario_twice_gives_identical_arrays():
    sc = load_scenario(SCENARIOS / "paper" / "cgf_60.yaml", ["duration=1.0", "metrics={}"])
    a, b = simulate(sc), simulate(sc)
    assert a.equal_arrays(b) and a.metrics == b.metrics
    assert len(a) == 1000 and a.t[-1] == 0.999


def test_sampling_with_substeps():
    sc = load_scenario(base_scenario(duration=1.0, timestep=0.0005, control_period=0.002))
    r = simulate(sc)
    assert len(r) == 500 and np.allclose(np.diff(r.t), 0.002)


def test_large_gain_fault_diverges_with_a_status():
    sc = load_scenario(base_scenario(
        duration=3.0, faults=[{"joint": "joint1", "kind": "gain", "value": 100.0}]))
    r = simulate(sc)
    assert r.status == "diverged" and 0 < r.status_time < 3.0
    assert "speed" in r.status_reason or "acceleration" in r.status_reason
    assert len(r) < 3000 and np.isfinite(r.metrics["joint1"]["max_abs_error"])


class _Nan(Controller):
    def compute(self, t, q, qdot, ref):
        tau = np.full(2, np.nan) if t >= 0.1 else np.zeros(2)
        return Command(tau, np.zeros(2))


class _CtrlC(Controller):
    def compute(self, t, q, qdot, ref):
        if t >= 0.2:
            raise KeyboardInterrupt
        return Command(np.zeros(2), np.zeros(2))


def test_non_finite_torque_diverges_without_raising():
    r = simulate(load_scenario(base_scenario(duration=1.0)), controller=_Nan(0.001))
    assert r.status == "diverged" and abs(r.status_time - 0.1) < 1e-9
    assert len(r) == 100 and np.all(np.isfinite(r.tau_cmd))


class _ThreeTorques(Controller):
    def compute(self, t, q, qdot, ref):
        return Command(np.zeros(3), np.zeros(2))


def test_a_controller_returning_the_wrong_number_of_torques_is_one_line():
    with pytest.raises(UserError) as info:
        simulate(load_scenario(base_scenario(duration=0.1)), controller=_ThreeTorques(0.001))
    assert str(info.value) == ("_ThreeTorques.compute returned the torque array([0., 0., 0.]): "
                               "expected 2 values, one per joint")


def test_interrupt_ends_with_status_interrupted():
    r = simulate(load_scenario(base_scenario(duration=1.0)), controller=_CtrlC(0.001))
    assert r.status == "interrupted" and len(r) == 200


def test_start_on_reference():
    sc = load_scenario(base_scenario(duration=0.1, initial={"from_reference": True}))
    r = simulate(sc)
    assert np.allclose(r.q[0], [1.0, 0.0]) and np.allclose(r.qdot[0], [0.0, np.pi])


def test_metrics_mark_an_incomplete_run():
    sc = load_scenario(base_scenario(
        duration=3.0, faults=[{"joint": "joint1", "kind": "gain", "value": 100.0}]))
    diverged = simulate(sc)
    assert diverged.metrics["run"]["complete"] is False
    assert diverged.metrics["run"]["samples"] == len(diverged) < 3000
    ok = simulate(load_scenario(base_scenario(duration=0.2)))
    assert ok.metrics["run"] == {**ok.metrics["run"], "complete": True, "samples": 200}


def test_top_level_api_runs_logs_and_reads_back(tmp_path):
    """``fsmc_mj.load_log`` is public beside ``load_scenario`` and ``simulate``."""
    import fsmc_mj
    from fsmc_mj.recorders.mcap_log import McapRecorder

    assert {"load_scenario", "simulate", "load_log", "RunResult"} <= set(fsmc_mj.__all__)
    recorder = McapRecorder(tmp_path)
    result = fsmc_mj.simulate(load_scenario(base_scenario(duration=0.2)), recorders=[recorder])
    loaded = fsmc_mj.load_log(recorder.path)
    assert isinstance(loaded, fsmc_mj.RunResult) and loaded.equal_arrays(result)
