"""Sensor faults: each kind against its equation, who sees the measured state (the
controller, the environment's observation) and who the true one (the record, the
metrics, the reward), the schema's lines, and simulate, the batched engine and the
environment bit for bit alike, and the logs: the measured state on its own MCAP channel
and beside the true angle in Rerun."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from fsmc_mj import UserError, load_log, load_scenario, simulate
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.controllers import PD
from fsmc_mj.core.faults import label
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import Scenario
from fsmc_mj.env import make_env, policy_from
from fsmc_mj.recorders.mcap_log import (
    JOINT_STATES_MEASURED,
    McapRecorder,
    convert_log,
    log_summary,
    recover,
    run_info,
)
from fsmc_mj.recorders.rerun_rec import FAULT_LANE_STEP, RerunRecorder, replay
from tests.test_period import CGF, LAWS, SHORT, episode
from tests.test_rerun_rec import Rrd

PD_LAW = ["controller.kind=pd"]


def run(*faults: str, extra: tuple[str, ...] = ()) -> tuple[Scenario, RunResult]:
    sc = load_scenario(CGF, [*SHORT, *PD_LAW, f"faults=[{', '.join(faults)}]", *extra])
    return sc, simulate(sc)


def rows(result: RunResult, start: float, end: float = np.inf) -> np.ndarray:
    """The samples inside [start, end), as the fault window reads them."""
    t = result.t
    return (start <= t + 1e-9) & (t + 1e-9 < end)


def test_bias_adds_b_inside_its_window_only() -> None:
    _, r = run("{joint: joint1, sensor: position, kind: bias, value: 0.05, start: 0.1, "
               "end: 0.2}")
    on = rows(r, 0.1, 0.2)
    np.testing.assert_array_equal(r.q_measured[on, 0], r.q[on, 0] + 0.05)
    np.testing.assert_array_equal(r.q_measured[~on, 0], r.q[~on, 0])
    np.testing.assert_array_equal(r.q_measured[:, 1], r.q[:, 1])
    np.testing.assert_array_equal(r.qdot_measured, r.qdot)
    np.testing.assert_array_equal(r.fault_active[:, 0], on)


def test_scale_multiplies_the_velocity_reading() -> None:
    _, r = run("{joint: joint2, sensor: velocity, kind: scale, value: 0.5}")
    np.testing.assert_array_equal(r.qdot_measured[:, 1], 0.5 * r.qdot[:, 1])
    np.testing.assert_array_equal(r.qdot_measured[:, 0], r.qdot[:, 0])
    np.testing.assert_array_equal(r.q_measured, r.q)


def test_drift_grows_at_its_rate_up_to_its_cap() -> None:
    _, r = run("{joint: joint1, sensor: position, kind: drift, rate: 0.5, cap: 0.03, "
               "start: 0.1}")
    on = rows(r, 0.1)
    offset = np.minimum(0.5 * np.maximum(r.t[on] - 0.1, 0.0), 0.03)
    np.testing.assert_array_equal(r.q_measured[on, 0], r.q[on, 0] + offset)
    assert offset[-1] == 0.03 and 0.0 < offset[10] < 0.03  # both regimes are reached
    np.testing.assert_array_equal(r.q_measured[~on, 0], r.q[~on, 0])


def test_stuck_holds_the_reading_of_the_period_before_onset_until_the_end() -> None:
    _, r = run("{joint: joint1, sensor: velocity, kind: stuck, start: 0.1, end: 0.2}")
    on = rows(r, 0.1, 0.2)
    onset = int(np.flatnonzero(on)[0])
    np.testing.assert_array_equal(r.qdot_measured[on, 0], r.qdot[onset - 1, 0])
    assert np.ptp(r.qdot[on, 0]) > 0.01  # the arm moves while the reading stands
    np.testing.assert_array_equal(r.qdot_measured[~on, 0], r.qdot[~on, 0])


def test_stuck_from_t0_holds_the_first_reading() -> None:
    _, r = run("{joint: joint2, sensor: position, kind: stuck}")
    np.testing.assert_array_equal(r.q_measured[:, 1], r.q[0, 1])


def test_noise_is_its_own_seeded_stream() -> None:
    noise = "{joint: joint1, sensor: position, kind: noise, std: 0.01}"
    sc, r = run(noise, extra=("seed=7",))
    draws = (r.q_measured[:, 0] - r.q[:, 0]) / 0.01
    assert abs(draws.mean()) < 0.2 and 0.8 < draws.std() < 1.2
    assert simulate(sc).equal_arrays(r)  # same seed, same numbers
    _, other_seed = run(noise, extra=("seed=8",))
    assert not np.allclose(other_seed.q_measured[:, 0] - other_seed.q[:, 0], draws * 0.01)
    # An actuator noise entry at the same index and seed draws another stream.
    _, torque = run("{joint: joint1, kind: noise, std: 1.0}", extra=("seed=7",))
    actuator = torque.tau_applied[:, 0] - torque.tau_cmd[:, 0]
    assert abs(np.corrcoef(actuator[1:], draws[1:])[0, 1]) < 0.2


def test_intermittent_applies_the_wrapped_reading_in_its_on_phases_only() -> None:
    _, r = run("{joint: joint1, sensor: position, kind: intermittent, start: 0.05, "
               "period: 0.1, duty: 0.3, fault: {kind: bias, value: 0.05}}")
    on = rows(r, 0.05) & ((r.t - 0.05 + 1e-9) % 0.1 < 0.03)
    assert 0.2 < on.mean() < 0.35
    np.testing.assert_array_equal(r.q_measured[on, 0], r.q[on, 0] + 0.05)
    np.testing.assert_array_equal(r.q_measured[~on, 0], r.q[~on, 0])
    np.testing.assert_array_equal(r.fault_active[:, 0], on)


def test_an_intermittent_stuck_reading_freezes_anew_at_each_on_phase() -> None:
    _, r = run("{joint: joint2, sensor: position, kind: intermittent, "
               "windows: [[0.1, 0.15], [0.2, 0.25]], fault: {kind: stuck}}")
    for t0, t1 in ((0.1, 0.15), (0.2, 0.25)):
        on = rows(r, t0, t1)
        onset = int(np.flatnonzero(on)[0])
        np.testing.assert_array_equal(r.q_measured[on, 1], r.q[onset - 1, 1])
    off = ~(rows(r, 0.1, 0.15) | rows(r, 0.2, 0.25))
    np.testing.assert_array_equal(r.q_measured[off, 1], r.q[off, 1])
    assert r.q_measured[rows(r, 0.1, 0.15), 1][0] != r.q_measured[rows(r, 0.2, 0.25), 1][0]


def test_dropout_holds_the_last_reading_while_it_loses_every_sample() -> None:
    _, r = run("{joint: joint2, sensor: velocity, kind: dropout, start: 0.1, end: 0.2}")
    on = rows(r, 0.1, 0.2)
    onset = int(np.flatnonzero(on)[0])
    np.testing.assert_array_equal(r.qdot_measured[on, 1], r.qdot[onset - 1, 1])
    np.testing.assert_array_equal(r.qdot_measured[~on, 1], r.qdot[~on, 1])


def test_dropout_with_a_probability_loses_that_share_of_samples_and_holds() -> None:
    _, r = run("{joint: joint1, sensor: position, kind: dropout, probability: 0.3}")
    lost = r.q_measured[:, 0] != r.q[:, 0]
    assert 0.2 < lost.mean() < 0.4
    for k in np.flatnonzero(lost):  # a lost sample is the previous reading
        assert r.q_measured[k, 0] == r.q_measured[k - 1, 0]


def test_quantization_rounds_to_the_nearest_count() -> None:
    _, r = run("{joint: joint1, sensor: position, kind: quantization, counts: 4096}")
    step = 2 * np.pi / 4096
    np.testing.assert_array_equal(r.q_measured[:, 0], step * np.round(r.q[:, 0] / step))
    assert np.abs(r.q_measured[:, 0] - r.q[:, 0]).max() <= step / 2
    assert len(np.unique(r.q_measured[:, 0])) < len(np.unique(r.q[:, 0]))


def test_delay_reads_the_sample_of_whole_periods_earlier() -> None:
    sc, r = run("{joint: joint1, sensor: velocity, kind: delay, value: 0.0025}")
    lag = 3  # 2.5 ms at a 1 ms period: the latest reading at or before t − d
    assert sc.period == 0.001
    np.testing.assert_array_equal(r.qdot_measured[lag:, 0], r.qdot[:-lag, 0])
    np.testing.assert_array_equal(r.qdot_measured[:lag, 0], r.qdot[0, 0])


def test_spikes_add_plus_or_minus_the_magnitude_with_their_probability() -> None:
    _, r = run("{joint: joint2, sensor: position, kind: spikes, probability: 0.2, "
               "magnitude: 0.5}")
    jump = r.q_measured[:, 1] - r.q[:, 1]
    hit = jump != 0.0
    assert 0.12 < hit.mean() < 0.28
    np.testing.assert_allclose(np.abs(jump[hit]), 0.5, rtol=0, atol=1e-15)
    assert (jump > 0).any() and (jump < 0).any()


def test_entries_on_one_channel_apply_in_list_order() -> None:
    _, r = run("{joint: joint1, sensor: position, kind: bias, value: 0.05}",
               "{joint: joint1, sensor: position, kind: scale, value: 2.0}")
    np.testing.assert_array_equal(r.q_measured[:, 0], 2.0 * (r.q[:, 0] + 0.05))


def test_a_condition_reads_the_true_state_and_latches() -> None:
    _, r = run("{joint: joint1, sensor: position, kind: bias, value: 0.2, "
               "when: 'q1 < 0.9 and q1 > 0.85', latch: true}")
    holds = (r.q[:, 0] < 0.9) & (r.q[:, 0] > 0.85)
    first = int(np.argmax(holds))
    assert 0 < first < len(r) - 10
    on = np.arange(len(r)) >= first
    np.testing.assert_array_equal(r.fault_active[:, 0], on)
    np.testing.assert_array_equal(r.q_measured[on, 0], r.q[on, 0] + 0.2)
    assert not holds[on].all()  # latched: stays on after it no longer holds


def test_an_actuator_fault_condition_reads_true_or_measured_names() -> None:
    bias = "{joint: joint1, sensor: position, kind: bias, value: 0.1, start: 0.1}"
    _, r = run(bias, "{joint: joint2, kind: gain, value: 0.5, when: 'qm1 > 0.95'}",
               "{joint: joint2, kind: offset, value: 1.0, when: 'q1 > 0.95'}")
    measured, true = r.q_measured[:, 0] > 0.95, r.q[:, 0] > 0.95
    assert measured.sum() > true.sum() > 0
    np.testing.assert_array_equal(r.fault_active[:, 1], measured)
    np.testing.assert_array_equal(r.fault_active[:, 2], true)


class Seeing(PD):
    """A PD that keeps what it was given."""

    def reset(self) -> None:
        super().reset()
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def compute(self, t, q, qdot, ref):
        self.seen.append((q.copy(), qdot.copy()))
        return super().compute(t, q, qdot, ref)


def test_the_controller_sees_the_measured_state_the_record_and_metrics_the_true_one() -> None:
    sc, r = run("{joint: joint1, sensor: position, kind: bias, value: 0.05, start: 0.1}",
                "{joint: joint2, sensor: velocity, kind: noise, std: 0.1}")
    law = Seeing(sc.period)
    seen = simulate(sc, controller=law)
    assert seen.equal_arrays(r)
    np.testing.assert_array_equal(np.array([q for q, _ in law.seen]), r.q_measured)
    np.testing.assert_array_equal(np.array([v for _, v in law.seen]), r.qdot_measured)
    assert not np.array_equal(r.q_measured, r.q)
    np.testing.assert_array_equal(r.e, r.q_ref - r.q)  # the error the metrics take is true
    on = rows(r, sc.steady_state_from)
    assert r.metrics["joint1"]["max_steady_error"] == np.abs(r.e[on, 0]).max()
    assert r.metrics["joint1"]["max_abs_error"] == np.abs(r.e[:, 0]).max()


def test_without_sensor_faults_the_measured_state_is_the_true_one() -> None:
    _, r = run("{joint: joint1, kind: gain, value: 0.4, start: 0.05}")
    assert r.q_measured is r.q and r.qdot_measured is r.qdot


def test_actuator_and_sensor_entries_keep_their_columns() -> None:
    sc, r = run("{joint: joint2, kind: offset, value: 6.0, start: 0.2}",
                "{joint: joint1, sensor: position, kind: bias, value: 0.05, start: 0.1}")
    np.testing.assert_array_equal(r.fault_active[:, 0], rows(r, 0.2))
    np.testing.assert_array_equal(r.fault_active[:, 1], rows(r, 0.1))
    assert label(1, sc.faults[1]) == "1: position bias joint1 [0.1, ∞) s"


SENSOR = {
    "bias": "{joint: joint1, sensor: position, kind: bias, value: 0.05, start: 0.1}",
    "scale": "{joint: joint2, sensor: velocity, kind: scale, value: 0.7, end: 0.2}",
    "noise": "{joint: joint1, sensor: velocity, kind: noise, std: 0.2}",
    "drift": "{joint: joint2, sensor: position, kind: drift, rate: 0.3, cap: 0.02}",
    "stuck": "{joint: joint1, sensor: position, kind: stuck, start: 0.1, end: 0.2}",
    "when": "{joint: joint2, sensor: position, kind: bias, value: -0.1, "
            "when: 'abs(e2) < 0.02', latch: true}",
    "dropout": "{joint: joint2, sensor: velocity, kind: dropout, probability: 0.5}",
    "quantization": "{joint: joint1, sensor: position, kind: quantization, counts: 1000}",
    "delay": "{joint: joint2, sensor: position, kind: delay, value: 0.004, start: 0.05}",
    "spikes": "{joint: joint1, sensor: velocity, kind: spikes, probability: 0.1, "
              "magnitude: 0.3}",
    "intermittent": "{joint: joint2, sensor: velocity, kind: intermittent, period: 0.05, "
                    "duty: 0.4, fault: {kind: noise, std: 0.2}}",
    "with_actuator": "{joint: joint1, kind: noise, std: 5.0}, "
                     "{joint: joint1, sensor: position, kind: noise, std: 0.01}",
}


def engines_agree(sc: Scenario) -> None:
    """simulate, the batched engine (beside a healthy run) and the environment run ``sc``
    bit for bit alike, with a measured state that is not the true one."""
    alone = simulate(sc)
    assert not np.array_equal(alone.q_measured, alone.q) or not np.array_equal(
        alone.qdot_measured, alone.qdot)
    other = load_scenario(CGF, [*SHORT, "controller.kind=pd", "controller.kp=300.0"])
    batched, healthy = simulate_batch([sc, other])
    assert batched.status == alone.status == "ok"
    assert batched.equal_arrays(alone) and batched.metrics == alone.metrics
    assert healthy.equal_arrays(simulate(other))
    seen, end = episode(sc)
    assert end == (alone.status, alone.status_time, alone.status_reason)
    pairs = {"q": "q_measured", "qdot": "qdot_measured", "tau_cmd": "tau_cmd",
             "tau_applied": "tau_applied", "t": "t", "q_ref": "q_ref"}
    for shown, kept in pairs.items():
        np.testing.assert_array_equal(getattr(seen, shown), getattr(alone, kept),
                                      err_msg=shown)


@pytest.mark.parametrize("kind", SENSOR)
@pytest.mark.parametrize("law", ["fsmc", "pd"])
def test_simulate_batch_and_environment_agree_bit_for_bit(law: str, kind: str) -> None:
    engines_agree(load_scenario(CGF, [*SHORT, *LAWS[law], f"faults=[{SENSOR[kind]}]"]))


def test_the_environment_rewards_the_true_error() -> None:
    sc = load_scenario(CGF, [*SHORT, *PD_LAW, f"faults=[{SENSOR['bias']}]"])
    alone = simulate(sc)
    env = make_env(sc)
    policy = policy_from(PD(sc.period), sc)
    step, rewards = env.reset(), []
    while not step.last():
        step = env.step(policy(step))
        rewards.append(step.reward)
    e = alone.q_ref[1:] - alone.q[1:]
    np.testing.assert_array_equal(rewards[:-1], [-float(x @ x) for x in e])


@pytest.mark.parametrize(("entry", "said"), [
    ("{joint: joint1, sensor: torque, kind: bias, value: 0.1}",
     "faults.0.sensor: must be 'position' or 'velocity', got 'torque'"),
    ("{joint: joint1, sensor: position, kind: gain, value: 0.1}",
     "faults.0.kind: unknown kind 'gain' (expected one of 'bias', 'scale', 'noise', "
     "'drift', 'stuck', 'dropout', 'quantization', 'delay', 'spikes', 'intermittent')"),
    ("{joint: joint1, sensor: position, kind: noise, rate: 1.0, std: 0.1}",
     "faults.0.rate: unknown key: 'rate' is a key of kind 'drift', and faults.0.kind is "
     "'noise'"),
    ("{joint: joint1, kind: bias, value: 0.1}", "faults.0.kind: unknown kind 'bias'"),
    ("{joint: joint1, sensor: position, kind: bias, value: 0.1, when: 'tau1 > 2'}",
     "faults.0.when: a sensor fault is tested while the state is measured, before the "
     "reading and the command: its condition may read q, qdot, e and t, got 'tau1 > 2'"),
    ("{joint: joint1, sensor: position, kind: bias, value: 0.1, when: 'abs(qm2) > 2'}",
     "faults.0.when: a sensor fault is tested while the state is measured"),
    ("{joint: joint1, sensor: velocity, kind: quantization, counts: 100}",
     "faults.0.sensor: quantization counts an encoder's angle: it needs sensor: position"),
    ("{joint: joint1, sensor: position, kind: dropout, probability: 0.0}",
     "faults.0.probability: must be in (0, 1], got 0.0"),
    ("{joint: joint1, sensor: position, kind: spikes, probability: 0.1}",
     "faults.0.magnitude: missing required key"),
    ("{joint: joint1, kind: intermittent, period: 0.1, duty: 0.5, "
     "fault: {sensor: position, kind: bias, value: 0.1}}",
     "faults.0.fault.sensor: an intermittent sensor fault takes sensor: on the "
     "intermittent entry itself"),
    ("{joint: joint1, sensor: position, kind: intermittent, period: 0.1, duty: 0.5, "
     "fault: {kind: gain, value: 0.1}}",
     "faults.0.fault.kind: unknown kind 'gain'"),
    ("{joint: joint1, sensor: position, kind: intermittent, period: 0.1, duty: 0.5, "
     "fault: {sensor: velocity, kind: bias, value: 0.1}}",
     "faults.0.fault.sensor: must be the wrapper's sensor (position)"),
    ("{joint: joint1, sensor: velocity, kind: intermittent, period: 0.1, duty: 0.5, "
     "fault: {kind: quantization, counts: 100}}",
     "faults.0.fault.sensor: quantization counts an encoder's angle"),
])
def test_a_bad_sensor_entry_is_one_line_at_its_key(tmp_path, entry: str, said: str) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(f"name: s\nduration: 0.1\nfaults:\n  - {entry}\n")
    with pytest.raises(UserError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}:4: {said}")


def test_a_position_bias_settles_a_computed_torque_pd_at_its_equilibrium() -> None:
    """Under q̂1 = q1 + b the PD (on the plant's own MuJoCo model) rests where
    M(q̂) Kp (q_d − q̂) = G(q) − G(q̂): gravity evaluated at the biased reading."""
    from scipy.optimize import fsolve

    from fsmc_mj.core.dynamics import nominal_model

    q_d, b = np.array([0.5, -0.3]), 0.05
    sc = load_scenario(CGF, [
        "duration=4.0", "metrics.steady_state_from=1.0", "initial.q=[0.5, -0.3]",
        "reference={kind: constant, value: [0.5, -0.3]}",
        "controller={kind: pd, model: {kind: mujoco}}",
        f"faults=[{{joint: joint1, sensor: position, kind: bias, value: {b}}}]"])
    r = simulate(sc)
    model = nominal_model(sc.controller.model, sc.nominal_mjcf)
    kp = np.asarray(sc.controller.kp)
    shift = np.array([b, 0.0])

    def gravity(q: np.ndarray) -> np.ndarray:
        rest = np.zeros(2)
        assert not model.passive(q, rest).any()  # no spring: at rest the bias is G
        return model.bias(q, rest)

    def residual(q: np.ndarray) -> np.ndarray:
        seen = q + shift
        return model.mass_matrix(seen) @ (kp * (q_d - seen)) - (gravity(q) - gravity(seen))

    rest = fsolve(residual, q_d - shift, xtol=1e-13)
    assert np.abs(residual(rest)).max() < 1e-9
    np.testing.assert_allclose(r.q[-1], rest, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(r.q_measured[-1], r.q[-1] + shift)
    assert np.abs(r.q[-1] - (q_d - shift)).max() > 1e-4  # gravity moves it off q_d − b


@pytest.mark.parametrize("model", ["{kind: mujoco, gravity: off}", "{gravity: off}"])
def test_without_gravity_a_position_bias_moves_the_true_joint_by_minus_b(model: str) -> None:
    """With the plant's gravity off (and the nominal model's), the PD drives the measured
    error to zero, so the true joint rests at q1 = q_d − b."""
    q_d, b = np.array([0.5, -0.3]), 0.05
    sc = load_scenario(CGF, [
        "duration=4.0", "metrics.steady_state_from=1.0", "initial.q=[0.5, -0.3]",
        "plant.gravity=off", "reference={kind: constant, value: [0.5, -0.3]}",
        f"controller={{kind: pd, model: {model}}}",
        f"faults=[{{joint: joint1, sensor: position, kind: bias, value: {b}}}]"])
    r = simulate(sc)
    np.testing.assert_allclose(r.q[-1], q_d - [b, 0.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(q_d - r.q_measured[-1], 0.0, rtol=0, atol=1e-9)
    assert r.metrics["joint1"]["measured_max_steady_error"] < 1e-6
    assert abs(r.metrics["joint1"]["max_steady_error"] - b) < 1e-6  # the true error is b


def sensed() -> Scenario:
    """A position bias on joint 1 from 0.1 s and a velocity noise on joint 2."""
    return load_scenario(CGF, [*SHORT, *PD_LAW, f"faults=[{SENSOR['bias']}, "
                               "{joint: joint2, sensor: velocity, kind: noise, std: 0.1}]"])


def _logged(sc: Scenario, tmp_path, ros2: bool) -> tuple[RunResult, Path, Path]:
    """A run of ``sc`` with its MCAP log (written in chunks of 77 samples, so that the
    channels cross chunk boundaries) and its Rerun recording."""
    mcap = McapRecorder(tmp_path / "mcap", ros2=ros2, flush_every=77)
    rrd = tmp_path / "run.rrd"
    r = simulate(sc, recorders=[mcap, RerunRecorder(rrd_path=rrd)])
    assert mcap.path is not None
    return r, mcap.path, rrd


@pytest.mark.parametrize("ros2", [False, True], ids=["protobuf", "ros2"])
def test_a_sensor_faulted_log_carries_the_measured_state_on_its_own_channel(
        tmp_path, ros2: bool) -> None:
    r, path, rrd = _logged(sensed(), tmp_path, ros2)
    assert not np.array_equal(r.q_measured, r.q) and not np.array_equal(r.qdot_measured, r.qdot)
    loaded = load_log(path)
    assert loaded.equal_arrays(r)  # q_measured, qdot_measured included, bit for bit
    np.testing.assert_array_equal(loaded.q, r.q)  # /joint_states stays the true state
    summary = log_summary(path)
    assert summary["channels"][JOINT_STATES_MEASURED] == len(r) == summary["sample_count"]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2DecoderFactory()])
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        schemas = reader.get_summary().schemas
        states = [m for _, _, _, m in reader.iter_decoded_messages([JOINT_STATES_MEASURED])]
    measured, true = channels[JOINT_STATES_MEASURED], channels["/joint_states"]
    assert measured.schema_id == true.schema_id  # the same sensor_msgs/msg/JointState
    assert schemas[measured.schema_id].name == "sensor_msgs/msg/JointState"
    np.testing.assert_array_equal([m.position for m in states], r.q_measured)
    np.testing.assert_array_equal([m.velocity for m in states], r.qdot_measured)
    assert all(list(m.name) == ["joint1", "joint2"] and len(m.effort) == 0 for m in states)
    faults = json.loads(channels["/fault"].metadata["faults"])
    assert faults == ["0: position bias joint1 [0.1, ∞) s", "1: velocity noise joint2 [0, ∞) s"]
    # A conversion to the other flavour carries it too.
    converted = convert_log(path, tmp_path / "converted.mcap", ros2=not ros2)
    assert load_log(converted).equal_arrays(r)
    assert JOINT_STATES_MEASURED in log_summary(converted)["channels"]

    # Rerun: the measured angle beside the true one, and a window lane per sensor entry.
    recording = Rrd(rrd)
    for j, joint in enumerate(("joint1", "joint2")):
        _, q_hat = recording.column(f"/plots/angle/{joint}/q_measured", "Scalars:scalars")
        np.testing.assert_array_equal(q_hat, r.q_measured[:, j])
        _, q = recording.column(f"/plots/angle/{joint}/q", "Scalars:scalars")
        np.testing.assert_array_equal(q, r.q[:, j])
    assert "SeriesLines:widths" in recording.static["/plots/angle/joint1/q_measured"]
    assert "| measured_rmse | rad |" in recording.text("/run/metrics")
    for i in range(2):
        _, lane = recording.column(f"/plots/fault/active/{i}", "Scalars:scalars")
        np.testing.assert_array_equal(lane, i + FAULT_LANE_STEP * r.fault_active[:, i])
    assert r.fault_active[:, 0].any() and not r.fault_active[:, 0].all()  # the bias's window


def test_a_replay_of_a_sensor_faulted_log_plots_the_measured_angle(tmp_path) -> None:
    r, path, _ = _logged(sensed(), tmp_path, ros2=False)
    replay(path, rrd_path=tmp_path / "replay.rrd")
    _, q_hat = Rrd(tmp_path / "replay.rrd").column("/plots/angle/joint1/q_measured",
                                                   "Scalars:scalars")
    np.testing.assert_array_equal(q_hat, r.q_measured[:, 0])


def test_a_cut_sensor_faulted_log_recovers_with_its_measured_state(tmp_path) -> None:
    r, path, _ = _logged(sensed(), tmp_path, ros2=False)
    info, _ = run_info(path)
    assert info.measured
    rec = McapRecorder(tmp_path / "again", flush_every=40)
    rec.start(info)
    assert rec.path is not None
    part = rec.path.with_name(rec.path.name + ".part")
    for start in range(0, 200, 40):
        rec.write(r.window(start, start + 40))
    crashed = tmp_path / "crashed.mcap.part"  # what a SIGKILL leaves, cut inside a chunk
    crashed.write_bytes(part.read_bytes()[: int(0.8 * part.stat().st_size)])
    rec.abort()
    recovered = recover(crashed)
    summary = log_summary(recovered)
    assert 0 < summary["sample_count"] < 200
    assert summary["channels"][JOINT_STATES_MEASURED] == summary["sample_count"]
    assert load_log(recovered).equal_arrays(r.window(0, summary["sample_count"]))


@pytest.mark.parametrize("ros2", [False, True], ids=["protobuf", "ros2"])
def test_a_log_without_sensor_faults_has_no_measured_channel(tmp_path, ros2: bool) -> None:
    sc = load_scenario(CGF, [*SHORT, *PD_LAW, "faults=[{joint: joint1, kind: gain, value: 0.4}]"])
    r, path, rrd = _logged(sc, tmp_path, ros2)
    assert JOINT_STATES_MEASURED not in log_summary(path)["channels"]
    loaded = load_log(path)
    assert loaded.equal_arrays(r) and loaded.q_measured is loaded.q
    assert not any("q_measured" in p for p in Rrd(rrd).rows)

