"""A scenario as a `dm_env.Environment`, for RL agents, the dm_control viewer and own loops.

Layered as dm_control's suite (``suite/reacher.py``): `Physics` adds the arm's
read-outs to ``dm_control.mujoco.Physics``, `TrackingTask` (a ``suite.base.Task``)
turns a scenario into observations, reward and termination, and `make_env` joins
them in a ``dm_control.rl.control.Environment``. One agent step is one control
period of `fsmc_mj.core.period.Lockstep`, the one `fsmc_mj.simulate` runs: the action
takes the controller's place, the scenario's fault layer and disturbance act on it,
MuJoCo takes ``scenario.substeps`` physics steps, and a step that diverges ends the
episode where `simulate` ends the run (`fsmc_mj.core.period.divergence`). `policy_from` makes any
`fsmc_mj.core.controllers.Controller` a policy. `make_gym_env` shows the same environment
through Gymnasium's API (`GymEnv`). See docs/env.md.
"""

from __future__ import annotations

import collections
import contextlib
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import dm_env
import gymnasium
import numpy as np
from dm_env import specs
from gymnasium import spaces

from fsmc_mj.core.controllers import Controller
from fsmc_mj.core.diagnosed import with_diagnosis
from fsmc_mj.core.faults import MODEL_FIELDS
from fsmc_mj.core.period import Lockstep, OneRun, stepping
from fsmc_mj.core.plant import build_model
from fsmc_mj.core.references import ReferenceSample
from fsmc_mj.core.scenario import Scenario, load_scenario
from fsmc_mj.core.sim import check_controller

with warnings.catch_warnings():
    # dm_control probes for a display when imported; a headless run needs none.
    warnings.filterwarnings("ignore", module="glfw")
    from dm_control import mujoco as dm_mujoco
    from dm_control.rl import control
    from dm_control.suite import base

#: Observation keys, in order; each value is a float64 array of shape (n,) for the plant's n
#: joints, t of (1,).
OBSERVATION_KEYS = ("q", "qdot", "q_d", "qdot_d", "qddot_d", "t")


class Physics(dm_mujoco.Physics):
    """The arm's MuJoCo physics with its read-outs."""

    def joint_angles(self) -> np.ndarray:
        """q, rad (from the horizontal, up positive)."""
        return self.data.qpos.copy()

    def joint_velocities(self) -> np.ndarray:
        """q̇, rad/s."""
        return self.data.qvel.copy()

    def applied_torque(self) -> np.ndarray:
        """Joint torque the actuators applied in the last physics step (after faults), N·m."""
        return self.data.qfrc_actuator.copy()

    @contextlib.contextmanager
    def check_invalid_state(self) -> Iterator[None]:
        """Steps run in `fsmc_mj.core.period.stepping`: MuJoCo's warnings end the episode
        (`TrackingTask.get_termination`) instead of raising dm_control's ``PhysicsError``
        from `env.step`, and MuJoCo neither prints them nor writes ``MUJOCO_LOG.TXT``."""
        with stepping():
            yield


