"""The fractional-order PID (`fopid`) and the observer-based SMC (`ndob_smc`): tracking with
their default gains, the disturbance observer against its error equation on the paper's
arm and on a three-link arm, the PI^λD^μ terms against the integer PID and the fractional
calculus, the batched engine bit for bit, the observer's estimate in the result, the MCAP
log and Rerun, and bad gains refused in one located line."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from fsmc_mj import UserError, load_log, load_scenario, simulate
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.controllers import Command, Controller, FractionalPID, NdobSMC, make_controller
from fsmc_mj.core.controllers.fopid import FractionalPIDTerms
from fsmc_mj.core.dynamics import PAPER_DYNAMICS
from fsmc_mj.core.observers import DisturbanceObserver
from fsmc_mj.core.references import ReferenceSample
from fsmc_mj.env import make_env, policy_from
from fsmc_mj.recorders import mcap_log
from fsmc_mj.recorders.mcap_log import McapRecorder, convert_log, log_summary, signal_topic
from fsmc_mj.recorders.rerun_rec import RerunRecorder, replay
from tests.conftest import SCENARIOS
from tests.test_period import episode
from tests.test_rerun_rec import Rrd

PAPER = SCENARIOS / "paper" / "hw_offset_300.yaml"
THREE_LINK = SCENARIOS.parent / "tests" / "scenarios" / "three_link.yaml"
SHORT = ["duration=0.5", "metrics.steady_state_from=0.2"]
LAWS = ("fopid", "ndob_smc")


@pytest.mark.parametrize("law", LAWS)
def test_each_law_tracks_the_paper_sinusoid_with_its_default_gains(law: str) -> None:
    # Measured: fopid 1.4e-4 / 6.7e-4 rad, ndob_smc 6.5e-4 / 1.3e-3 rad (joint 1 / 2).
    result = simulate(load_scenario(PAPER, ["faults=[]", f"controller.kind={law}"]))
    assert result.ok
    steady = result.t >= 3.0
    for j, joint in enumerate(("joint1", "joint2")):
        assert result.metrics[joint]["max_steady_error"] <= 1e-2
        # The torque the arm needs on the sinusoid (≈ 540 and 220 N·m), no chattering.
        assert np.abs(result.tau_cmd[steady, j]).max() <= (600.0, 250.0)[j]


def test_the_observer_cancels_an_offset_fault_the_plain_smc_does_not() -> None:
    healthy = simulate(load_scenario(PAPER, ["controller.kind=ndob_smc"]))
    plain = simulate(load_scenario(PAPER, ["controller.kind=smc"]))
    for joint in ("joint1", "joint2"):
        assert healthy.metrics[joint]["max_steady_error"] <= 1e-2
        assert plain.metrics[joint]["max_steady_error"] > 10 * healthy.metrics[joint][
            "max_steady_error"]


def _error_equation(result, gain: np.ndarray, mass: np.ndarray, d: np.ndarray) -> None:
    """The estimate's error e_d = d − d̂ against ė_d = −Λ M⁻¹ e_d, e_d(0) = d, after one
    and three of its slowest time constants."""
    rate = np.diag(gain) @ np.linalg.inv(mass)
    rates, left = scipy.linalg.eig(rate, left=True, right=False)
    slow = int(np.argmin(rates.real))
    tau, mode = 1.0 / rates.real[slow], left[:, slow].real
    error = d - result.signals["d_hat"]
    for multiple in (1, 3):
        k = round(multiple * tau / (result.t[1] - result.t[0]))
        expected = scipy.linalg.expm(-rate * result.t[k]) @ d
        assert np.abs(error[k] - expected).max() <= 0.005 * np.abs(d).max()
        # The slow mode has shrunk by e^(-multiple) (backward Euler: within 3 %).
        assert mode @ error[k] / (mode @ d) == pytest.approx(math.exp(-multiple), rel=0.03)


def test_the_estimate_converges_to_an_offset_fault_with_its_time_constant() -> None:
    # T_off = (30, -20) N·m from t = 0: the lumped disturbance d = T_off, at rest.
    sc = load_scenario(PAPER, [
        *SHORT, "controller.kind=ndob_smc", "reference={kind: constant, value: [1.0, 0.0]}",
        "faults=[{joint: joint1, kind: offset, value: 30.0}, "
        "{joint: joint2, kind: offset, value: -20.0}]"])
    result = simulate(sc)
    d = np.array([30.0, -20.0])
    np.testing.assert_allclose(result.tau_applied - result.tau_cmd, np.tile(d, (len(result), 1)),
                               atol=1e-9)  # the fault is the disturbance
    mass = PAPER_DYNAMICS.mass_matrix(np.array([1.0, 0.0]))
    _error_equation(result, np.full(2, 1000.0), mass, d)
    assert np.abs(result.signals["d_hat"][-1] - d).max() <= 1e-3 * np.abs(d).max()


def test_on_three_joints_with_a_mujoco_model_the_estimate_follows_the_same_equation() -> None:
    q0 = np.array([0.3, -0.2, 0.1])
    d = np.array([0.5, -0.3, 0.2])
    sc = load_scenario(THREE_LINK, [
        "duration=1.0", "faults=[]",
        "controller={kind: ndob_smc, observer: 20.0, model: {kind: mujoco}}",
        f"reference={{kind: constant, value: {q0.tolist()}}}", "initial={from_reference: true}",
        f"disturbance={{kind: constant, value: {d.tolist()}}}"])
    result = simulate(sc)
    model = make_controller(sc.controller, sc.period, sc.nominal_mjcf).model
    _error_equation(result, np.full(3, 20.0), model.mass_matrix(q0), d)


def test_the_observer_alone_is_its_discrete_low_pass_of_the_residual() -> None:
    # Outside any controller: a made-up sampled motion and torque, step by step against
    # (M Λ⁻¹ + T I) d̂_k = M Λ⁻¹ d̂_{k-1} + T d̃_k, computed here with a plain solve.
    period, gain = 1e-3, np.array([300.0, 700.0])
    observer = DisturbanceObserver(PAPER_DYNAMICS, period, gain)
    rng = np.random.default_rng(0)
    q, qdot, tau = rng.normal(size=(3, 20, 2))
    previous = np.zeros(2)
    for k in range(20):
        got = observer.step(q[k], qdot[k], tau[k - 1])
        if k:
            m = PAPER_DYNAMICS.mass_matrix(q[k])
            raw = m @ ((qdot[k] - qdot[k - 1]) / period) + PAPER_DYNAMICS.bias(
                q[k], qdot[k]) - tau[k - 1]
            a = m / gain
            previous = np.linalg.solve(a + period * np.eye(2), a @ previous + period * raw)
        np.testing.assert_allclose(got, previous, rtol=1e-12, atol=1e-12)
    # A batch of rows is each row alone, bit for bit.
    stacked = DisturbanceObserver(PAPER_DYNAMICS, period, np.stack([gain, 2 * gain]))
    alone = [DisturbanceObserver(PAPER_DYNAMICS, period, g) for g in (gain, 2 * gain)]
    for k in range(20):
        rows = stacked.step(np.stack([q[k], q[k]]), np.stack([qdot[k]] * 2),
                            np.stack([tau[k - 1]] * 2))
        for i, one in enumerate(alone):
            assert np.array_equal(rows[i], one.step(q[k], qdot[k], tau[k - 1]))
    with pytest.raises(ValueError, match="gain must be > 0"):
        DisturbanceObserver(PAPER_DYNAMICS, period, [1.0, 0.0])


def _reference(t: float) -> ReferenceSample:
    return ReferenceSample(np.array([np.sin(t), 0.5 * np.cos(2 * t)]),
                           np.array([np.cos(t), -np.sin(2 * t)]),
                           np.array([-np.sin(t), -2 * np.cos(2 * t)]))


def test_integer_orders_are_the_integer_pid_computed_by_hand() -> None:
    period = 1e-3
    kp, ki, kd = np.array([400.0, 300.0]), np.array([200.0, 500.0]), np.array([40.0, 30.0])
    law = FractionalPID(period, lam=1.0, mu=1.0, kp=kp, ki=ki, kd=kd)
    rng = np.random.default_rng(1)
    integral, e_last = np.zeros(2), None
    for k in range(6):
        t = k * period
        q, qdot = rng.normal(size=(2, 2))
        ref = _reference(t)
        e, edot = ref.q - q, ref.qdot - qdot
        if e_last is not None:
            integral = integral + period * (e + e_last) / 2
        e_last = e
        accel = ref.qddot + kp * e + ki * integral + kd * edot
        by_hand = PAPER_DYNAMICS.mass_matrix(q) @ accel + PAPER_DYNAMICS.bias(q, qdot)
        np.testing.assert_allclose(law.compute(t, q, qdot, ref).tau, by_hand, rtol=1e-12)


@pytest.mark.parametrize("method", ["l1", "soe"])
def test_the_fractional_terms_are_the_fractional_integral_and_derivative(method: str) -> None:
    period, n = 1e-3, 1001
    t = np.arange(n) * period
    lam, mu = 0.6, 0.3
    # e = 1: I^λ 1 = t^λ / Γ(1 + λ), D^μ 1 = 0; e = t: D^μ t = t^(1−μ) / Γ(2 − μ).
    # The L1 scheme is exact on these (trapezoidal y = t is linear): up to rounding, and
    # the soe's kernel tolerance.
    terms = FractionalPIDTerms(lam, mu, period, (2,), method)
    out = np.array([np.concatenate(terms.step(np.array([1.0, tk]), np.array([0.0, 1.0])))
                    for tk in t])
    tol = 1e-12 if method == "l1" else 1e-7
    np.testing.assert_allclose(out[:, 0], t**lam / math.gamma(1 + lam), atol=tol)
    np.testing.assert_allclose(out[:, 2], 0.0, atol=tol)
    np.testing.assert_allclose(out[:, 3], t ** (1 - mu) / math.gamma(2 - mu), atol=tol)
    # Orders towards 1: the terms approach ∫e and ė of a smooth e.
    near = FractionalPIDTerms(0.999, 0.999, period, (1,), method)
    integral, derivative = np.array([near.step(np.sin([tk]), np.cos([tk])) for tk in t])[
        :, :, 0].T
    np.testing.assert_allclose(integral, 1 - np.cos(t), atol=2e-3)
    np.testing.assert_allclose(derivative[10:], np.cos(t[10:]), atol=1e-2)


#: Runs of one lockstep group: each law with its variants, beside the FSMC and PD.
MIXED = {
    "fopid": ["controller.kind=fopid"],
    "fopid gains": ["controller={kind: fopid, kp: [300.0, 500.0], ki: [100.0, 800.0], "
                    "kd: [30.0, 50.0]}"],
    "fopid integer": ["controller={kind: fopid, lambda: 1.0, mu: 1.0}"],
    "fopid orders": ["controller={kind: fopid, lambda: 0.5, mu: 0.7}"],
    "fopid l1 (alone)": ["controller={kind: fopid, fractional: {method: l1}}"],
    "ndob_smc": ["controller.kind=ndob_smc"],
    "ndob_smc gains": ["controller={kind: ndob_smc, observer: [300.0, 2000.0], C: [10.0, 30.0]}"],
    "fsmc": [],
    "pd": ["controller.kind=pd"],
}


def test_the_batched_engine_equals_simulate_bit_for_bit_estimate_included() -> None:
    base = ["duration=0.6", "metrics.steady_state_from=0.3"]
    scenarios = [load_scenario(PAPER, [*base, *o]) for o in MIXED.values()]
    for name, batched, scenario in zip(MIXED, simulate_batch(scenarios), scenarios,
                                       strict=True):
        alone = simulate(scenario)
        assert batched.equal_arrays(alone) and batched.metrics == alone.metrics, name
        assert list(alone.signals) == (["d_hat"] if "ndob" in name else []), name


@pytest.mark.parametrize("law", LAWS)
def test_the_environment_drives_each_law_as_simulate_does(law: str) -> None:
    sc = load_scenario(PAPER, ["duration=0.3", "metrics.steady_state_from=0.1",
                               f"controller.kind={law}"])
    alone = simulate(sc)
    seen, end = episode(sc)
    assert end == (alone.status, alone.status_time, alone.status_reason)
    for name in ("q", "qdot", "tau_cmd", "tau_applied"):
        np.testing.assert_array_equal(getattr(seen, name), getattr(alone, name), err_msg=name)
    if law == "ndob_smc":  # the agent's controller reports the estimate the run recorded
        controller = make_controller(sc.controller, sc.period)
        env, policy, estimates = make_env(sc), policy_from(controller, sc), []
        step = env.reset()
        while not step.last():
            step = env.step(policy(step))
            estimates.append(controller.report()[0])
        np.testing.assert_array_equal(estimates, alone.signals["d_hat"])


def test_stacked_controllers_compute_each_row_as_alone() -> None:
    ref = _reference(0.0)
    rng = np.random.default_rng(2)
    for law in (FractionalPID(1e-3, kp=(300.0, 400.0)), FractionalPID(1e-3, kp=(500.0, 50.0)),
                NdobSMC(1e-3), NdobSMC(1e-3, observer=(10.0, 50.0))):
        assert law.batchable
    rows = [NdobSMC(1e-3), NdobSMC(1e-3, observer=(10.0, 50.0), K=(1.0, 2.0))]
    stacked = Controller.stack(rows)
    for k in range(5):
        q, qdot = rng.normal(size=(2, 2, 2))
        command = stacked.compute(k * 1e-3, q, qdot, ref)
        for i, row in enumerate(rows):
            assert np.array_equal(command.tau[i], row.compute(k * 1e-3, q[i], qdot[i], ref).tau)
            assert np.array_equal(stacked.report()[0][i], row.report()[0])


@pytest.mark.parametrize("ros2", [False, True], ids=["protobuf", "ros2"])
def test_the_estimate_is_in_the_result_the_log_and_rerun(tmp_path, ros2: bool,
                                                         monkeypatch) -> None:
    sc = load_scenario(PAPER, [*SHORT, "controller.kind=ndob_smc"])
    mcap = McapRecorder(tmp_path / "mcap", ros2=ros2, flush_every=77)
    rrd = tmp_path / "run.rrd"
    result = simulate(sc, recorders=[mcap, RerunRecorder(rrd_path=rrd)])
    d_hat = result.signals["d_hat"]
    assert d_hat.shape == (len(result), 2) and np.abs(d_hat[-1]).min() > 10.0  # T_off = 300
    loaded = load_log(mcap.path)
    assert loaded.equal_arrays(result)  # the estimate included, bit for bit
    summary = log_summary(mcap.path)
    assert summary["channels"][signal_topic("d_hat")] == len(result) == summary["sample_count"]
    converted = convert_log(mcap.path, tmp_path / "converted.mcap", ros2=not ros2)
    assert load_log(converted).equal_arrays(result)
    replay(mcap.path, rrd_path=tmp_path / "replay.rrd")  # the replay draws it from the log
    for recording in (Rrd(rrd), Rrd(tmp_path / "replay.rrd")):
        for j, joint in enumerate(("joint1", "joint2")):
            _, values = recording.column(f"/plots/signal/d_hat/{joint}", "Scalars:scalars")
            np.testing.assert_array_equal(values, d_hat[:, j])
    # mcap's own decoders read the same numbers.
    monkeypatch.setattr(mcap_log, "channel_payloads", lambda *args: None)
    assert load_log(mcap.path).equal_arrays(result)


def test_a_controller_without_signals_logs_and_plots_none(tmp_path) -> None:
    sc = load_scenario(PAPER, [*SHORT, "controller.kind=fopid"])
    mcap = McapRecorder(tmp_path / "mcap")
    rrd = tmp_path / "run.rrd"
    result = simulate(sc, recorders=[mcap, RerunRecorder(rrd_path=rrd)])
    assert result.signals == {}
    assert not any(t.startswith("/controller/") for t in log_summary(mcap.path)["channels"])
    assert not any("plots/signal" in p for p in Rrd(rrd).rows)


class _Reports(Controller):
    """A user's controller that names a signal and reports something else."""

    signals = ("x",)

    def compute(self, t, q, qdot, ref) -> Command:
        return Command(np.zeros(2), np.zeros(2))

    def report(self):
        return (np.zeros(3),)


