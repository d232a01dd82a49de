"""The fault-injecting actuator layer, inside MuJoCo's actuator model.

A MuJoCo actuator on a joint computes ``force = gain·ctrl + bias`` and applies
``gear·force`` to its joint. A fault rewrites the actuator's parameters for the control
periods in which it is active, so that the joint torque MuJoCo applies
(``data.qfrc_actuator``) *is* the faulty applied torque:

.. math::

    T_a = \\rho\\,u + T_{off}

with :math:`\\rho` written to ``actuator_gainprm[i, 0]`` (times the healthy gain)
and :math:`T_{off}` to ``actuator_biasprm[i, 0]`` (bias type affine; divided by the gear,
as the command is: ``ctrl`` = u / (gear · gain), `ActuatorFaults.scale`). This is the
paper's fault model (section 3.2: "the torque has multiplied by a coefficient ρ
and then added with the offset value T_off"). Several faults active on one
joint combine: gains multiply, offsets add.

The other kinds (docs/faults.md) stay inside the same actuator model:

.. math::

    T_a = \\mathrm{clip}(g\\,u + b,\\ -L,\\ L)

Fault-model readings (docs/faults.md): a gain's ``rho_on: model`` leaves the
actuator whole and puts ρ into the controller's nominal model instead
(`ModelFaults`), ``rho_on: both`` does both; an offset's ``offset_on: command``
adds :math:`T_{off}` to the command before the gain, :math:`T_a = \rho (u + T_{off})`.

drift and noise add to the bias :math:`b`; float and stuck hold the output
(:math:`g = 0`, :math:`b` = 0 or the frozen torque); saturation narrows the
actuator's ``forcerange`` to :math:`\\pm L`; delay writes the delayed command
:math:`g\\,u(t - d) + b` into the bias (:math:`g = 0`); intermittent gates another kind.

The mechanical kinds act on the joint instead, through its MuJoCo parameters (`Joint`):
lock makes the joint's range the single angle :math:`q_{on}` it had at onset (a limit
constraint, made stiff), friction adds to its ``dof_damping`` and ``dof_frictionloss``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from fsmc_mj.core import scenario as sc
from fsmc_mj.core.conditions import SIGNALS
from fsmc_mj.core.conditions import parse as parse_condition
from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.references import ReferenceSample

#: Fault times are compared with sample times k·T; this absorbs the rounding of k·T.
TIME_EPS = 1e-9


def _effect(fault: sc.GainFault | sc.OffsetFault | sc.MixedFault) -> tuple[float, float]:
    """(ρ, T_off) contributed by one fault while it is active."""
    match fault:
        case sc.GainFault():
            return fault.value, 0.0
        case sc.OffsetFault():
            return 1.0, fault.value
        case sc.MixedFault():
            return fault.gain, fault.offset
    raise TypeError(f"unknown fault {fault!r}")


def is_active(fault: sc.FaultConfig, t: float) -> bool:
    """Whether ``t`` is inside the fault's window: start ≤ t < end."""
    return fault.start <= t + TIME_EPS and (fault.end is None or t + TIME_EPS < fault.end)


@dataclass
class Actuator:
    """One joint's actuator for one control period, as the active faults leave it.

    .. math::

        T_a = \\mathrm{clip}(g\\,u + b,\\ -L,\\ L)

    ``hold`` (float, stuck), when set, replaces :math:`g\\,u + b` by a fixed torque
    (written as :math:`g = 0`, :math:`b` = ``hold``); ``command`` (delay), when set,
    replaces :math:`u` (written as :math:`g = 0`, :math:`b = g\\,u_d + b`).
    ``command_offset`` (offsets read ``offset_on: command``) is added to :math:`u`
    before the gain: :math:`T_a = g\\,(u + c) + b`.
    """

    gain: float = 1.0
    bias: float = 0.0
    command_offset: float = 0.0
    hold: float | None = None
    command: float | None = None
    limit: float = math.inf


