"""The dm_env environment: specs, and episodes identical to `simulate`'s runs."""

from __future__ import annotations

import dm_env
import numpy as np
import pytest
from dm_env import specs

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.controllers import make_controller
from fsmc_mj.env import OBSERVATION_KEYS, make_env, policy_from
from tests.conftest import base_scenario

FAULTS = [
    {"joint": "joint1", "kind": "gain", "value": 0.4, "start": 0.3},
    {"joint": "joint2", "kind": "offset", "value": 20.0, "start": 0.1, "end": 0.6},
]


def scenario(**changes):
    doc = dict(duration=1.0, control_period=0.002, controller={"kind": "fsmc"}, faults=FAULTS,
               disturbance={"kind": "sinusoid", "amplitude": [3.0, 1.0]})
    doc.update(changes)
    return load_scenario(base_scenario(**doc))


def episode(env, policy):
    """Observations before each action, the applied torques, and the last time step."""
    step = env.reset()
    observations, applied, rewards = [], [], []
    while not step.last():
        observations.append(step.observation)
        step = env.step(policy(step))
        applied.append(env.physics.applied_torque())
        rewards.append(step.reward)
    return observations, np.array(applied), np.array(rewards), step


def test_specs():
    env = make_env(scenario())
    action = env.action_spec()
    assert type(action) is specs.Array and action.shape == (2,) and action.dtype == np.float64
    obs_spec = env.observation_spec()
    assert tuple(obs_spec) == OBSERVATION_KEYS
    assert {k: s.shape for k, s in obs_spec.items()} == {
        "q": (2,), "qdot": (2,), "q_d": (2,), "qdot_d": (2,), "qddot_d": (2,), "t": (1,)}
    first = env.reset()
    for key, spec in obs_spec.items():
        spec.validate(first.observation[key])
    limited = make_env(scenario(plant={"torque_limit": [30.0, 20.0]})).action_spec()
    assert isinstance(limited, specs.BoundedArray)
    np.testing.assert_array_equal(limited.minimum, [-30.0, -20.0])
    np.testing.assert_array_equal(limited.maximum, [30.0, 20.0])
    assert env.control_timestep() == pytest.approx(0.002)


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_fsmc_episode_is_the_simulate_run(integrator):
    # Same loop order as simulate (faults, disturbance, ctrl, substeps), same sample
    # times k·T: the trajectories are bit-identical, not just close.
    sc = scenario(integrator=integrator)
    result = simulate(sc)
    observations, applied, rewards, last = episode(
        make_env(sc), policy_from(make_controller(sc.controller, sc.period)))
    assert len(observations) == len(result.t) == sc.n_samples
    for key, column in (("t", "t"), ("q", "q"), ("qdot", "qdot"), ("q_d", "q_ref"),
                        ("qdot_d", "qdot_ref"), ("qddot_d", "qddot_ref")):
        got = np.array([obs[key] for obs in observations]).reshape(getattr(result, column).shape)
        np.testing.assert_array_equal(got, getattr(result, column), err_msg=key)
    # The fault layer acts on the env's action exactly as on simulate's torque.
    np.testing.assert_array_equal(applied, result.tau_applied)
    np.testing.assert_array_equal(applied, result.fault_gain * result.tau_cmd
                                  + result.fault_offset)
    assert (result.fault_gain[:, 0] == 0.4).any() and (result.fault_offset[:, 1] == 20.0).any()
    np.testing.assert_allclose(rewards[:-1], -(result.e[1:] ** 2).sum(axis=1), rtol=1e-14)
    assert last.observation["t"][0] == pytest.approx(sc.duration, abs=1e-12)


@pytest.mark.parametrize(("duration", "period", "steps"),
                         [(1.0, 0.002, 500), (0.0105, 0.001, 10), (0.3, 0.003, 100)])
def test_episodes_end_at_the_duration(duration, period, steps):
    sc = scenario(duration=duration, control_period=period, faults=[])
    env = make_env(sc)
    policy = policy_from(make_controller(sc.controller, sc.period))
    for _ in range(2):
        observations, _, _, last = episode(env, policy)
        assert len(observations) == steps == sc.n_samples
        assert last.step_type == dm_env.StepType.LAST and last.discount == 1.0


# Faults still active at the end: they must not leak into the next episode.
LATE_FAULTS = {
    "mixed": [{"joint": "joint1", "kind": "mixed", "gain": 0.5, "offset": 10.0, "start": 0.5}],
    "state-triggered, latched": [
        {"joint": "joint1", "kind": "gain", "value": 0.3, "when": "abs(e1) > 0.01",
         "latch": True},
        {"joint": "joint2", "kind": "offset", "value": 5.0, "when": "qdot2 > 0.5"},
    ],
    "saturation, noise, stuck": [
        {"joint": "joint1", "kind": "saturation", "limit": 5.0, "start": 0.5},
        {"joint": "joint1", "kind": "noise", "std": 2.0, "start": 0.2},
        {"joint": "joint2", "kind": "stuck", "start": 0.7},
    ],
}


@pytest.mark.parametrize("faults", LATE_FAULTS.values(), ids=LATE_FAULTS.keys())
@pytest.mark.parametrize("disturbance", [{"kind": "sinusoid", "amplitude": [3.0, 1.0]},
                                         {"kind": "noise", "std": [5.0, 2.0]}],
                         ids=["sinusoid", "noise"])
def test_episodes_repeat_exactly_and_are_the_simulate_run(faults, disturbance):
    sc = scenario(faults=faults, disturbance=disturbance)
    env = make_env(sc)
    policy = policy_from(make_controller(sc.controller, sc.period))
    first, second = episode(env, policy), episode(env, policy)
    np.testing.assert_array_equal(first[1], second[1])
    np.testing.assert_array_equal([o["q"] for o in first[0]], [o["q"] for o in second[0]])
    np.testing.assert_array_equal(first[1], simulate(sc).tau_applied)


def test_divergence_ends_the_episode_with_discount_zero():
    env = make_env(scenario(divergence={"max_velocity": 5.0}, faults=[]))
    env.reset()
    step = env.step(np.array([1e4, 0.0]))
    while not step.last():
        step = env.step(np.array([1e4, 0.0]))
    assert step.discount == 0.0 and step.observation["t"][0] < 1.0


def test_action_must_be_two_torques():
    env = make_env(scenario())
    env.reset()
    with pytest.raises(ValueError, match="action must be 2 joint torques"):
        env.step(1.0)