def test_a_user_controller_reporting_the_wrong_shape_is_one_line() -> None:
    sc = load_scenario(PAPER, [*SHORT])
    with pytest.raises(UserError) as err:
        simulate(sc, controller=_Reports(sc.period))
    assert str(err.value).startswith("_Reports.report returned the signal 'x' array(")
    assert "expected 2 values, one per joint" in str(err.value)


@pytest.mark.parametrize(("law", "key", "value", "said"), [
    ("fopid", "lambda", "1.5", "controller.lambda: must be in (0, 1], got 1.5"),
    ("fopid", "mu", "0.0", "controller.mu: must be in (0, 1], got 0.0"),
    ("fopid", "ki", "-1.0", "controller.ki: must be >= 0 for each joint, got [-1.0, -1.0]"),
    ("ndob_smc", "observer", "[100.0, 0.0]",
     "controller.observer: must be > 0 for each joint, got [100.0, 0.0]"),
    ("ndob_smc", "phi", "0.0", "controller.phi: must be > 0 for each joint, got [0.0, 0.0]"),
])
def test_bad_gains_and_orders_are_one_located_line(tmp_path, law, key, value, said) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(f"name: bad\nduration: 1.0\ncontroller:\n  kind: {law}\n  {key}: {value}\n")
    with pytest.raises(UserError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}:5: {said}"