@dataclass
class Joint:
    """One joint's mechanics for one control period, as the active mechanical faults
    leave them: held at the angle ``lock`` (rad or m) when set, with ``damping``
    :math:`\\Delta d` and ``frictionloss`` :math:`\\Delta f` added to the plant's own
    :math:`d_0`, :math:`f_0`:

    .. math::

        q(t) = q_{lock}, \\qquad \\tau_d = -(d_0 + \\Delta d)\\,\\dot q, \\qquad
        |\\tau_f| \\le f_0 + \\Delta f
    """

    lock: float | None = None
    damping: float = 0.0
    frictionloss: float = 0.0


class Hook:
    """The effect of one ``faults:`` entry on its joint's `Actuator` (a wrapper, as a
    Gymnasium ``ActionWrapper`` wraps the action), or, for a mechanical kind, on the
    `Joint` itself: one subclass per kind. The window,
    ``when`` and ``latch`` logic here is also the sensor faults'
    (`fsmc_mj.core.sensing`)."""

    #: Whether the effect is constant inside the window and `record` keeps nothing
    #: (False for kinds that override `varying` or `record`).
    steady: ClassVar[bool] = True

    def __init__(self, cfg: sc.FaultConfig, joints: int) -> None:
        self.cfg = cfg
        self.condition = parse_condition(cfg.when, joints) if cfg.when is not None else None
        self.latched = False

    def active(self, t: float, state: Mapping[str, float]) -> bool:
        """In the window and, for a state-triggered fault, its condition holds (or held
        once, with ``latch``)."""
        if not is_active(self.cfg, t):
            return False
        if self.condition is None:
            return True
        self.latched = (self.latched and self.cfg.latch) or self.condition(state)
        return self.latched

    def varying(self, t: float) -> bool:
        """Whether the effect can change before the next start or end time."""
        return self.condition is not None and is_active(self.cfg, t)

    def record(self, t: float, command: float) -> None:
        """See the command of every period (active or not); only a delay keeps it."""

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        """Modify ``act`` for the period starting at ``t`` (the fault is active).

        ``onset``: the fault was inactive in the previously evaluated period;
        ``previous``: the torque this joint applied in the period before ``t``.
        """
        raise NotImplementedError

    def apply_joint(self, joint: Joint, t: float, onset: bool, angle: float) -> None:
        """Modify ``joint`` for the period starting at ``t`` (the fault is active);
        ``angle``: the joint's true angle at ``t``. The actuator kinds leave it whole."""


class _Affine(Hook):
    """gain, offset, mixed: :math:`g \\leftarrow \\rho\\,g,\\ b \\leftarrow b + T_{off}`.

    With ``rho_on: model`` the gain is left to `ModelFaults`; with ``offset_on:
    command`` :math:`T_{off}` goes to the command offset :math:`c` instead of :math:`b`.
    """

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        rho, t_off = _effect(self.cfg)
        if getattr(self.cfg, "rho_on", "applied") != "model":
            act.gain *= rho
        if getattr(self.cfg, "offset_on", "applied") == "command":
            act.command_offset += t_off
        else:
            act.bias += t_off


class _Float(Hook):
    """Loss of actuator: :math:`T_a = 0`."""

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        act.hold = 0.0


class _Stuck(Hook):
    """Lock-in-place: :math:`T_a = T_a(t_{on} - T)`, or ``value``."""

    frozen = 0.0

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        if onset:
            self.frozen = previous if self.cfg.value is None else self.cfg.value
        act.hold = self.frozen


class _Saturation(Hook):
    """:math:`L \\leftarrow \\min(L, \\text{limit})`."""

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        act.limit = min(act.limit, self.cfg.limit)


def drift(cfg: sc.DriftFault | sc.DriftSensorFault, t: float) -> float:
    """The offset of a drift fault at ``t``: :math:`\\mathrm{clip}(r\\,(t - t_s), -c, c)`."""
    offset = cfg.rate * max(t - cfg.start, 0.0)
    return offset if cfg.cap is None else min(max(offset, -cfg.cap), cfg.cap)


