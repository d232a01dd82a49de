"""Fault diagnosis in runs (``diagnosis:``): the wrapper against the filter equation and
the injected truth, active FTC, every engine alike, the log's /diagnosis channels, the
scores and their errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fsmc_mj import UserError, load_log, load_scenario, simulate
from fsmc_mj.cli import main
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.controllers import Controller
from fsmc_mj.core.diagnosed import DIAGNOSIS_SIGNALS, Diagnosed
from fsmc_mj.core.metrics import Scores
from fsmc_mj.core.period import Controllers
from fsmc_mj.core.sim import prepare
from fsmc_mj.recorders.mcap_log import McapRecorder, convert_log, log_summary
from fsmc_mj.recorders.rerun_rec import RerunRecorder
from tests.conftest import SCENARIOS
from tests.test_period import episode
from tests.test_rerun_rec import Rrd

CDF = SCENARIOS / "paper" / "cdf_100.yaml"
CGF = SCENARIOS / "paper" / "cgf_20.yaml"
DIAGNOSED = ["diagnosis.observer=momentum"]
T, K, H = 1e-3, 50.0, 5.0  # the control period and the defaults: gain 50 /s, threshold 5 N·m


def offset_run(value: float, joint: str = "joint2", *extra: str):
    sc = load_scenario(CDF, ["duration=3.0", "metrics.steady_state_from=2.5", *DIAGNOSED,
                             f"faults=[{{joint: {joint}, kind: offset, value: {value}, "
                             f"start: 2.0}}]", *extra])
    return sc, simulate(sc)


def gain_scenario(value: float, *extra: str):
    faults = ", ".join(f"{{joint: {j}, kind: gain, value: {value}, start: 2.0}}"
                       for j in ("joint1", "joint2"))
    return load_scenario(CGF, ["duration=6.0", "metrics.steady_state_from=4.0",
                               f"faults=[{faults}]", *DIAGNOSED, *extra])


def test_the_default_detects_an_offset_on_its_joint_after_the_filter_s_delay() -> None:
    delta = 30.0
    sc, result = offset_run(delta)
    assert sc.diagnosis.gain == (K, K) and sc.diagnosis.threshold == (H, H)
    score = result.metrics["diagnosis"]["fault0"]
    # r_m = Δ (1 − (1 − kT)^m) m periods after the onset: the alarm at the first m with r > h.
    m = math.ceil(math.log(1 - H / delta) / math.log(1 - K * T))
    assert m == 4
    assert score["detected"] and score["observable"] and not score["missed"]
    assert score["delay"] == pytest.approx(m * T, abs=1e-9)
    assert score["isolated"] == 2  # joint2, by its number
    onset = round(2.0 / T)
    r = result.signals["residual"]
    expected = delta * (1 - (1 - K * T) ** np.arange(1, 30))
    np.testing.assert_allclose(r[onset + 1:onset + 30, 1], expected, atol=2e-3)
    assert np.abs(r[:, 0]).max() < 2e-3 and not result.signals["alarm"][:, 0].any()
    assert result.metrics["diagnosis"]["false_alarms"] == 0


def test_a_fault_below_the_threshold_is_not_observable_rather_than_missed() -> None:
    _, result = offset_run(3.0)
    score = result.metrics["diagnosis"]["fault0"]
    assert not score["observable"] and not score["detected"] and not score["missed"]
    assert math.isnan(score["delay"]) and math.isnan(score["isolated"])


def test_a_gain_fault_under_a_moving_command_is_estimated() -> None:
    result = simulate(gain_scenario(0.5))
    scores = result.metrics["diagnosis"]
    t, rho = result.t, result.signals["rho_hat"]
    for j, key in enumerate(("fault0", "fault1")):
        assert scores[key]["detected"] and scores[key]["delay"] <= 0.005
        # Scored from onset + settle = 4 s: the RLS has forgotten the healthy prior.
        assert scores[key]["rho_error"] < 0.01
        assert abs(np.nanmean(rho[t >= 4.0, j]) - 0.5) < 0.01
        assert np.isfinite(rho[t >= 4.0, j]).all()  # the sinusoid's command excites it
    assert abs(rho[round(1.9 / T), 0] - 1.0) < 1e-3  # healthy before the onset


def test_a_healthy_run_raises_no_alarm_and_a_threshold_below_its_residual_does() -> None:
    healthy = ["faults=[]", "duration=4.0", "metrics.steady_state_from=2.0"]
    result = simulate(load_scenario(CGF, [*healthy, *DIAGNOSED]))
    scores = result.metrics["diagnosis"]
    assert scores == {"false_alarms": 0, "false_alarms_per_s": 0.0}
    assert not result.signals["alarm"].any()
    assert np.abs(result.signals["residual"]).max() < 1e-3
    # 1e-5 N·m is below the healthy residual (a few 1e-4 N·m): rising edges are counted
    # per second of the run after the start-up of 5 / k = 0.1 s.
    low = simulate(load_scenario(CGF, [*healthy, *DIAGNOSED, "diagnosis.threshold=1e-5"]))
    scores = low.metrics["diagnosis"]
    alarm = low.signals["alarm"] > 0.5
    rising = alarm[1:] & ~alarm[:-1]
    counted = rising[low.t[1:] >= 5 / K - 1e-9].sum()
    assert scores["false_alarms"] == counted > 0
    assert scores["false_alarms_per_s"] == pytest.approx(counted / (4.0 - 5 / K), rel=1e-3)


def test_a_rising_alarm_is_a_false_one_only_outside_every_window_and_its_grace() -> None:
    sc = load_scenario(CDF, ["duration=3.0", "metrics.steady_state_from=2.5", *DIAGNOSED,
                             "faults=[{joint: joint1, kind: offset, value: 30, start: 1.0, "
                             "end: 2.0}]"])
    t = np.arange(3000) * T
    grace = 5 / K  # five time constants of the residual's filter: 0.1 s
    # One-period alarms on joint 2 at: the start-up, inside the fault, inside the grace
    # after its end, after the grace (the only false one), and again.
    edges = [0.05, 1.5, 2.0 + 0.5 * grace, 2.0 + 1.5 * grace, 2.8]
    alarm = np.zeros((3000, 2), dtype=bool)
    alarm[[round(x / T) for x in edges], 1] = True
    active = ((t >= 1.0 - 1e-9) & (t < 2.0 - 1e-9))[:, None]
    zeros, nan = np.zeros((3000, 2)), np.full((3000, 2), np.nan)
    scores = Scores(sc)
    scores.fold(t, alarm, nan, nan, zeros, zeros, active, np.ones((3000, 2)), zeros)
    out = scores.metrics()
    assert out["false_alarms"] == 2
    quiet = 3.0 - grace - (1.0 + grace)  # [0.1, 1) and [2.1, 3): 1.8 s
    assert out["false_alarms_per_s"] == pytest.approx(2 / quiet, rel=2e-3)
    # The fault's own joint never alarmed: not detected; its first alarm is joint 2's.
    assert not out["fault0"]["detected"] and out["fault0"]["isolated"] == 2
    assert out["fault0"]["onset"] == 1.0 and math.isnan(out["fault0"]["rho_error"])


def test_active_ftc_reduces_the_steady_error_under_a_gain_fault() -> None:
    passive = simulate(gain_scenario(0.5))
    active = simulate(gain_scenario(0.5, "diagnosis.active=true"))
    for joint in ("joint1", "joint2"):
        assert active.metrics[joint]["max_steady_error"] < 0.1 * passive.metrics[joint][
            "max_steady_error"]
    # Before the first alarm the command is the inner controller's, bit for bit.
    before = passive.t < 2.0
    np.testing.assert_array_equal(active.tau_cmd[before], passive.tau_cmd[before])
    assert active.metrics["diagnosis"]["fault0"]["rho_error"] < 0.01


def test_batch_and_environment_run_the_wrapper_as_simulate_does() -> None:
    short = ["duration=3.0", "metrics.steady_state_from=2.0", "faults.0.start=1.0",
             "faults.1.start=1.0"]
    scenarios = [load_scenario(CGF, [*short, *o]) for o in (
        DIAGNOSED, [*DIAGNOSED, "diagnosis.gain=[80, 40]", "diagnosis.active=true"],
        [*DIAGNOSED, "diagnosis.active=true", "faults.0.value=0.5"], [],
        ["diagnosis.observer=ndob", "diagnosis.detector=cusum"],
        ["diagnosis.observer=ndob", "diagnosis.detector=cusum", "diagnosis.level=0.1"])]
    # Runs of one structure are one stacked wrapper around one stacked controller.
    controllers = [prepare(s).controller for s in scenarios[1:3]]
    assert all(isinstance(c, Diagnosed) and c.batchable for c in controllers)
    stacked = Controller.stack(controllers)
    assert stacked.shape == (2, 2) and stacked.inner.shape == (2, 2)
    # Passive, active (two runs), bare, NDOB with CUSUM (two runs): four groups.
    groups = Controllers([prepare(s).controller for s in scenarios], 2)._groups
    assert [len(rows) for rows, _ in groups] == [1, 2, 1, 2]
    for batched, sc in zip(simulate_batch(scenarios), scenarios, strict=True):
        alone = simulate(sc)
        assert batched.equal_arrays(alone) and batched.metrics == alone.metrics, sc.diagnosis
        assert list(alone.signals) == (list(DIAGNOSIS_SIGNALS) if sc.diagnosis else [])
    sc = scenarios[2]
    seen, _ = episode(sc)  # the environment's policy is wrapped as the run's controller
    alone = simulate(sc)
    for name in ("q", "tau_cmd", "tau_applied"):
        np.testing.assert_array_equal(getattr(seen, name), getattr(alone, name), err_msg=name)
    passive = simulate(load_scenario(CGF, [*short, *DIAGNOSED, "faults.0.value=0.5"]))
    assert not np.array_equal(alone.tau_cmd, passive.tau_cmd)  # FTC acted


def test_the_online_scores_equal_those_of_the_whole_run() -> None:
    sc = gain_scenario(0.5, "diagnosis.detector=cusum")
    assert simulate(sc, keep=False).metrics == simulate(sc).metrics


def test_the_log_has_diagnosis_channels_that_match_the_run(tmp_path, capsys) -> None:
    sc = load_scenario(CDF, ["duration=2.5", "metrics.steady_state_from=2.2", *DIAGNOSED,
                             "faults.0.start=2.0", "faults.1.start=2.0"])
    mcap = McapRecorder(tmp_path / "logs", flush_every=300)
    rrd = tmp_path / "run.rrd"
    result = simulate(sc, recorders=[mcap, RerunRecorder(rrd_path=rrd)])
    summary = log_summary(mcap.path)
    for name in DIAGNOSIS_SIGNALS:
        assert summary["channels"][f"/diagnosis/{name}"] == len(result)
        assert f"/controller/{name}" not in summary["channels"]
    loaded = load_log(mcap.path)
    assert loaded.equal_arrays(result) and set(loaded.signals) == set(DIAGNOSIS_SIGNALS)
    # Through the log's JSON: NaN (no estimate settled in 0.5 s) is NaN again.
    assert json.dumps(loaded.metrics["diagnosis"]) == json.dumps(result.metrics["diagnosis"])
    assert math.isnan(result.metrics["diagnosis"]["fault0"]["rho_error"])
    recording = Rrd(rrd)
    _, values = recording.column("/plots/signal/rho_hat/joint2", "Scalars:scalars")
    np.testing.assert_array_equal(values, result.signals["rho_hat"][:, 1])
    with pytest.raises(SystemExit) as code:
        main(["info", str(mcap.path)])
    out = capsys.readouterr().out
    assert code.value.code == 0 and "diagnosis" in out and "false alarms: 0" in out
    assert "0: offset" in out and "1: offset" in out and "joint1" in out


def test_the_ros2_log_carries_the_diagnosis_channels_too(tmp_path) -> None:
    sc = load_scenario(CDF, ["duration=0.4", "metrics.steady_state_from=0.2", *DIAGNOSED])
    mcap = McapRecorder(tmp_path / "logs", ros2=True)
    result = simulate(sc, recorders=[mcap])
    assert {f"/diagnosis/{name}" for name in DIAGNOSIS_SIGNALS} <= set(
        log_summary(mcap.path)["channels"])
    assert load_log(mcap.path).equal_arrays(result)
    converted = convert_log(mcap.path, tmp_path / "protobuf.mcap", ros2=False)
    assert load_log(converted).equal_arrays(result)


def test_a_run_without_diagnosis_logs_no_diagnosis_channel(tmp_path) -> None:
    sc = load_scenario(CDF, ["duration=0.3", "metrics.steady_state_from=0.1"])
    assert "diagnosis" not in sc.resolved() and "diagnosis" not in simulate(sc).metrics
    mcap = McapRecorder(tmp_path / "logs")
    simulate(sc, recorders=[mcap])
    assert not any(t.startswith("/diagnosis") for t in log_summary(mcap.path)["channels"])


BAD = [
    ("diagnosis: {gain: 50}", "bad.yaml:3: diagnosis.observer: missing required key"),
    ("diagnosis: {observer: kalman}",
     "bad.yaml:3: diagnosis.observer: must be 'momentum' or 'ndob', got 'kalman'"),
    ("diagnosis:\n  observer: momentum\n  drift: 1.0",
     "bad.yaml:5: diagnosis.drift: belongs to detector: cusum, and the detector is 'threshold'"),
    ("diagnosis:\n  observer: momentum\n  detector: cusum\n  slope: 0.1",
     "bad.yaml:6: diagnosis.slope: belongs to detector: threshold"),
    ("diagnosis: {observer: momentum, gain: 2500}",
     "bad.yaml:3: diagnosis.gain: must be below 2 / control period = 2000 1/s"),
    ("diagnosis: {observer: momentum, gain: [50, 50, 50]}",
     "bad.yaml:3: diagnosis.gain: 3 values given, the plant has 2 joints"),
    ("diagnosis: {observer: ndob, threshold: -1}",
     "bad.yaml:3: diagnosis.threshold: must be >= 0 for each joint"),
    ("diagnosis: {observer: momentum, estimator: {forgetting: 1.5}}",
     "bad.yaml:3: diagnosis.estimator.forgetting"),
    ("diagnosis: {observer: momentum, windw: 1}", "bad.yaml:3: diagnosis.windw: unknown key"),
]


@pytest.mark.parametrize(("text", "expected"), BAD, ids=[b[1].split(": ")[1] for b in BAD])
def test_a_bad_diagnosis_key_is_one_located_line(tmp_path, text: str, expected: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(f"name: bad\nduration: 1.0\n{text}\n")
    with pytest.raises(UserError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message and expected.replace("bad.yaml", str(path)) in message, message


def test_a_controller_reporting_a_diagnosis_signal_s_name_is_refused_in_one_line() -> None:
    class Reporting(Controller):
        signals = ("residual",)

        def compute(self, t, q, qdot, ref):
            raise AssertionError("never run")

    sc = load_scenario(CDF, ["duration=0.1", "metrics.steady_state_from=0.05", *DIAGNOSED])
    with pytest.raises(UserError, match=r"diagnosis: the controller reports \['residual'\]"):
        simulate(sc, controller=Reporting(sc.period))


def test_a_controller_without_a_nominal_model_is_refused_in_one_line() -> None:
    class Bare:  # a user's object with compute and reset only
        period = 1e-3

        def reset(self) -> None:
            pass

        def compute(self, t, q, qdot, ref):
            raise AssertionError("never run")

    sc = load_scenario(CDF, ["duration=0.1", "metrics.steady_state_from=0.05", *DIAGNOSED])
    with pytest.raises(UserError, match=r"diagnosis: the observer runs on the controller's "
                                        r"nominal model, and Bare has none"):
        simulate(sc, controller=Bare())


def test_an_alarm_another_active_fault_explains_does_not_isolate_this_one() -> None:
    # Both joints fail at 1 s; joint 1 alarms first, joint 2 two periods later.
    sc = load_scenario(CDF, ["duration=2.0", "metrics.steady_state_from=1.5", *DIAGNOSED,
                             "faults=[{joint: joint1, kind: offset, value: 30, start: 1.0}, "
                             "{joint: joint2, kind: offset, value: 30, start: 1.0}]"])
    t = np.arange(2000) * T
    alarm = np.zeros((2000, 2), dtype=bool)
    alarm[1002:, 0] = alarm[1004:, 1] = True
    on = t >= 1.0 - 1e-9
    active = np.stack([on, on], axis=1)
    zeros, nan = np.zeros((2000, 2)), np.full((2000, 2), np.nan)
    scores = Scores(sc)
    scores.fold(t, alarm, nan, nan, zeros, zeros, active, np.ones((2000, 2)), zeros)
    out = scores.metrics()
    assert out["fault0"]["isolated"] == 1 and out["fault1"]["isolated"] == 2
    assert out["fault1"]["delay"] == pytest.approx(0.004)


def test_a_lock_counts_as_observable_and_is_detected() -> None:
    # A lock leaves τ_applied = τ_cmd (its torque is a constraint force): observable by
    # definition, and the momentum residual sees the constraint's torque.
    sc = load_scenario(CGF, ["duration=0.5", "metrics.steady_state_from=0.2", *DIAGNOSED,
                             "faults=[{joint: joint1, kind: lock, start: 0.1}]"])
    score = simulate(sc).metrics["diagnosis"]["fault0"]
    assert score["observable"] and score["detected"] and not score["missed"]
    assert score["isolated"] == 1
