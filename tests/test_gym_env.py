"""The Gymnasium environment: Gymnasium's checker, spaces, and episodes that are `simulate`'s
runs fed their torques, bit for bit, on any arm."""

from __future__ import annotations

import re
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fsmc_mj import RunResult, UserError, load_scenario, simulate
from fsmc_mj.core.scenario import Scenario
from fsmc_mj.env import OBSERVATION_KEYS, make_gym_env
from tests.conftest import ROOT, SCENARIOS

CGF = SCENARIOS / "paper" / "cgf_60.yaml"
CHAIN = ROOT / "tests" / "scenarios" / "three_link.yaml"
SHORT = ["duration=0.3", "metrics.steady_state_from=0.1"]
#: A gain, a stuck actuator and a seeded noise fault under a disturbance, per arm.
FAULTY = {
    "two_link": (CGF, [
        *SHORT, "seed=7", "disturbance={kind: sinusoid, amplitude: [3.0, 1.0]}",
        "faults=[{joint: joint1, kind: gain, value: 0.4, start: 0.05}, "
        "{joint: joint2, kind: stuck, start: 0.1}, {joint: joint1, kind: noise, std: 5.0}]"]),
    "three_link": (CHAIN, [
        *SHORT, "seed=7", "disturbance={kind: noise, std: [1.0, 1.0, 0.5]}",
        "faults=[{joint: joint3, kind: gain, value: 0.5, start: 0.05}, "
        "{joint: joint1, kind: stuck, start: 0.2}, {joint: joint2, kind: noise, std: 2.0}]"]),
    "jaco": ("jaco/healthy", [
        *SHORT, "seed=7", "disturbance={kind: sinusoid, amplitude: [1.0, 1.0, 1.0, 0.2, 0.2, "
        "0.2]}",
        "faults=[{joint: joint_2, kind: gain, value: 0.5, start: 0.05}, "
        "{joint: joint_5, kind: stuck, start: 0.1}, {joint: joint_3, kind: noise, std: 2.0}]"]),
}
#: What `check_env` warns about on every arm (docs/env.md lists them).
CHECKER_WARNS = {
    "A Box observation space minimum value is -infinity. This is probably too low.",
    "A Box observation space maximum value is infinity. This is probably too high.",
    "For Box action spaces, we recommend using a symmetric and normalized space",
    "Not able to test alternative render modes due to the environment not having a spec.",
}
#: ... and on an arm without a torque limit.
UNBOUNDED_WARNS = {
    "A Box action space minimum value is -infinity. This is probably too low.",
    "A Box action space maximum value is infinity. This is probably too high.",
}


def faulty(arm: str, *more: str) -> Scenario:
    source, overrides = FAULTY[arm]
    return load_scenario(source, [*overrides, *more])


def fed(env: gymnasium.Env, result: RunResult, seed: int | None = None
        ) -> tuple[RunResult, list[tuple[bool, bool, dict]]]:
    """The episode fed ``result``'s commanded torques, as the arrays it shows (the
    observation before each action, the applied torques), and each step's end flags and
    info."""
    obs, info = env.reset(seed=seed)
    assert info == {"status": "ok", "status_reason": "", "status_time": None}
    rows, ends = [], []
    for tau in result.tau_cmd:
        before = obs
        obs, _, terminated, truncated, info = env.step(tau)
        rows.append((before, info["tau_applied"]))
        ends.append((terminated, truncated, info))
    column = {key: np.array([o[key] for o, _ in rows]) for key in OBSERVATION_KEYS}
    unseen = np.zeros(column["q"].shape)  # what the environment does not show
    seen = RunResult(
        t=column["t"][:, 0], q=column["q"], qdot=column["qdot"], q_ref=column["q_d"],
        qdot_ref=column["qdot_d"], qddot_ref=column["qddot_d"],
        e=column["q_d"] - column["q"], edot=column["qdot_d"] - column["qdot"],
        tau_cmd=result.tau_cmd, tau_applied=np.array([f for _, f in rows]),
        s=unseen, disturbance=unseen, fault_gain=unseen, fault_offset=unseen)
    return seen, ends


SEEN = ("t", "q", "qdot", "q_ref", "qdot_ref", "qddot_ref", "tau_applied")