class _Drift(Hook):
    """:math:`b \\leftarrow b + \\mathrm{clip}(r\\,(t - t_s), -c, c)`."""

    steady = False

    def varying(self, t: float) -> bool:
        return is_active(self.cfg, t)  # its offset changes every period while active

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        act.bias += drift(self.cfg, t)


class _Noise(Hook):
    """:math:`b \\leftarrow b + \\sigma\\,n_k`, :math:`n_k \\sim \\mathcal N(0, 1)` per period."""

    steady = False

    def varying(self, t: float) -> bool:
        return is_active(self.cfg, t)  # a new draw every period while active

    def __init__(self, cfg: sc.NoiseFault, joints: int, seed: np.random.SeedSequence) -> None:
        super().__init__(cfg, joints)
        self.rng = np.random.default_rng(seed)

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        act.bias += self.cfg.std * self.rng.standard_normal()


class DelayLine(Hook):
    """:math:`u \\leftarrow u(t - d)`, the latest command issued at or before t − d (its
    history is also a delayed sensor reading's, `fsmc_mj.core.sensing`)."""

    steady = False

    def varying(self, t: float) -> bool:
        return is_active(self.cfg, t)  # the delayed command changes every period

    def __init__(self, cfg: sc.DelayFault, joints: int) -> None:
        super().__init__(cfg, joints)
        self.history: deque[tuple[float, float]] = deque()

    def record(self, t: float, command: float) -> None:
        self.history.append((t, command))
        # Keep one command at or before t − d: older ones can no longer be applied.
        while len(self.history) > 1 and self.history[1][0] <= t - self.cfg.value + TIME_EPS:
            self.history.popleft()

    def delayed(self, t: float, before: float) -> float:
        """The value recorded at or before t − d, or ``before`` if none is that old."""
        t_old, value = self.history[0]
        return value if t_old <= t - self.cfg.value + TIME_EPS else before

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        act.command = self.delayed(t, 0.0)


class _Mechanical(Hook):
    """A fault of the joint, not of its actuator: it leaves `Actuator` whole."""

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        pass


class _Lock(_Mechanical):
    """Brake or jam: the joint held at its true angle at onset,
    :math:`q \\equiv q(t_{on})`, until the window ends (a lock active since an earlier
    onset keeps its angle)."""

    held = 0.0

    def apply_joint(self, joint: Joint, t: float, onset: bool, angle: float) -> None:
        if onset:
            self.held = angle
        if joint.lock is None:
            joint.lock = self.held


class _Friction(_Mechanical):
    """:math:`d \\leftarrow d + \\Delta d,\\ f \\leftarrow f + \\Delta f`: the
    joint's viscous damping and friction loss raised."""

    def apply_joint(self, joint: Joint, t: float, onset: bool, angle: float) -> None:
        joint.damping += self.cfg.damping
        joint.frictionloss += self.cfg.frictionloss


class Intermittent(Hook):
    """The wrapped fault, gated by the on-phases of the schedule (an actuator fault's here,
    a sensor fault's in `fsmc_mj.core.sensing`)."""

    steady = False

    def __init__(self, cfg: sc.IntermittentFault | sc.IntermittentSensorFault, joints: int,
                 inner: Hook) -> None:
        super().__init__(cfg, joints)
        self.inner = inner

    def active(self, t: float, state: Mapping[str, float]) -> bool:
        return (super().active(t, state) and self._on_phase(t)
                and self.inner.active(t, state))

    def _on_phase(self, t: float) -> bool:
        cfg = self.cfg
        if cfg.windows is not None:
            return any(t0 <= t + TIME_EPS < t1 for t0, t1 in cfg.windows)
        return (t - cfg.start + TIME_EPS) % cfg.period < cfg.duty * cfg.period

    def varying(self, t: float) -> bool:
        return is_active(self.cfg, t)  # the phase switches between start and end

    def record(self, t: float, command: float) -> None:
        self.inner.record(t, command)

    def apply(self, act: Actuator, t: float, onset: bool, previous: float) -> None:
        self.inner.apply(act, t, onset, previous)

    def apply_joint(self, joint: Joint, t: float, onset: bool, angle: float) -> None:
        self.inner.apply_joint(joint, t, onset, angle)


