"""One control period, for one run or many in lockstep: the loop of `fsmc_mj.simulate`,
`fsmc_mj.core.batch` and the dm_env environment (`fsmc_mj.env`).

An explicit zero-order-hold loop, not ``mujoco.set_mjcb_control``: the callback is
called four times per RK4 step (it would advance the fractional memory four times)
and is process-global. Every array has a leading run axis of size R. Each control
period k, at :math:`t_k = k T`:

1. `Lockstep.measure`: the true q, q̇ of each run (``qpos``, ``qvel``), what its
   sensors read of them (`fsmc_mj.core.sensing.Sensors`: exact without sensor faults)
   and the shared reference at t_k;
2. the controllers (`Controllers`), or an agent's action, give the commanded torques u
   from the measured state, and the signals a controller reports (`Controller.signals`);
3. `Lockstep.actuate`: a run whose torque is not finite ends here (that sample is not
   kept); each run's fault layer (`fsmc_mj.core.faults.ActuatorFaults`) writes the active ρ,
   T_off into its actuators (and a mechanical fault into its joints, from the true q),
   u goes into ``ctrl`` (divided by the actuator's gear and
   gain, `ActuatorFaults.scale`: u is a joint torque), the shared disturbance ω into
   ``qfrc_applied``;
4. the physics takes ``substeps`` MuJoCo steps of the runs still going (`OneRun`: an
   ``MjData``; `ManyRuns`: a ``mujoco.batch.Batch``; the environment: dm_control);
5. `Lockstep.settle`: sample k is recorded (``qfrc_actuator`` is the applied torque),
   and `divergence` ends each run that diverged.

`drive` repeats these until every run has its samples; the sinks (recorders) get them
in blocks of `CHUNK`. A run ends early with status ``diverged`` (non-finite state or
torque, a joint speed above the limit, or any MuJoCo warning) or ``interrupted``
(Ctrl-C, or SIGTERM and SIGHUP under `fsmc_mj.core.interrupts.handled`); nothing here raises
for a run that goes wrong.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Protocol

import mujoco
import mujoco.batch
import numpy as np

from fsmc_mj.core import interrupts
from fsmc_mj.core.controllers import Controller
from fsmc_mj.core.controllers.base import signals_of
from fsmc_mj.core.disturbances import make_disturbance
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.faults import ActuatorFaults, state_of
from fsmc_mj.core.references import ReferenceSample, make_reference
from fsmc_mj.core.result import JOINT_ARRAYS, MEASURED, RunResult
from fsmc_mj.core.scenario import Scenario
from fsmc_mj.core.sensing import Sensors

#: Samples handed to the recorders at a time.
CHUNK = 1000

#: Signals that are the same for every run of a lockstep (one array, shared).
_SHARED = ("q_ref", "qdot_ref", "qddot_ref", "disturbance")
#: Per-run signals; e and ė are derived from q and the reference (`window`).
_OWN = ("q", "qdot", "tau_cmd", "tau_applied", "s", "fault_gain", "fault_offset")
assert set(_SHARED) | set(_OWN) | {"e", "edot"} == set(JOINT_ARRAYS)


def initial_state(scenario: Scenario, reference: Callable[[float], ReferenceSample]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(q, q̇) at t = 0: the scenario's ``initial:``, or the reference's with
    ``from_reference``."""
    if scenario.initial.from_reference:
        start = reference(0.0)
        return start.q, start.qdot
    return np.asarray(scenario.initial.q), np.asarray(scenario.initial.qdot)


#: Names of MuJoCo's warnings (`mujoco.mjtWarning`), by index.
_WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(mujoco.mjtWarning.mjNWARNING))