def assert_same_run(seen: RunResult, alone: RunResult) -> None:
    for name in SEEN:
        assert np.array_equal(getattr(seen, name), getattr(alone, name)), name


@pytest.mark.parametrize("arm", FAULTY)
def test_gymnasium_s_checker_passes_with_the_documented_warnings(arm: str) -> None:
    env = make_gym_env(faulty(arm))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    said = {re.sub(r"\x1b\[[0-9;]*m", "", str(w.message)).removeprefix("WARN: ")
            for w in caught}
    expected = CHECKER_WARNS | (set() if arm == "jaco" else UNBOUNDED_WARNS)
    assert {next((e for e in expected if s.startswith(e)), s) for s in said} == expected


@pytest.mark.parametrize("arm", FAULTY)
def test_an_episode_fed_simulate_s_torques_is_its_run_bit_for_bit(arm: str) -> None:
    sc = faulty(arm)
    alone = simulate(sc)
    assert alone.status == "ok" and len(alone) == sc.n_samples
    # The faults act: a gain below 1, a stuck torque held, the noise drawn from seed 7.
    assert (alone.fault_gain < 1.0).any() and (alone.tau_applied != alone.tau_cmd).all(axis=0).any()
    seen, ends = fed(make_gym_env(sc), alone)
    assert_same_run(seen, alone)
    assert [(terminated, truncated) for terminated, truncated, _ in ends] == (
        [(False, False)] * (sc.n_samples - 1) + [(False, True)])


def test_the_spaces_are_the_dm_env_specs() -> None:
    two = make_gym_env(faulty("two_link"))
    assert tuple(two.observation_space) == OBSERVATION_KEYS
    assert {k: (s.shape, s.dtype) for k, s in two.observation_space.items()} == {
        **{k: ((2,), np.float64) for k in OBSERVATION_KEYS}, "t": ((1,), np.float64)}
    assert two.observation_space["t"].high[0] == pytest.approx(0.3)
    assert np.isinf(two.observation_space["q"].low).all()
    assert two.action_space.shape == (2,) and two.action_space.dtype == np.float64
    assert np.isinf(two.action_space.high).all() and np.isinf(two.action_space.low).all()
    limited = make_gym_env(faulty("two_link", "plant.torque_limit=[30.0, 20.0]")).action_space
    assert np.array_equal(limited.low, [-30.0, -20.0]) and np.array_equal(limited.high,
                                                                          [30.0, 20.0])
    jaco = make_gym_env(faulty("jaco")).action_space
    assert np.array_equal(jaco.high, [30.5, 30.5, 30.5, 6.8, 6.8, 6.8])
    assert np.array_equal(jaco.low, -jaco.high)
    assert make_gym_env(faulty("three_link")).observation_space["qdot"].shape == (3,)


def test_reset_seed_is_the_scenario_s_seed_from_then_on() -> None:
    sc = faulty("two_link", "seed=0")
    by_seed = {seed: simulate(faulty("two_link", f"seed={seed}")) for seed in (0, 7)}
    # Another seed draws other noise; simulate's run of each seed is the env's.
    assert not np.array_equal(by_seed[0].tau_applied, by_seed[7].tau_applied)
    env = make_gym_env(sc)
    assert_same_run(fed(env, by_seed[0])[0], by_seed[0])  # the scenario's own seed
    assert_same_run(fed(env, by_seed[7], seed=7)[0], by_seed[7])
    assert env.scenario.seed == 7 and sc.seed == 0
    assert_same_run(fed(env, by_seed[7])[0], by_seed[7])  # the seed stays
    assert_same_run(fed(env, by_seed[0], seed=0)[0], by_seed[0])
    assert env.np_random_seed == 0  # Gymnasium's own generator is seeded too