def _hook(cfg: sc.FaultConfig, joints: int, seed: np.random.SeedSequence) -> Hook:
    """The hook of one fault entry on an arm of ``joints`` joints (what its condition may
    read); ``seed`` seeds its noise, if any."""
    match cfg:
        case sc.GainFault() | sc.OffsetFault() | sc.MixedFault():
            return _Affine(cfg, joints)
        case sc.FloatFault():
            return _Float(cfg, joints)
        case sc.StuckFault():
            return _Stuck(cfg, joints)
        case sc.SaturationFault():
            return _Saturation(cfg, joints)
        case sc.DriftFault():
            return _Drift(cfg, joints)
        case sc.NoiseFault():
            return _Noise(cfg, joints, seed)
        case sc.DelayFault():
            return DelayLine(cfg, joints)
        case sc.LockFault():
            return _Lock(cfg, joints)
        case sc.FrictionFault():
            return _Friction(cfg, joints)
        case sc.IntermittentFault():
            return Intermittent(cfg, joints, _hook(cfg.fault, joints, seed))
    raise TypeError(f"unknown fault {cfg!r}")


def _conditional(cfg: sc.FaultConfig) -> bool:
    """Whether a fault entry, or the fault it wraps, is state-triggered."""
    inner = getattr(cfg, "fault", None)
    return cfg.when is not None or (inner is not None and _conditional(inner))


def is_mechanical(cfg: sc.FaultConfig) -> bool:
    """Whether a fault entry, or the fault it wraps, acts on the joint's mechanics."""
    inner = getattr(cfg, "fault", None)
    return isinstance(cfg, sc.LockFault | sc.FrictionFault) or (
        inner is not None and is_mechanical(inner))


def state_of(t: float, q, qdot, e, tau, qm, qdotm) -> dict[str, float]:
    """The state a ``when`` condition reads (`fsmc_mj.core.conditions.names`), for the n
    joints of ``q``: q1..qn, qdot1..qdotn, e1..en, tau1..taun, qm1..qmn, qdotm1..qdotmn
    and t."""
    signals = (q, qdot, e, tau, qm, qdotm)
    state = {f"{name}{i}": x for name, values in zip(SIGNALS, signals, strict=True)
             for i, x in enumerate(values, start=1)}
    state["t"] = t
    return state


def label(index: int, cfg: sc.FaultConfig) -> str:
    """A short name of ``faults:`` entry ``index`` for logs and plots, e.g.
    ``"0: gain joint1 [1, 3) s"``, ``"1: position bias joint2 [0, ∞) s"``."""
    window = f"[{cfg.start:g}, {'∞' if cfg.end is None else f'{cfg.end:g}'}) s"
    condition = "" if cfg.when is None else f" when {cfg.when}"
    kind = f"{cfg.sensor} {cfg.kind}" if isinstance(cfg, sc.SensorFault) else cfg.kind
    return f"{index}: {kind} {cfg.joint} {window}{condition}"


def _written(act: Actuator) -> tuple[float, float]:
    """(g, b) to write for ``act``, b a joint torque: a held torque or a delayed command
    goes into the bias."""
    if act.hold is not None:
        return 0.0, act.hold
    shift = act.gain * act.command_offset
    if act.command is not None:
        return 0.0, act.gain * act.command + act.bias + shift
    return act.gain, act.bias + shift


#: The joint fields the fault layer writes, only when a mechanical fault is in the list.
JOINT_FIELDS = ("jnt_limited", "jnt_range", "jnt_solref", "jnt_solimp", "dof_damping",
                "dof_frictionloss")