class TrackingTask(base.Task):
    """Track the scenario's reference under its faults and disturbance.

    Sample times are the control instants :math:`t_k = k T` with
    :math:`k = \\mathrm{round}(t_{physics} / T)`: physics time accumulates the
    rounding of one addition per physics step, :math:`kT` is what `simulate` uses.
    Reward, at the end of each control period:

    .. math::

        r_k = -\\lVert q_d(t_k) - q(t_k) \\rVert^2

    The episode ends (discount 1) after the scenario's ``n_samples`` control
    periods, as `simulate`, or (discount 0) when the step diverged as `simulate`'s run
    would (`fsmc_mj.core.period.divergence`: a MuJoCo warning, a non-finite state, a joint
    faster than ``divergence.max_velocity``); `status` and `status_reason` then say
    so, as a `RunResult`'s do.

    Parameters
    ----------
    scenario : Scenario
        From `fsmc_mj.load_scenario`.
    random : int or numpy.random.RandomState, optional
        As for every dm_control task; the initial state comes from the scenario,
        so nothing here is random.
    """

    def __init__(self, scenario: Scenario, random: int | np.random.RandomState | None = None
                 ) -> None:
        super().__init__(random=random)
        self.scenario = scenario
        self._healthy: tuple[np.ndarray, ...] | None = None
        self._lockstep: Lockstep | None = None
        self._k = 0
        self._acting = False
        #: ``"diverged"`` once a step of this episode diverged, else ``"ok"``.
        self.status = "ok"
        #: Why the episode diverged (as `RunResult.status_reason`), else empty.
        self.status_reason = ""
        #: When it diverged (as `RunResult.status_time`), else None.
        self.status_time: float | None = None

    def sample_time(self, physics: Physics) -> float:
        """The control instant t_k of the current sample, s."""
        return self._k * self.scenario.period

    def initialize_episode(self, physics: Physics) -> None:
        """Put the arm in the scenario's initial state and heal the actuators and joints."""
        model = physics.model.ptr
        # ActuatorFaults remembers the actuators and joints it finds as the healthy ones:
        # give each episode's layer them as built, not as the last episode left them.
        if self._healthy is None:
            self._healthy = tuple(getattr(model, name).copy() for name in MODEL_FIELDS)
        else:
            for name, healthy in zip(MODEL_FIELDS, self._healthy, strict=True):
                getattr(model, name)[:] = healthy
        # A fresh lockstep each episode: the fault layer, a noise disturbance's stream
        # and the state restart as in `simulate`. dm_control steps the physics.
        self._lockstep = Lockstep([self.scenario], [model], OneRun(model, physics.data.ptr),
                                  keep=False)
        self._lockstep.start()
        self._k, self._acting = 0, False
        self.status, self.status_reason, self.status_time = "ok", "", None
        super().initialize_episode(physics)  # calls after_step: samples t_0

    def before_step(self, action: np.ndarray, physics: Physics) -> None:
        """Begin the control period: the action through the fault layer into the
        actuators, and the disturbance (`fsmc_mj.core.period.Lockstep.actuate`)."""
        action = np.asarray(action, dtype=float)
        joints = physics.model.nu
        if action.shape != (joints,):
            raise ValueError(f"action must be {joints} joint torques, shape ({joints},), "
                             f"got {action.shape}")
        # `actuate` writes ctrl = u / (gear · gain); dm_control's own before_step, not
        # called, would write u itself.
        self._lockstep.actuate(self._k, action[None], np.zeros((1, joints)))
        self._acting = True

    def after_step(self, physics: Physics) -> None:
        """End the period that `before_step` began (`fsmc_mj.core.period.Lockstep.settle`:
        a divergence ends the episode), then sample the next control instant."""
        lockstep = self._lockstep
        if self._acting:
            lockstep.settle(self._k)
            self._k += 1
            lockstep.recycle(self._k)  # only the current sample is needed here
            self._acting = False
            self.status, self.status_reason, self.status_time = (
                lockstep.status[0], lockstep.status_reason[0], lockstep.status_time[0])
        lockstep.measure(self._k)
        super().after_step(physics)

    def _measured(self, physics: Physics) -> tuple[float, np.ndarray, np.ndarray,
                                                   ReferenceSample]:
        """(t_k, q, q̇, reference) of the current sample: the arm's state as the step
        left it, also after a divergence (where `Lockstep.measure` gives a run that
        ended zeros, for the controllers)."""
        t, q, qdot, ref = self._lockstep.measured
        if self.status != "ok":
            return t, physics.joint_angles(), physics.joint_velocities(), ref
        return t, q[0], qdot[0], ref

    def get_observation(self, physics: Physics) -> collections.OrderedDict[str, np.ndarray]:
        """q, q̇ as the sensors measure them (`fsmc_mj.core.sensing`) and the reference q_d,
        q̇_d, q̈_d at t_k, and t_k itself."""
        t, q, qdot, ref = self._measured(physics)
        return collections.OrderedDict(
            q=q, qdot=qdot, q_d=ref.q.copy(), qdot_d=ref.qdot.copy(),
            qddot_d=ref.qddot.copy(), t=np.array([t]),
        )

    def get_reward(self, physics: Physics) -> float:
        """−‖q_d − q‖² at t_k, of the true q (the observation shows the measured one)."""
        e = self._lockstep.measured[3].q - physics.joint_angles()
        return -float(e @ e)

    def get_termination(self, physics: Physics) -> float | None:
        """0 on divergence, 1 after the scenario's last control period, else None."""
        if self.status != "ok":
            return 0.0
        if self._k >= self.scenario.n_samples:
            return 1.0
        return None

    def action_spec(self, physics: Physics) -> specs.Array:
        """Commanded joint torques, N·m: bounded by ``plant.torque_limit`` when set."""
        shape, limit = (physics.model.nu,), self.scenario.plant.torque_limit
        if limit is None:
            return specs.Array(shape, np.float64, name="tau")
        bound = np.asarray(limit, dtype=float)
        return specs.BoundedArray(shape, np.float64, -bound, bound, name="tau")

    def observation_spec(self, physics: Physics) -> collections.OrderedDict[str, specs.Array]:
        """Float64 arrays: (n,) per joint quantity, (1,) for t."""
        joints = (physics.model.nu,)
        return collections.OrderedDict(
            (key, specs.Array((1,) if key == "t" else joints, np.float64, name=key))
            for key in OBSERVATION_KEYS
        )


