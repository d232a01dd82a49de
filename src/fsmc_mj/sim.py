"""The simulation loop: reference → controller → fault layer → MuJoCo, once per period.

An explicit zero-order-hold loop, not ``mujoco.set_mjcb_control``: the callback is
called four times per RK4 step (it would advance the fractional memory four times)
and is process-global. Each control period:

1. measure q, q̇ (``data.qpos``, ``data.qvel``) and evaluate the reference at t_k;
2. the controller computes the commanded torque u from them and its nominal model;
3. the fault layer writes the active ρ, T_off into the actuators and u into ``ctrl``;
   the disturbance ω goes into ``qfrc_applied``;
4. MuJoCo takes ``substeps`` physics steps; ``actuator_force`` is the applied torque.

The run ends early with status ``diverged`` (non-finite state or torque, a joint
speed above the limit, or any MuJoCo warning: `divergence`) or ``interrupted``
(Ctrl-C, or SIGTERM and SIGHUP under `fsmc_mj.interrupts.handled`); `simulate` never raises
for a run that goes wrong.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from fsmc_mj import interrupts, provenance
from fsmc_mj import metrics as metrics_mod
from fsmc_mj.controllers import Controller, make_controller
from fsmc_mj.disturbances import make_disturbance
from fsmc_mj.errors import UserError
from fsmc_mj.faults import ActuatorFaults, state_of, with_model_faults
from fsmc_mj.faults import label as fault_label
from fsmc_mj.plant import build_plant
from fsmc_mj.recorders import Recorder, RunInfo
from fsmc_mj.references import make_reference
from fsmc_mj.result import JOINT_ARRAYS, RunResult
from fsmc_mj.scenario import Scenario

#: Samples handed to the recorders at a time.
CHUNK = 1000


@dataclass
class Setup:
    """Everything one run is built from; `prepare` raises `UserError` for bad input."""

    scenario: Scenario
    model: mujoco.MjModel
    controller: Controller
    #: The MJCF the model was compiled from (a plant variant's own text).
    mjcf_xml: str


def prepare(scenario: Scenario, controller: Controller | None = None) -> Setup:
    """Build the plant and controller of a scenario (the checks that need them)."""
    if controller is not None:
        check_controller(scenario, controller)
    try:
        model, mjcf_xml = build_plant(scenario)
    except UnicodeDecodeError as exc:  # MuJoCo compiles it, but logs attach it as text
        raise UserError(f"MJCF is not UTF-8 text (byte {exc.start})",
                        file=str(scenario.plant_path)) from None
    except ArithmeticError as exc:  # e.g. plant.length_scale: 1e300, squared for the inertia
        raise UserError(f"the plant variant cannot be built: {exc}",
                        file=_where(scenario), key="plant") from None
    if controller is None:
        try:
            controller = make_controller(scenario.controller, scenario.period,
                                         mjcf=scenario.nominal_mjcf)
        except (ValueError, TypeError) as exc:
            raise UserError(str(exc), file=_where(scenario),
                            key="controller.fractional.options") from None
        except ArithmeticError as exc:  # e.g. dt**-alpha overflows for a period of 1e-300 s
            raise UserError(
                f"the controller cannot be built for a control period of {scenario.period:g} s "
                f"({exc})", file=_where(scenario), key=_period_key(scenario)) from None
    # Faults read `rho_on: model` / `both` act on the controller's nominal model.
    return Setup(scenario, model, with_model_faults(controller, scenario.faults), mjcf_xml)


def check_controller(scenario: Scenario, controller: Controller) -> None:
    """Refuse a controller built for another control period than the scenario's: its
    gains and fractional memory are discretised for its own ``period``.

    Raises
    ------
    UserError
        Naming both periods.
    """
    if not math.isclose(controller.period, scenario.period, rel_tol=1e-9):
        raise UserError(f"the controller was built for a control period of "
                        f"{controller.period:g} s, the scenario's is {scenario.period:g} s",
                        file=_where(scenario), key=_period_key(scenario))


def _where(scenario: Scenario) -> str:
    return str(scenario.source_path or "<scenario>")


def _period_key(scenario: Scenario) -> str:
    """The key that sets the control period."""
    return "control_period" if scenario.control_period is not None else "timestep"


def run_info(setup: Setup) -> RunInfo:
    """What recorders are told about a run before it starts."""
    sc = setup.scenario
    return RunInfo(
        scenario_name=sc.name,
        scenario_text=sc.source_text,
        resolved_yaml=sc.resolved_yaml(),
        mjcf_xml=setup.mjcf_xml,
        model=setup.model,
        seed=sc.seed,
        metadata=provenance.metadata(),
        fault_labels=tuple(fault_label(i, f) for i, f in enumerate(sc.faults)),
    )


def simulate(
    scenario: Scenario,
    recorders: Sequence[Recorder] = (),
    controller: Controller | None = None,
) -> RunResult:
    """Run one scenario.

    Parameters
    ----------
    scenario : Scenario
        From `fsmc_mj.load_scenario`.
    recorders : sequence of Recorder
        Sinks fed with the samples as they are produced (e.g. the MCAP log).
    controller : Controller, optional
        Use this controller instead of the scenario's ``controller:`` section.

    Returns
    -------
    RunResult
        Sampled once per control period, with ``status`` and ``metrics``.
    """
    setup = prepare(scenario, controller)
    info = run_info(setup) if recorders else None
    open_ = []  # recorders started and not yet finished, to abort if anything fails
    with stepping():
        try:
            for rec in recorders:
                rec.start(info)
                open_.append(rec)
            result = _loop(setup, recorders)
            with interrupts.held():
                while open_:
                    open_[0].finish(result)
                    open_.pop(0)
        except BaseException:
            for rec in open_:
                # An abort that fails too (the disk is still full) must neither hide the
                # first error nor keep the other recorders from closing their files.
                with contextlib.suppress(Exception):
                    rec.abort()
            raise
    return result


def initial_state(scenario: Scenario, reference) -> tuple[np.ndarray, np.ndarray]:
    """(q, q̇) at t = 0: the scenario's ``initial:``, or the reference's with
    ``from_reference``."""
    if scenario.initial.from_reference:
        start = reference(0.0)
        return start.q, start.qdot
    return np.asarray(scenario.initial.q), np.asarray(scenario.initial.qdot)


def _loop(setup: Setup, recorders: Sequence[Recorder]) -> RunResult:
    sc, model, controller = setup.scenario, setup.model, setup.controller
    data = mujoco.MjData(model)
    reference = make_reference(sc.reference)
    disturbance = make_disturbance(sc.disturbance, sc.seed, sc.period)
    faults = ActuatorFaults(sc.faults, model, sc.seed)
    controller.reset()

    data.qpos[:], data.qvel[:] = initial_state(sc, reference)
    # As mujoco.batch's forward does: a bad initial state is reset (and counted) here,
    # so that both engines sample the same state at t = 0.
    mujoco.mj_checkPos(model, data)
    mujoco.mj_checkVel(model, data)
    mujoco.mj_forward(model, data)

    n, period, substeps = sc.n_samples, sc.period, sc.substeps
    joints = model.nu
    vmax = sc.divergence.max_velocity
    # Measured signals; e and ė are derived from them in _window (same arithmetic).
    buf = {
        "t": np.empty(n),
        **{name: np.empty((n, joints)) for name in _MEASURED},
        "fault_active": np.empty((n, len(sc.faults)), dtype=bool),
    }
    t_buf, q_buf, qdot_buf = buf["t"], buf["q"], buf["qdot"]
    qref_buf, qdref_buf, qddref_buf = buf["q_ref"], buf["qdot_ref"], buf["qddot_ref"]
    cmd_buf, applied_buf, s_buf = buf["tau_cmd"], buf["tau_applied"], buf["s"]
    dist_buf, gain_buf, offset_buf = buf["disturbance"], buf["fault_gain"], buf["fault_offset"]
    active_buf = buf["fault_active"]
    status, status_time, reason = "ok", None, ""
    flushed = k = 0
    # Live views of MuJoCo's warning counters (memoryview: `any` is cheap on it).
    counts, infos = memoryview(data.warning.number), data.warning.lastinfo
    try:
        for k in range(n):
            interrupts.check()
            t = k * period
            q, qdot = data.qpos.copy(), data.qvel.copy()
            ref = reference(t)
            tau, s = controller.compute(t, q, qdot, ref)
            tau = _torque(tau, controller, joints)
            if not np.isfinite(tau).all():
                status, status_time, reason = "diverged", t, f"controller torque {tau}"
                break
            state = state_of(t, q, qdot, ref.q - q, tau) if faults.needs_state else None
            gain, offset = faults.update(t, tau, data.actuator_force, state)
            omega = disturbance(t)
            data.ctrl[:] = tau
            data.qfrc_applied[:] = omega
            for _ in range(substeps):
                mujoco.mj_step(model, data)

            t_buf[k], q_buf[k], qdot_buf[k] = t, q, qdot
            qref_buf[k], qdref_buf[k], qddref_buf[k] = ref
            cmd_buf[k], applied_buf[k], s_buf[k] = tau, data.actuator_force, s
            dist_buf[k], gain_buf[k], offset_buf[k] = omega, gain, offset
            active_buf[k] = faults.active

            reason = divergence(data.qpos, data.qvel, counts, infos, vmax)
            if reason:
                status, status_time = "diverged", t + period
                k += 1  # the sample that led there is kept
                break
            if recorders and k + 1 - flushed >= CHUNK:
                with interrupts.held():  # `flushed` must match what the recorders hold
                    _write(recorders, _window(buf, sc.name, flushed, k + 1))
                    flushed = k + 1
        else:
            k = n
    except KeyboardInterrupt as exc:
        # A Ctrl-C held during a write is raised once sample k is written: keep it.
        k = max(k, flushed)
        status, status_time, reason = "interrupted", k * period, interrupts.reason(exc)
    if recorders and k > flushed:
        with interrupts.held():
            _write(recorders, _window(buf, sc.name, flushed, k))
    result = _window(buf, sc.name, 0, k)
    result.status, result.status_time, result.status_reason = status, status_time, reason
    result.metrics = metrics_mod.compute(result, sc)
    return result


def _torque(tau: object, controller: Controller, joints: int) -> np.ndarray:
    """A controller's torque as an (n,) array; a user's controller that returns anything
    else is told what it returned."""
    try:
        array = np.asarray(tau, dtype=float)
    except (TypeError, ValueError):
        array = None
    if array is None or array.shape != (joints,):
        raise UserError(f"{type(controller).__name__}.compute returned the torque "
                        f"{tau!r}: expected {joints} values, one per joint") from None
    return array


_MEASURED = tuple(name for name in JOINT_ARRAYS if name not in ("e", "edot"))


def _window(buf: dict[str, np.ndarray], name: str, start: int, stop: int) -> RunResult:
    """Samples ``start:stop`` of the buffers as a `RunResult`, with e = q_d − q, ė = q̇_d − q̇."""
    rows = {key: arr[start:stop] for key, arr in buf.items()}
    return RunResult(
        **rows,
        e=rows["q_ref"] - rows["q"],
        edot=rows["qdot_ref"] - rows["qdot"],
        scenario_name=name,
    )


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
    as one after each, in both engines (`fsmc_mj.batch`).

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
    back at the end. A signal waits for the run's loop (`fsmc_mj.interrupts.running`).
    """
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_ignore_warning)
    try:
        with interrupts.running():
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _write(recorders: Sequence[Recorder], chunk: RunResult) -> None:
    for rec in recorders:
        rec.write(chunk)