#: Every model field the fault layer may write: the actuators' (always), the joints'.
MODEL_FIELDS = ("actuator_gainprm", "actuator_biasprm", "actuator_biastype",
                "actuator_forcelimited", "actuator_forcerange", *JOINT_FIELDS)

#: A locked joint's limit time constant, in physics steps: MuJoCo's stiffest stable one
#: (it raises shorter ones to two steps), for the lock to hold closely (docs/faults.md).
LOCK_STEPS = 2
#: A locked joint's limit impedance (MuJoCo's ``solimp``: d0, dwidth, width, midpoint,
#: power): 0.99 at every depth, against MuJoCo's default 0.9–0.95, holds a joint pushed
#: by the controller ten times closer (docs/faults.md "Mechanical faults").
LOCK_SOLIMP = (0.99, 0.99, 0.001, 0.5, 2.0)


class ActuatorFaults:
    """Writes the active faults of each control period into the MuJoCo actuators, and
    the mechanical ones into the joints.

    Parameters
    ----------
    faults : sequence of fault configs
        The scenario's ``faults:`` list.
    model : mujoco.MjModel
        The plant; its actuator i drives joint i (`fsmc_mj.core.arm.check_arm`), the
        joint a fault names is the one at its ``joint_index``. It is modified in
        place (the healthy gains and force ranges are remembered; a motor has no bias).
        Torques, offsets and limits are joint torques: the layer divides what it
        writes by the gear. With a mechanical fault, the joints' limits, limit
        ``solref`` and ``solimp``, damping and friction loss (`JOINT_FIELDS`) are
        remembered too and rewritten each time the active set changes; without one
        they are not touched.
    seed : int
        The scenario's seed; entry ``i``'s noise is drawn from
        ``default_rng(SeedSequence([seed, i]))``, so two noise faults are independent.

    The list's sensor faults act on the measurement instead
    (`fsmc_mj.core.sensing.Sensors`): `faults` and `active` leave them out.
    """

    def __init__(self, faults: Sequence[sc.FaultConfig], model: mujoco.MjModel,
                 seed: int = 0) -> None:
        entries = [(i, f) for i, f in enumerate(faults) if not isinstance(f, sc.SensorFault)]
        #: The actuator faults, and their indices in the ``faults:`` list.
        self.faults = [f for _, f in entries]
        self.columns = np.array([i for i, _ in entries], dtype=int)
        self.model = model
        joints = self._joints = model.nu
        self._joint = [f.joint_index for f in self.faults]
        self._hooks = [_hook(f, joints, np.random.SeedSequence([seed, i]))
                       for i, f in entries]
        self._on = [False] * len(self._hooks)
        self._active = np.zeros(len(self._hooks), dtype=bool)
        #: Whether `update` needs the measured state (a fault has a ``when`` condition).
        self.needs_state = any(_conditional(f) for f in self.faults)
        self._healthy_gain = model.actuator_gainprm[:, 0].copy()
        self._gear = model.actuator_gear[:, 0].copy()
        #: Joint torque per unit ``ctrl`` of each healthy actuator: the command u is
        #: written as ``ctrl = u / scale``.
        self.scale = self._gear * self._healthy_gain
        self._healthy_limited = model.actuator_forcelimited.copy()
        self._healthy_range = model.actuator_forcerange.copy()
        # A motor's bias type is NONE, which ignores biasprm: make it affine, with no
        # constant, length or velocity term but the fault's (check_arm requires motors).
        model.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_AFFINE
        model.actuator_biasprm[:, :3] = 0.0
        #: The start and end times of the faults: between two, `update` changes the
        #: actuators only if the layer is not `steady`.
        self.events = sorted({f.start for f in self.faults} |
                             {f.end for f in self.faults if f.end is not None})
        #: Whether every fault's effect is constant inside its window (none varies,
        #: tests the state or remembers commands).
        self.steady = not self.needs_state and all(h.steady for h in self._hooks)
        self._next_event = -np.inf
        self._varying = False
        self.gain = np.ones(joints)
        self.offset = np.zeros(joints)
        self.limit = np.full(joints, np.inf)
        #: Whether a fault acts on the joints' mechanics (only then are they written).
        self.mechanical = any(is_mechanical(f) for f in self.faults)
        self._healthy_joint = {name: getattr(model, name).copy() for name in JOINT_FIELDS
                               } if self.mechanical else {}
        self._dof = model.jnt_dofadr.copy()  # joint i's degree of freedom
        # A critically damped limit with a time constant of LOCK_STEPS physics steps.
        self._lock_solref = np.array([LOCK_STEPS * model.opt.timestep, 1.0])
        #: Per joint, while locked its held angle (else NaN), and the damping and friction
        #: loss the faults add.
        self.lock = np.full(joints, np.nan)
        self.damping = np.zeros(joints)
        self.frictionloss = np.zeros(joints)
        self._write()

    def update(self, t: float, command: ArrayLike, previous: ArrayLike, q: ArrayLike,
               state: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Set the actuators (and joints) for the control period starting at ``t``.

        Between start and end times faults are constant, except drift, noise and
        intermittent ones: the active set is recomputed when ``t`` passes a start
        or end time, or every period while one of those is in its window (times
        must not decrease between calls, one call per control period).

        Parameters
        ----------
        t : float
            Start of the control period, s.
        command : array_like, shape (n,)
            The torque u commanded for this period (what a delay fault remembers).
        previous : array_like, shape (n,)
            The torque each joint's actuator applied in the previous control period
            (``data.qfrc_actuator``): what a stuck fault freezes at its onset.
        q : array_like, shape (n,)
            The true joint angles at ``t`` (``data.qpos``): what a lock holds from its
            onset.
        state : mapping, optional
            The state of the period (`state_of`), which
            state-triggered faults test; required when any fault has ``when``.

        Returns
        -------
        gain, offset : ndarray, shape (n,)
            The gain and bias written per joint, the bias a joint torque (ρ and T_off
            for the paper's kinds).
        """
        for joint, hook in zip(self._joint, self._hooks, strict=True):
            hook.record(t, float(command[joint]))
        if self._varying or t + TIME_EPS >= self._next_event:
            acts = [Actuator() for _ in range(self._joints)]
            mechanics = [Joint() for _ in range(self._joints)]
            self._varying = False
            for i, (joint, hook) in enumerate(zip(self._joint, self._hooks, strict=True)):
                on = hook.active(t, state or {})
                if on:
                    onset = not self._on[i]
                    hook.apply(acts[joint], t, onset, float(previous[joint]))
                    hook.apply_joint(mechanics[joint], t, onset, float(q[joint]))
                self._on[i] = on
                self._varying = self._varying or hook.varying(t)
            self._active = np.array(self._on, dtype=bool)
            written = [_written(a) for a in acts]
            self.gain = np.array([gain for gain, _ in written])
            self.offset = np.array([bias for _, bias in written])
            self.limit = np.array([a.limit for a in acts])
            self.lock = np.array([np.nan if m.lock is None else m.lock for m in mechanics])
            self.damping = np.array([m.damping for m in mechanics])
            self.frictionloss = np.array([m.frictionloss for m in mechanics])
            self._write()
            later = [x for x in self.events if x > t + TIME_EPS]
            self._next_event = min(later, default=np.inf)
        return self.gain, self.offset

    @property
    def active(self) -> np.ndarray:
        """Which of `faults` act in the period of the last `update`, shape (F,)."""
        return self._active

    def _write(self) -> None:
        model = self.model
        model.actuator_gainprm[:, 0] = self._healthy_gain * self.gain
        model.actuator_biasprm[:, 0] = self.offset / self._gear
        # forcerange clamps gain·ctrl + bias, so a saturation fault lives there too:
        # the narrower of the plant's own range and ±limit (in the actuator's units).
        limited = self._healthy_limited | np.isfinite(self.limit)
        own = np.where(self._healthy_limited[:, None], self._healthy_range, [-np.inf, np.inf])
        bound = (self.limit / np.abs(self._gear))[:, None]
        narrowed = np.clip(own, -bound, bound)
        model.actuator_forcelimited[:] = limited
        model.actuator_forcerange[:] = np.where(limited[:, None], narrowed, self._healthy_range)
        if self.mechanical:
            self._write_joints()

    def _write_joints(self) -> None:
        """A locked joint: its range the held angle, limited, with the stiff `LOCK_STEPS`
        time constant and `LOCK_SOLIMP`; every joint: its own damping and friction loss
        plus the faults'. Released, a joint gets its own range, limit flag, solref and
        solimp back."""
        model, healthy, dof = self.model, self._healthy_joint, self._dof
        locked = ~np.isnan(self.lock)
        model.jnt_limited[:] = np.where(locked, 1, healthy["jnt_limited"])
        model.jnt_range[:] = np.where(locked[:, None], self.lock[:, None], healthy["jnt_range"])
        model.jnt_solref[:] = np.where(locked[:, None], self._lock_solref,
                                       healthy["jnt_solref"])
        model.jnt_solimp[:] = np.where(locked[:, None], LOCK_SOLIMP, healthy["jnt_solimp"])
        model.dof_damping[dof] = healthy["dof_damping"][dof] + self.damping
        model.dof_frictionloss[dof] = healthy["dof_frictionloss"][dof] + self.frictionloss


def _model_entries(faults: Sequence[sc.FaultConfig]
                   ) -> list[tuple[int, sc.GainFault | sc.MixedFault]]:
    """(joint index, fault) of the entries whose ρ enters the nominal model."""
    return [(f.joint_index, f) for f in faults
            if getattr(f, "rho_on", "applied") in ("model", "both")]


class ModelFaults(Controller):
    """A controller whose nominal model carries the ρ of the faults read ``rho_on:
    model`` or ``both`` (docs/faults.md "Fault-model readings").

    While such a fault is active on joint i, the wrapped controller's model is
    its own with row i of M, B and G multiplied by ρ
    (`fsmc_mj.core.dynamics.DynamicsModel.with_actuator_gain`):

    .. math::

        M_0 = \\mathrm{diag}(\\rho) M, \\quad B_0 = \\mathrm{diag}(\\rho) B, \\quad
        G_0 = \\mathrm{diag}(\\rho) G

    For a computed-torque law (SMC, FSMC, PD) this multiplies the command by ρ,
    so ``rho_on: model`` gives the same motion as ``rho_on: applied`` with the
    applied torque equal to the command; a law with a model-bound gain (the
    template's Γ) changes. Faults are read by time window only (``when`` is
    refused for these readings by the scenario schema).

    Parameters
    ----------
    inner : Controller
        The controller; its ``model`` is replaced while a fault is active and
        restored by `reset`.
    faults : sequence of fault configs
        The scenario's ``faults:`` list.
    """

    def __init__(self, inner: Controller, faults: Sequence[sc.FaultConfig]) -> None:
        super().__init__(inner.period, inner.model)
        self.inner = inner
        self._entries = _model_entries(faults)

    def reset(self) -> None:
        self.inner.model = self.model
        self.inner.reset()

    def compute(self, t: float, q: np.ndarray, qdot: np.ndarray,
                ref: ReferenceSample) -> Command:
        rho = list(self.model.actuator_gain)
        for joint, fault in self._entries:
            if is_active(fault, t):
                rho[joint] *= _effect(fault)[0]
        gain = tuple(float(r) for r in rho)
        if gain != self.inner.model.actuator_gain:
            self.inner.model = self.model.with_actuator_gain(gain)
        return self.inner.compute(t, q, qdot, ref)


def with_model_faults(controller: Controller, faults: Sequence[sc.FaultConfig]) -> Controller:
    """``controller`` wrapped in `ModelFaults` if a fault's ρ enters the nominal model,
    else ``controller`` itself (the default reading changes nothing)."""
    return ModelFaults(controller, faults) if _model_entries(faults) else controller