def make_env(scenario: Scenario | str | Path | Mapping[str, Any]) -> control.Environment:
    """The scenario as a dm_env environment.

    Parameters
    ----------
    scenario : Scenario, path, name or mapping
        From `fsmc_mj.load_scenario`, or what it reads; its plant
        (`fsmc_mj.build_model`), faults, disturbance, reference, initial state, control
        period and duration are used.

    Returns
    -------
    dm_control.rl.control.Environment
        Observations: an OrderedDict with `OBSERVATION_KEYS`; action: the commanded
        torques (n,); one step per control period; episodes of ``duration`` seconds.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    physics = Physics.from_model(dm_mujoco.wrapper.MjModel(build_model(scenario)))
    # TrackingTask ends the episode after exactly n_samples steps: a time_limit would
    # round duration / period up (its float division can land just above), and would
    # end the last step before get_termination sees a divergence in it. A step is the
    # substeps' mj_step and nothing more, as in `simulate`: legacy_step's extra mj_step1
    # checks the state again, and a second warning's reset would erase the first's count.
    return control.Environment(physics, TrackingTask(scenario), n_sub_steps=scenario.substeps,
                               legacy_step=False)


def policy_from(controller: Controller, scenario: Scenario | None = None
                ) -> Callable[[dm_env.TimeStep], np.ndarray]:
    """A dm_env policy (time step → action) calling ``controller`` once per step.

    The controller is reset on the first step of each episode and sees the
    observation's t, q, q̇ and reference, as in `fsmc_mj.simulate`. With a ``scenario``
    that has ``diagnosis:``, the controller is wrapped as `fsmc_mj.simulate` wraps it
    (`fsmc_mj.core.diagnosed.Diagnosed`: the actions are its commands, active FTC
    included).

    Raises
    ------
    UserError
        If ``scenario`` (the env's) is given and the controller was built for another
        control period (`fsmc_mj.core.sim.check_controller`).
    """
    if scenario is not None:
        check_controller(scenario, controller)
        controller = with_diagnosis(controller, scenario.diagnosis)

    def policy(time_step: dm_env.TimeStep) -> np.ndarray:
        if time_step.first():
            controller.reset()
        obs = time_step.observation
        ref = ReferenceSample(obs["q_d"], obs["qdot_d"], obs["qddot_d"])
        return controller.compute(float(obs["t"][0]), obs["q"], obs["qdot"], ref).tau

    return policy


class GymEnv(gymnasium.Env[dict[str, np.ndarray], np.ndarray]):
    """The `make_env` environment of a scenario through Gymnasium's API.

    One simulation: every `step` is one ``step`` of the wrapped dm_env environment
    (`dm_environment`), so both give the same episodes. ``terminated`` is the task's
    divergence (discount 0), ``truncated`` the end of the scenario's ``n_samples``
    control periods (discount 1).

    Parameters
    ----------
    scenario : Scenario, path, name or mapping
        From `fsmc_mj.load_scenario`, or what it reads; its seed is the episodes' until
        `reset` is given another.

    Attributes
    ----------
    dm_environment : dm_control.rl.control.Environment
        The wrapped environment (`make_env`); its ``physics`` and ``task`` are the run's.
    action_space : gymnasium.spaces.Box
        Commanded joint torques (n,), N·m, float64: ∓``plant.torque_limit`` when set,
        else unbounded.
    observation_space : gymnasium.spaces.Dict
        Float64 Boxes under `OBSERVATION_KEYS`, in their order, unbounded but ``t`` (from
        0 to the last control instant). No render modes.
    """

    def __init__(self, scenario: Scenario | str | Path | Mapping[str, Any]) -> None:
        self.dm_environment = make_env(scenario)
        scenario = self.scenario
        action = self.dm_environment.action_spec()
        if isinstance(action, specs.BoundedArray):
            low = np.broadcast_to(action.minimum, action.shape)
            high = np.broadcast_to(action.maximum, action.shape)
        else:
            low, high = -np.inf, np.inf
        self.action_space = spaces.Box(low, high, action.shape, np.float64)
        last = scenario.n_samples * scenario.period  # t_k of the last sample, as the task's
        # Pairs, not a dict: spaces.Dict would sort a dict's keys.
        self.observation_space = spaces.Dict([
            (key, spaces.Box(0.0 if key == "t" else -np.inf, last if key == "t" else np.inf,
                             spec.shape, np.float64))
            for key, spec in self.dm_environment.observation_spec().items()
        ])
        self._over = True  # no episode is going until the first reset

    @property
    def scenario(self) -> Scenario:
        """The scenario the episodes run, with the seed of the last seeded `reset`."""
        return self.dm_environment.task.scenario

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode at the scenario's initial state.

        Parameters
        ----------
        seed : int, optional
            The scenario's ``seed`` from this episode on (noise faults and disturbances
            draw from it); None keeps the current one.
        options : dict, optional
            None taken: must be None or empty.

        Returns
        -------
        observation : dict of str to ndarray
            State and reference at t = 0.
        info : dict
            ``status`` ("ok"), ``status_reason`` (""), ``status_time`` (None).

        Raises
        ------
        gymnasium.error.Error
            If ``seed`` is not a non-negative int (Gymnasium's check).
        ValueError
            If ``options`` has keys.
        """
        if options:
            raise ValueError(f"reset: options: this environment takes none, got {sorted(options)}")
        if isinstance(seed, bool):  # an int to Python, and to Gymnasium's own check
            raise gymnasium.error.Error(f"reset: seed must be a non-negative int, got {seed}")
        super().reset(seed=seed)
        if seed is not None:
            task = self.dm_environment.task
            task.scenario = task.scenario.model_copy(update={"seed": seed})
        step = self.dm_environment.reset()
        self._over = False
        return dict(step.observation), self._status()

    def step(self, action: np.ndarray
             ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One control period under the commanded torques ``action`` (see `make_env`).

        Returns
        -------
        observation : dict of str to ndarray
            State and reference at the next control instant.
        reward : float
            −‖q_d − q‖² there.
        terminated : bool
            The period diverged (``info["status"]`` is "diverged").
        truncated : bool
            It was the scenario's last and did not diverge.
        info : dict
            ``status``, ``status_reason``, ``status_time`` (as a `RunResult`'s) and
            ``tau_applied``, the torques the actuators applied (after the faults), N·m.

        Raises
        ------
        gymnasium.error.ResetNeeded
            Before the first `reset` and after an episode ended.
        ValueError
            If ``action`` is not one torque per joint (the episode goes on).
        """
        if self._over:
            raise gymnasium.error.ResetNeeded(
                "step: the episode ended or never began: call reset() first")
        step = self.dm_environment.step(action)
        info = self._status()
        info["tau_applied"] = self.dm_environment.physics.applied_torque()
        terminated = info["status"] != "ok"
        self._over = step.last()
        return (dict(step.observation), float(step.reward), terminated,
                self._over and not terminated, info)

    def close(self) -> None:
        """Close the wrapped environment."""
        self.dm_environment.close()

    def _status(self) -> dict[str, Any]:
        task = self.dm_environment.task
        return {"status": task.status, "status_reason": task.status_reason,
                "status_time": task.status_time}


def make_gym_env(scenario: Scenario | str | Path | Mapping[str, Any]) -> GymEnv:
    """The scenario as a ``gymnasium.Env``: `make_env`'s environment behind Gymnasium's
    API (`GymEnv`).

    Parameters
    ----------
    scenario : Scenario, path, name or mapping
        From `fsmc_mj.load_scenario`, or what it reads.

    Returns
    -------
    GymEnv
        Observations: a dict with `OBSERVATION_KEYS`; action: the commanded torques (n,);
        one step per control period; episodes truncated after ``duration`` seconds,
        terminated when they diverge.
    """
    return GymEnv(scenario)