def divergence(qpos: np.ndarray, qvel: np.ndarray, counts: Sequence[int],
               infos: Sequence[int], max_velocity: float) -> str:
    """Why a run ends after a control period's physics steps, or ``""`` if it goes on.

    MuJoCo counts each warning (``MjData.warning[i].number``) and goes on: a huge or
    non-finite control is zeroed, a bad position, velocity or acceleration resets the
    whole state (time and counters included) to the model's defaults. Each is a
    divergence. A run ends at its first warning, so the counters are all zero when a
    period starts, and any warning of its substeps leaves one above zero: a reset
    zeroes the others, then counts its own. So one look after the substeps is as good
    as one after each, with an ``MjData`` or a ``mujoco.batch.Batch``.

    Parameters
    ----------
    qpos, qvel : ndarray
        The state after the period's physics steps.
    counts, infos : sequence of int
        Per warning, its count and the index (DOF, actuator) it last named: ``number``
        and ``lastinfo`` of ``MjData.warning`` or of a batch's ``warning``.
    max_velocity : float
        The scenario's ``divergence.max_velocity``, rad/s.

    Returns
    -------
    str
        The status reason: the warnings in MuJoCo's words, a non-finite state, or a joint
        speed above the limit; empty while the run is healthy.
    """
    if any(counts):
        return "; ".join(f"MuJoCo warning {_WARNING_NAMES[i]}: "
                         f"{mujoco.mju_warningText(i, int(infos[i]))}"
                         for i, count in enumerate(counts) if count)
    speeds = qvel.tolist()
    if not math.isfinite(sum(qpos.tolist()) + sum(speeds)):
        return "non-finite state"
    if max(map(abs, speeds)) > max_velocity:
        return f"joint speed above {max_velocity:g} rad/s"
    return ""


def _ignore_warning(message: str) -> None:
    """MuJoCo's warning handler while runs step: the warning is the run's status."""


@contextlib.contextmanager
def stepping() -> Iterator[None]:
    """The context runs step in.

    MuJoCo's warnings are not printed nor appended to ``MUJOCO_LOG.TXT`` in the working
    directory (MuJoCo's default): `divergence` reads them from the counters and ends the
    run with them as its reason. The handler is process-global; the previous one comes
    back at the end. A signal waits for the run's loop (`fsmc_mj.core.interrupts.running`).
    """
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_ignore_warning)
    try:
        with interrupts.running():
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


# ------------------------------------------------------------------------ physics


class Physics(Protocol):
    """The MuJoCo side of R runs: live (R, ·) views of their data, and their steps."""

    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    qfrc_applied: np.ndarray
    #: The joint torques the actuators applied (MuJoCo's ``qfrc_actuator``).
    qfrc_actuator: np.ndarray
    #: Per run and warning: ``number`` and ``lastinfo`` of the warning counters.
    warning_counts: np.ndarray
    warning_infos: np.ndarray

    def forward(self) -> None:
        """Check the state set by hand (a bad one is reset and counted) and compute
        everything that follows from it."""

    def step(self, runs: np.ndarray, nstep: int) -> None:
        """Advance the runs ``runs`` (indices, increasing) by ``nstep`` physics steps."""

    def models_changed(self) -> None:
        """The fault layers edited the models' actuators (or joints)."""