def test_a_diverging_episode_terminates_where_simulate_s_run_ends() -> None:
    # A tenfold gain on joint 1 under a low speed limit (tests/test_period.py).
    sc = load_scenario(CGF, [*SHORT, "divergence.max_velocity=3.0",
                             "faults=[{joint: joint1, kind: gain, value: 10.0, start: 0.05}]"])
    alone = simulate(sc)
    assert alone.status == "diverged" and len(alone) < sc.n_samples
    env = make_gym_env(sc)
    seen, ends = fed(env, alone)
    assert_same_run(seen, alone)
    assert [(terminated, truncated) for terminated, truncated, _ in ends] == (
        [(False, False)] * (len(alone) - 1) + [(True, False)])
    info = ends[-1][2]
    assert (info["status"], info["status_time"], info["status_reason"]) == (
        alone.status, alone.status_time, alone.status_reason) == (
        "diverged", alone.status_time, "joint speed above 3 rad/s")
    # The last observation and reward are the arm's state as the step left it.
    physics = env.dm_environment.physics
    last = env.dm_environment.task.get_observation(physics)
    np.testing.assert_array_equal(last["q"], physics.data.qpos)
    assert np.abs(last["qdot"]).max() > 3.0  # the speed that ended it
    with pytest.raises(gymnasium.error.ResetNeeded, match="call reset"):
        env.step(alone.tau_cmd[-1])
    assert env.reset()[1]["status"] == "ok"  # a new episode heals


def test_the_step_that_diverges_shows_the_state_it_reached() -> None:
    sc = load_scenario(CGF, [*SHORT, "divergence.max_velocity=3.0"])
    env = make_gym_env(sc)
    env.reset()
    obs, reward, terminated, _, _ = env.step(np.array([0.0, 1e5]))
    assert terminated
    state = env.dm_environment.physics.data
    np.testing.assert_array_equal(obs["q"], state.qpos)
    np.testing.assert_array_equal(obs["qdot"], state.qvel)
    assert abs(obs["qdot"][1]) > 3.0
    assert reward == -float(np.sum((obs["q_d"] - obs["q"]) ** 2))


def test_a_scenario_by_name_path_or_mapping_makes_the_same_environment() -> None:
    by_name = make_gym_env("paper/cgf_60")
    by_path = make_gym_env(CGF)
    # The shipped name may resolve to the installed copy of the file: the same values.
    assert by_name.scenario.model_dump() == by_path.scenario.model_dump() == load_scenario(
        CGF).model_dump()
    assert make_gym_env({"name": "m", "duration": 0.01}).scenario.duration == 0.01
    with pytest.raises(UserError, match="no-such-scenario"):
        make_gym_env("no-such-scenario")


@pytest.mark.parametrize(("duration", "period", "steps"),
                         [(0.0105, 0.001, 10), (0.3, 0.003, 100)])
def test_episodes_are_truncated_after_simulate_s_samples(duration: float, period: float,
                                                         steps: int) -> None:
    sc = load_scenario(CGF, [f"duration={duration}", f"control_period={period}",
                             "metrics.steady_state_from=0.0"])
    assert len(simulate(sc)) == sc.n_samples == steps
    env = make_gym_env(sc)
    for _ in range(2):
        env.reset()
        ends = [env.step(np.zeros(2))[2:4] for _ in range(steps)]
        assert ends == [(False, False)] * (steps - 1) + [(False, True)]
        with pytest.raises(gymnasium.error.ResetNeeded):
            env.step(np.zeros(2))


def test_a_nan_torque_terminates_the_episode_as_it_ends_simulate_s_run() -> None:
    env = make_gym_env(faulty("two_link"))
    env.reset()
    _, _, terminated, truncated, info = env.step(np.array([np.nan, 0.0]))
    assert (terminated, truncated, info["status"]) == (True, False, "diverged")
    assert info["status_reason"] == "controller torque [nan  0.]"


def test_bad_calls_are_one_clear_error() -> None:
    env = make_gym_env(faulty("two_link"))
    with pytest.raises(gymnasium.error.ResetNeeded, match="call reset"):
        env.step(np.zeros(2))
    env.reset()
    with pytest.raises(ValueError, match=r"action must be 2 joint torques, shape \(2,\), "
                                         r"got \(3,\)"):
        env.step(np.zeros(3))
    # The refused action took no step.
    assert env.step(np.zeros(2))[0]["t"][0] == env.scenario.period
    with pytest.raises(ValueError, match=r"reset: options: this environment takes none, "
                                         r"got \['x'\]"):
        env.reset(options={"x": 1})
    with pytest.raises(gymnasium.error.Error, match="Seed must be greater or equal to zero"):
        env.reset(seed=-1)
    with pytest.raises(gymnasium.error.Error, match="seed must be a non-negative int, got True"):
        env.reset(seed=True)
    assert env.scenario.seed == 7