class OneRun:
    """The physics of one run: its model and an ``MjData``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> None:
        self.model = model
        self.data = mujoco.MjData(model) if data is None else data
        d = self.data
        self.qpos, self.qvel, self.ctrl = d.qpos[None], d.qvel[None], d.ctrl[None]
        self.qfrc_applied, self.qfrc_actuator = d.qfrc_applied[None], d.qfrc_actuator[None]
        self.warning_counts = d.warning.number[None]
        self.warning_infos = d.warning.lastinfo[None]

    def forward(self) -> None:
        # As mujoco.batch's forward does: both engines sample the same state at t = 0.
        mujoco.mj_checkPos(self.model, self.data)
        mujoco.mj_checkVel(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)

    def step(self, runs: np.ndarray, nstep: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep)

    def models_changed(self) -> None:
        """Nothing to do: ``mj_step`` reads the model as it is."""


class ManyRuns:
    """The physics of R runs of one model structure: a ``mujoco.batch.Batch`` whose
    simulation r runs on ``models[r]`` (``Batch.set_models``)."""

    def __init__(self, models: Sequence[mujoco.MjModel], nthread: int = 1) -> None:
        self.models = list(models)
        self.batch = mujoco.batch.Batch(self.models[0], len(self.models), nthread=nthread)
        self.batch.set_models(self.models)
        self.qpos, self.qvel, self.ctrl, self.qfrc_applied, self.qfrc_actuator = (
            self.batch.bind(name)
            for name in ("qpos", "qvel", "ctrl", "qfrc_applied", "qfrc_actuator"))
        # Per run and warning: (lastinfo, number), live.
        self.warning_infos = self.batch.warning[:, :, 0]
        self.warning_counts = self.batch.warning[:, :, 1]

    def forward(self) -> None:
        self.batch.forward()

    def step(self, runs: np.ndarray, nstep: int) -> None:
        self.batch.step(ids=None if len(runs) == len(self.models) else runs, nstep=nstep)

    def models_changed(self) -> None:
        self.batch.set_models(self.models)  # they were edited: hand them over again


# -------------------------------------------------------------------- controllers


class Controllers:
    """The controllers of R runs, as one vectorised call.

    Runs whose controllers have equal `Controller.batch_key` (same law, order α,
    operator and nominal model; any per-joint gains) are computed as one stacked
    controller (`Controller.stack`). A single run keeps its own controller, which may
    be any `Controller` (a user's: its whole `Command` is checked, `_command`).
    """

    def __init__(self, controllers: Sequence[Controller], joints: int) -> None:
        self.joints = joints
        self._one = controllers[0] if len(controllers) == 1 else None
        self._groups: list[tuple[np.ndarray | slice, Controller]] = []
        if self._one is None:
            by_key: dict[tuple, list[int]] = {}
            for i, controller in enumerate(controllers):
                by_key.setdefault(controller.batch_key(), []).append(i)
            if len(by_key) == 1:  # the common case: no fancy indexing
                self._groups = [(slice(None), Controller.stack(controllers))]
            else:
                self._groups = [(np.array(rows), Controller.stack([controllers[i] for i in rows]))
                                for rows in by_key.values()]
        size = len(controllers)
        self.tau, self.s = np.empty((size, joints)), np.empty((size, joints))
        #: Per run, the names of its controller's signals (`Controller.signals`).
        self.names = [signals_of(c) for c in controllers]
        #: The signals of the last call by name, (R, n) each (zeros in the rows of runs
        #: whose controller does not report it).
        self.reported = {name: np.zeros((size, joints))
                         for name in dict.fromkeys(n for names in self.names for n in names)}

    def reset(self) -> None:
        if self._one is not None:
            self._one.reset()
        for _, controller in self._groups:
            controller.reset()

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray, ref: ReferenceSample
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(tau, s), each (R, n), for the measured (R, n) state."""
        tau, s = self.tau, self.s
        if self._one is not None:
            # Copies: what a controller does to its inputs must not reach the record.
            command = self._one.compute(t, q[0].copy(), qdot[0].copy(), ref)
            tau[0], s[0] = _command(command, self._one, self.joints)
            if self.reported:
                for name, value in zip(self.names[0], _report(self._one, self.joints),
                                       strict=True):
                    self.reported[name][0] = value
            return tau, s
        with np.errstate(all="ignore"):  # rows that ended may overflow: ignored
            for rows, controller in self._groups:
                tau[rows], s[rows] = controller.compute(t, q[rows], qdot[rows], ref)
                for name, value in zip(controller.signals, controller.report(), strict=True):
                    self.reported[name][rows] = value
        return tau, s


def _command(command: object, controller: Controller, joints: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """A single controller's `Command` as (n,) torque and sliding-variable arrays; a user's
    controller that returns anything else is told, in one line, what it returned."""
    name = f"{type(controller).__name__}.compute"
    try:
        if not isinstance(command, tuple):  # a bare array unpacks as two numbers
            raise TypeError
        tau, s = command
    except (TypeError, ValueError):
        raise UserError(f"{name} returned {command!r}: expected a Command(tau, s), one "
                        f"torque and one sliding variable per joint") from None
    return _per_joint(tau, f"{name} returned the torque", joints), _per_joint(
        s, f"{name} returned the sliding variable", joints)


def _report(controller: Controller, joints: int) -> list[np.ndarray]:
    """A single controller's `Controller.report` as (n,) arrays, one per name of its
    `Controller.signals`; a user's controller that reports otherwise is told in one line."""
    name = f"{type(controller).__name__}.report"
    values = controller.report()
    if not isinstance(values, tuple) or len(values) != len(controller.signals):
        raise UserError(f"{name} returned {values!r}: expected a tuple of "
                        f"{len(controller.signals)} arrays, one per name of its signals "
                        f"{controller.signals}")
    return [_per_joint(value, f"{name} returned the signal {signal!r}", joints)
            for signal, value in zip(controller.signals, values, strict=True)]


def _per_joint(value: object, what: str, joints: int) -> np.ndarray:
    try:
        array = None if np.iscomplexobj(value) else np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        array = None
    if array is None or array.shape != (joints,):
        raise UserError(f"{what} {value!r}: expected {joints} values, one per joint") from None
    return array


# ----------------------------------------------------------------------- lockstep


def _update_periods(faults: Sequence[ActuatorFaults], n: int,
                    period: float) -> Callable[[int], list[int]]:
    """``due(k)``: the runs whose fault layer is updated in period k.

    A run whose fault layer is not `ActuatorFaults.steady`: every period. A steady
    one (`ActuatorFaults.update` recomputes it only when t passes one of its
    `ActuatorFaults.events`, and records nothing): the periods within two of t = 0
    and of each event, which include the one where t passes it; between, the update
    would return the same values. A run without faults: never.
    """
    always = [i for i, f in enumerate(faults) if not f.steady]
    at: dict[int, list[int]] = {}
    for i, layer in enumerate(faults):
        if i in always or not layer.faults:
            continue
        periods = set()
        for time_ in {0.0, *layer.events}:
            centre = round(time_ / period)
            periods.update(range(max(centre - 2, 0), min(centre + 3, n)))
        for k in periods:
            at.setdefault(k, []).append(i)
    for runs in at.values():
        runs.sort()
    return lambda k: always + at[k] if k in at else always


class Lockstep:
    """R runs with one time base (duration, time step, control period, integrator), one
    reference and one disturbance, stepping together: the stages of a control period.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per run; the first gives the time base, reference and disturbance.
    models : sequence of mujoco.MjModel
        Each run's plant (its fault layer edits the actuators in place).
    physics : Physics
        The runs' MuJoCo data.
    keep : bool
        Keep every sample for `result` (else only the last `CHUNK`, for the sinks).
    signals : sequence of tuple of str, optional
        Per run, the names of the signals its controller reports (`Controllers.names`),
        recorded as ``RunResult.signals``; none by default (an agent's action).
    """

    def __init__(self, scenarios: Sequence[Scenario], models: Sequence[mujoco.MjModel],
                 physics: Physics, keep: bool = True,
                 signals: Sequence[tuple[str, ...]] | None = None) -> None:
        first = scenarios[0]
        self.scenarios, self.physics = list(scenarios), physics
        self.size, self.n = len(scenarios), first.n_samples
        self.period, self.substeps = first.period, first.substeps
        self.joints = models[0].nu
        self.reference = make_reference(first.reference)
        self.disturbance = make_disturbance(first.disturbance, first.seed, self.period)
        self.faults = [ActuatorFaults(s.faults, m, s.seed)
                       for s, m in zip(scenarios, models, strict=True)]
        self.sensors = [Sensors(s.faults, self.joints, s.seed, s.sensing, s.period)
                        for s in scenarios]
        #: The runs whose sensors are not exact (`Scenario.measured_apart`): the others
        #: measure the true state.
        self._sensed = [i for i, s in enumerate(scenarios) if s.measured_apart]
        self._due = _update_periods(self.faults, self.n, self.period)
        self._scale = np.array([f.scale for f in self.faults])  # ctrl = τ / scale
        self._vmax = np.array([s.divergence.max_velocity for s in scenarios])
        # One run's warning counts as a memoryview: `any` is cheapest on it.
        self._counts = memoryview(physics.warning_counts[0]) if self.size == 1 else None

        self.keep = keep
        rows = self.n if keep else min(self.n, CHUNK)
        size, joints = self.size, self.joints
        self._widths = [len(s.faults) for s in scenarios]
        self.shared = {"t": np.empty(rows), **{k: np.empty((rows, joints)) for k in _SHARED}}
        self.own = {k: np.empty((size, rows, joints)) for k in _OWN}
        self.own["fault_active"] = np.empty((size, rows, max(self._widths)), dtype=bool)
        if self._sensed:  # else the measured state is the true one (`window`)
            self.own.update({k: np.empty((size, rows, joints)) for k in MEASURED})
        self._names = [()] * size if signals is None else [tuple(n) for n in signals]
        #: The controllers' signals by name, (R, rows, n) each.
        self.reported = {name: np.zeros((size, rows, joints))
                         for name in dict.fromkeys(n for names in self._names for n in names)}
        self._reported: dict[str, np.ndarray] = {}
        #: Sample index of buffer row 0 (kept runs: always 0).
        self.base = 0
        # The fault layer's outputs of the last update, per run (rows change at events).
        self._gain = np.array([f.gain for f in self.faults])
        self._offset = np.array([f.offset for f in self.faults])
        self._active = np.zeros((size, max(self._widths)), dtype=bool)
        self._written = [f.gain for f in self.faults]

        self.live = np.ones(size, dtype=bool)
        self.going = size  # runs still going: a count is cheaper to test than `live`
        self._running = np.arange(size)  # their indices, what `actuate` returns
        #: Samples each run has (its length once it ended).
        self.stop = np.full(size, self.n)
        self.status = ["ok"] * size
        self.status_time: list[float | None] = [None] * size
        self.status_reason = [""] * size
        #: (t_k, q̂, q̂̇, reference) of the period that `measure` began: the measured
        #: state, which the controllers read.
        self.measured: tuple[float, np.ndarray, np.ndarray, ReferenceSample] | None = None
        #: (q, q̇) of that period: the true state, which is recorded and which the
        #: actuator faults' conditions read.
        self.true: tuple[np.ndarray, np.ndarray] | None = None

    def start(self) -> None:
        """Put each run in its initial state (`initial_state`) and check it
        (`Physics.forward`: a bad one is reset and counted, in every engine alike)."""
        for i, scenario in enumerate(self.scenarios):
            self.physics.qpos[i], self.physics.qvel[i] = initial_state(scenario,
                                                                       self.reference)
        self.physics.forward()

    def measure(self, k: int) -> tuple[float, np.ndarray, np.ndarray, ReferenceSample]:
        """Stage 1 of period k: (t_k, q̂, q̂̇, reference), the measured state (R, n) of
        the true one (`true`, copies of ``qpos``, ``qvel``; zeros for runs that ended,
        so that their controllers see finite inputs)."""
        q, qdot = self.physics.qpos.copy(), self.physics.qvel.copy()
        if self.going < self.size:
            q[~self.live] = qdot[~self.live] = 0.0
        t = k * self.period
        ref = self.reference(t)
        self.true = q, qdot
        if self._sensed:
            q, qdot = q.copy(), qdot.copy()
            for i in self._sensed:
                if self.live[i]:
                    sensors = self.sensors[i]
                    true_q, true_qdot = self.true[0][i], self.true[1][i]
                    q[i], qdot[i] = sensors.read(t, true_q, true_qdot, ref.q - true_q)
                    self._active[i, sensors.columns] = sensors.active
        self.measured = t, q, qdot, ref
        return self.measured

    def actuate(self, k: int, tau: np.ndarray, s: np.ndarray,
                reported: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """Stage 3 of period k: the commanded (R, n) torques ``tau`` (and sliding
        variables ``s``, the controllers' signals ``reported`` by name, (R, n) each)
        through each run's fault layer into the actuators, and ω.

        Returns
        -------
        ndarray of int
            The runs to step (those still going).
        """
        t, q_measured, qdot_measured, ref = self.measured
        q, qdot = self.true
        if not np.isfinite(tau).all():
            for i in np.flatnonzero(self.live & ~np.isfinite(tau).all(axis=1)):
                self._end(i, "diverged", f"controller torque {tau[i]}", t, k)
        changed = False
        force = self.physics.qfrc_actuator
        for i in self._due(k):
            if not self.live[i]:
                continue
            layer = self.faults[i]
            state = (state_of(t, q[i], qdot[i], ref.q - q[i], tau[i], q_measured[i],
                              qdot_measured[i]) if layer.needs_state else None)
            gain, offset = layer.update(t, tau[i], force[i], q[i], state)
            # `update` returns new arrays exactly when it rewrote the actuators.
            if gain is not self._written[i]:
                self._written[i], changed = gain, True
                self._gain[i], self._offset[i] = gain, offset
                self._active[i, layer.columns] = layer.active
        if changed:
            self.physics.models_changed()
        self._omega = self.disturbance(t)
        self._tau, self._s = tau, s
        self._reported = reported or {}
        np.divide(tau, self._scale, out=self.physics.ctrl)
        self.physics.qfrc_applied[:] = self._omega
        return self._running

    def settle(self, k: int) -> None:
        """Stage 5 of period k, after its physics steps: record sample k; end each run
        that diverged (`divergence`), keeping the sample that led there."""
        t, q_measured, qdot_measured, ref = self.measured
        q, qdot = self.true
        row = k - self.base
        shared, own = self.shared, self.own
        shared["t"][row] = t
        shared["q_ref"][row], shared["qdot_ref"][row], shared["qddot_ref"][row] = ref
        shared["disturbance"][row] = self._omega
        own["q"][:, row], own["qdot"][:, row] = q, qdot
        own["tau_cmd"][:, row], own["s"][:, row] = self._tau, self._s
        own["tau_applied"][:, row] = self.physics.qfrc_actuator
        own["fault_gain"][:, row], own["fault_offset"][:, row] = self._gain, self._offset
        own["fault_active"][:, row] = self._active
        if self._sensed:
            own["q_measured"][:, row], own["qdot_measured"][:, row] = q_measured, qdot_measured
        for name, buffer in self.reported.items():
            buffer[:, row] = self._reported[name]

        physics, live = self.physics, self.live
        qpos, qvel = physics.qpos, physics.qvel
        counts, infos = physics.warning_counts, physics.warning_infos
        if self.size == 1:  # the common case: no vectorised screening
            suspects: Sequence[int] = (0,) if live[0] else ()
            counts = (self._counts,)
        else:  # the runs `divergence` may end, found at once
            suspects = np.flatnonzero(
                live & (counts.any(axis=1) | (np.abs(qvel).max(axis=1) > self._vmax)
                        | ~np.isfinite(qpos.sum(axis=1) + qvel.sum(axis=1))))
        for i in suspects:
            why = divergence(qpos[i], qvel[i], counts[i], infos[i], float(self._vmax[i]))
            if why:
                self._end(i, "diverged", why, t + self.period, k + 1)

    def interrupt(self, samples: int, why: str) -> None:
        """End the runs still going as ``interrupted`` with ``samples`` samples."""
        for i in np.flatnonzero(self.live):
            self._end(i, "interrupted", why, samples * self.period, samples)

    def _end(self, i: int, status: str, why: str, when: float, samples: int) -> None:
        self.live[i] = False
        self.going -= 1
        self._running = np.flatnonzero(self.live)
        self.status[i], self.status_time[i], self.status_reason[i] = status, when, why
        self.stop[i] = samples

    def window(self, i: int, start: int, stop: int) -> RunResult:
        """Samples ``start:stop`` of run i (held in the buffers) as a `RunResult`, with
        e = q_d − q, ė = q̇_d − q̇. Its arrays are views of the buffers where these keep
        every sample, else copies (a recorder may hold a block while the buffers go on)."""
        rows = slice(start - self.base, stop - self.base)
        take = (lambda a: a) if self.keep else np.copy
        own = {name: take(array[i, rows]) for name, array in self.own.items()}
        own["fault_active"] = own["fault_active"][:, : self._widths[i]]
        shared = {name: take(array[rows]) for name, array in self.shared.items()}
        return RunResult(
            **shared, **own,
            e=shared["q_ref"] - own["q"],
            edot=shared["qdot_ref"] - own["qdot"],
            signals={name: take(self.reported[name][i, rows]) for name in self._names[i]},
            scenario_name=self.scenarios[i].name,
        )

    def result(self, i: int) -> RunResult:
        """Run i as a `RunResult` with its status (metrics not yet computed): every sample
        when the lockstep keeps them, else none."""
        result = self.window(i, 0, int(self.stop[i])) if self.keep else self.window(
            i, self.base, self.base)
        result.status = self.status[i]
        result.status_time = self.status_time[i]
        result.status_reason = self.status_reason[i]
        return result

    def recycle(self, k: int) -> None:
        """Samples before k were handed to the sinks: buffers that do not keep every
        sample start again at sample k."""
        if not self.keep:
            self.base = k


#: Per run, what takes its samples block by block (`Recorder.write`, an online metric).
Sinks = Sequence[Sequence[Callable[[RunResult], None]]]


def drive(lockstep: Lockstep, controllers: Controllers, sinks: Sinks = ()) -> None:
    """Run the lockstep's control periods until every run has ended or has its samples.

    ``sinks[i]`` take run i's samples in consecutive blocks of `CHUNK`, and the rest once
    the runs ended.
    """
    physics, substeps, n = lockstep.physics, lockstep.substeps, lockstep.n
    recording = any(sinks)
    flushed = k = 0
    controllers.reset()
    try:
        for k in range(n):
            interrupts.check()
            t, q, qdot, ref = lockstep.measure(k)
            tau, s = controllers(t, q, qdot, ref)
            runs = lockstep.actuate(k, tau, s, controllers.reported)
            if len(runs) == 0:
                break
            physics.step(runs, substeps)
            lockstep.settle(k)
            if lockstep.going == 0:
                break
            if k + 1 - flushed >= CHUNK:
                with interrupts.held():  # `flushed` must match what the sinks hold
                    if recording:
                        _flush(lockstep, sinks, flushed, k + 1)
                    flushed = k + 1
                    lockstep.recycle(flushed)
    except KeyboardInterrupt as exc:
        # A Ctrl-C held during a write is raised once sample k is written: keep it.
        lockstep.interrupt(max(k, flushed), interrupts.reason(exc))
    if recording:
        with interrupts.held():
            _flush(lockstep, sinks, flushed, n)


def _flush(lockstep: Lockstep, sinks: Sinks, start: int, stop: int) -> None:
    """Samples ``start:stop`` of each run (as far as it has them) to its sinks."""
    for i, takers in enumerate(sinks):
        end = min(stop, int(lockstep.stop[i]))
        if takers and end > start:
            chunk = lockstep.window(i, start, end)
            for take in takers:
                take(chunk)
