"""The batched engine: runs that share a plant and a time base step in lockstep.

`simulate_batch` takes many scenarios and returns, for each, the `RunResult` that
`fsmc_mj.sim.simulate` returns for it alone (equal to 1e-9, in practice to the bit;
tests/test_batch.py). Runs with the same `physics_key` — duration, time step, control
period, integrator, plant, reference and disturbance — form one group; a group is one
`mujoco.batch.Batch` whose simulation ``b`` runs on run ``b``'s own `MjModel`
(``Batch.set_models``). Each control period, for the whole group at once:

1. q, q̇ are read from the batch (``bind('qpos')``, ``bind('qvel')``) and the shared
   reference is evaluated at :math:`t_k = k T`;
2. the controllers compute the torques, vectorised over the batch axis: runs whose
   controllers have equal `Controller.batch_key` (same law, order α, operator and
   nominal model; any per-joint gains) are one stacked controller (`Controller.stack`);
3. each run's own `fsmc_mj.faults.ActuatorFaults` updates the actuator parameters of
   its model, exactly as in a single run; when any changed, the models are handed to
   the batch again. The torques go into ``ctrl``, the shared ω into ``qfrc_applied``;
4. the batch takes ``substeps`` physics steps of the runs still going.

A run ends, as alone, with status ``diverged`` when its torque or state is not finite,
a joint speed exceeds its limit, or MuJoCo warned (the batch's own counters,
``Batch.warning``), with the reason `fsmc_mj.sim.divergence` gives alone; the others
go on.

What runs alone (`fsmc_mj.sim.simulate`), transparently: a run that no other run
shares a group with, and a run whose controller is not `Controller.batchable` (user
controllers, the template laws, a controller wrapped by ``rho_on: model`` faults; FSMC
with a fractional method other than ``soe``). Recorders are not
supported here: `fsmc_mj.sweep` runs a sweep with ``logs`` on the single-run path.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence

import mujoco
import mujoco.batch
import numpy as np

from fsmc_mj import interrupts
from fsmc_mj import metrics as metrics_mod
from fsmc_mj import scenario as sc
from fsmc_mj.controllers import Controller
from fsmc_mj.disturbances import make_disturbance
from fsmc_mj.faults import ActuatorFaults, state_of
from fsmc_mj.references import make_reference
from fsmc_mj.result import RunResult
from fsmc_mj.scenario import Scenario
from fsmc_mj.sim import (
    Setup,
    _window,
    divergence,
    initial_state,
    prepare,
    simulate,
    stepping,
)

__all__ = ["physics_key", "simulate_batch"]

#: Scenario sections that may differ between the runs of one group.
_PER_RUN = ("name", "description", "seed", "initial", "controller", "faults", "metrics",
            "divergence")
#: Signals that are the same for every run of a group (one array, shared).
_SHARED = ("q_ref", "qdot_ref", "qddot_ref", "disturbance")
#: Per-run (N, n) signals.
_OWN = ("q", "qdot", "tau_cmd", "tau_applied", "s", "fault_gain", "fault_offset")


def physics_key(scenario: Scenario) -> str:
    """What runs of one lockstep group share: everything but the per-run sections.

    Duration, time step, control period and integrator (one time base), the plant
    section and MJCF file (one model structure), the reference and the disturbance
    (evaluated once per period for the group; a noise disturbance also shares its
    seed). Initial state, controller, faults, seed, metrics and divergence limit may
    differ.
    """
    resolved = scenario.resolved()
    for section in _PER_RUN:
        resolved.pop(section)
    resolved["plant_path"] = str(scenario.plant_path)
    if isinstance(scenario.disturbance, sc.NoiseDisturbance):
        resolved["seed"] = scenario.seed
    return json.dumps(resolved, sort_keys=True)


def simulate_batch(scenarios: Sequence[Scenario], nthread: int = 1) -> list[RunResult]:
    """Run many scenarios, in lockstep where they share a `physics_key`.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Any scenarios, in any order.
    nthread : int
        Threads of each `mujoco.batch.Batch` (1: the caller parallelises over processes).

    Returns
    -------
    list of RunResult
        One per scenario, in their order, each equal to ``simulate(scenario)``.

    Raises
    ------
    UserError
        As `fsmc_mj.sim.prepare`, for a scenario whose plant or controller cannot be built.
    """
    results: list[RunResult | None] = [None] * len(scenarios)
    groups: dict[str, list[int]] = {}
    for i, scenario in enumerate(scenarios):
        groups.setdefault(physics_key(scenario), []).append(i)
    for members in groups.values():
        setups = [prepare(scenarios[i]) for i in members]
        together = [j for j, s in enumerate(setups) if s.controller.batchable]
        if len(together) < 2:
            together = []
        for j, setup in enumerate(setups):
            if j not in together:
                results[members[j]] = simulate(setup.scenario)
        if together:
            with stepping():
                lockstep = _lockstep([setups[j] for j in together], nthread)
            for j, result in zip(together, lockstep, strict=True):
                results[members[j]] = result
    return results  # type: ignore[return-value]


def _stacked(setups: Sequence[Setup]) -> list[tuple[np.ndarray | slice, Controller]]:
    """(rows, stacked controller) for each set of runs with equal `batch_key`."""
    by_key: dict[tuple, list[int]] = {}
    for i, setup in enumerate(setups):
        by_key.setdefault(setup.controller.batch_key(), []).append(i)
    if len(by_key) == 1:  # the common case: no fancy indexing
        return [(slice(None), Controller.stack([s.controller for s in setups]))]
    return [(np.array(rows), Controller.stack([setups[i].controller for i in rows]))
            for rows in by_key.values()]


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
        times = {0.0, *layer.events}
        periods = set()
        for time_ in times:
            centre = round(time_ / period)
            periods.update(range(max(centre - 2, 0), min(centre + 3, n)))
        for k in periods:
            at.setdefault(k, []).append(i)
    for runs in at.values():
        runs.sort()
    return lambda k: always + at[k] if k in at else always


def _lockstep(setups: Sequence[Setup], nthread: int) -> list[RunResult]:
    """The runs of one group (equal `physics_key`, batchable controllers), in one Batch."""
    first = setups[0].scenario
    size, n = len(setups), first.n_samples
    period, substeps = first.period, first.substeps
    reference = make_reference(first.reference)
    disturbance = make_disturbance(first.disturbance, first.seed, period)
    faults = [ActuatorFaults(s.scenario.faults, s.model, s.scenario.seed) for s in setups]
    controllers = _stacked(setups)

    models = [s.model for s in setups]
    batch = mujoco.batch.Batch(models[0], size, nthread=nthread)
    batch.set_models(models)
    qpos, qvel, ctrl, applied, force = (
        batch.bind(name) for name in ("qpos", "qvel", "ctrl", "qfrc_applied", "actuator_force")
    )
    # Per run and warning: (lastinfo, number), live.
    infos, counts = batch.warning[:, :, 0], batch.warning[:, :, 1]
    for i, setup in enumerate(setups):
        qpos[i], qvel[i] = initial_state(setup.scenario, reference)
    batch.forward()

    vmax = np.array([s.scenario.divergence.max_velocity for s in setups])
    widths = [len(s.scenario.faults) for s in setups]
    joints = models[0].nu
    shared = {"t": np.empty(n), **{name: np.empty((n, joints)) for name in _SHARED}}
    own = {name: np.empty((size, n, joints)) for name in _OWN}
    own["fault_active"] = np.empty((size, n, max(widths)), dtype=bool)
    t_buf, qref_buf, qdref_buf, qddref_buf, dist_buf = (
        shared[k] for k in ("t", *_SHARED))
    q_buf, qdot_buf, cmd_buf, applied_buf, s_buf, gain_buf, offset_buf = (
        own[k] for k in _OWN)
    active_buf = own["fault_active"]
    # The fault layer's outputs of the last period, per run (rows change at events).
    gain = np.array([f.gain for f in faults])
    offset = np.array([f.offset for f in faults])
    active = np.zeros((size, max(widths)), dtype=bool)
    written = [f.gain for f in faults]
    due = _update_periods(faults, n, period)

    live = np.ones(size, dtype=bool)
    stop = np.full(size, n)
    status, status_time, reason = ["ok"] * size, [None] * size, [""] * size
    tau, s = np.empty((size, joints)), np.empty((size, joints))
    k = 0

    def finish(i: int, why: str, when: float, samples: int) -> None:
        live[i] = False
        status[i], status_time[i], reason[i], stop[i] = "diverged", when, why, samples

    try:
        for k in range(n):
            interrupts.check()
            t = k * period
            q, qdot = qpos.copy(), qvel.copy()
            if not live.all():
                q[~live] = qdot[~live] = 0.0  # finite inputs for the rows that ended
            ref = reference(t)
            with np.errstate(all="ignore"):  # rows that ended may overflow: ignored
                for rows, controller in controllers:
                    tau[rows], s[rows] = controller.compute(t, q[rows], qdot[rows], ref)
            if not np.isfinite(tau).all():
                for i in np.flatnonzero(live & ~np.isfinite(tau).all(axis=1)):
                    finish(i, f"controller torque {tau[i]}", t, k)
            changed = False
            for i in due(k):
                if not live[i]:
                    continue
                layer = faults[i]
                state = (state_of(t, q[i], qdot[i], ref.q - q[i], tau[i])
                         if layer.needs_state else None)
                g, o = layer.update(t, tau[i], force[i], state)
                # `update` returns new arrays exactly when it rewrote the actuators.
                if g is not written[i]:
                    written[i], changed = g, True
                    gain[i], offset[i] = g, o
                    active[i, : widths[i]] = layer.active
            if changed:
                batch.set_models(models)  # they were edited: hand them over again
            omega = disturbance(t)
            ctrl[:] = tau
            applied[:] = omega
            stepped = np.flatnonzero(live)
            if len(stepped) == 0:
                break
            batch.step(ids=None if len(stepped) == size else stepped, nstep=substeps)

            t_buf[k] = t
            qref_buf[k], qdref_buf[k], qddref_buf[k] = ref
            dist_buf[k] = omega
            q_buf[:, k], qdot_buf[:, k] = q, qdot
            cmd_buf[:, k], applied_buf[:, k], s_buf[:, k] = tau, force, s
            gain_buf[:, k], offset_buf[:, k], active_buf[:, k] = gain, offset, active

            # The runs `divergence` may end, found at once; it gives each one's reason.
            suspect = live & (counts.any(axis=1) | (np.abs(qvel).max(axis=1) > vmax)
                              | ~np.isfinite(qpos.sum(axis=1) + qvel.sum(axis=1)))
            for i in np.flatnonzero(suspect):
                why = divergence(qpos[i], qvel[i], counts[i], infos[i], vmax[i])
                if why:
                    finish(i, why, t + period, k + 1)
    except KeyboardInterrupt as exc:
        for i in np.flatnonzero(live):
            live[i] = False
            status[i], status_time[i], reason[i] = "interrupted", k * period, (
                interrupts.reason(exc))
            stop[i] = k

    results = []
    for i, setup in enumerate(setups):
        buf = {**shared, **{name: arr[i] for name, arr in own.items()}}
        buf["fault_active"] = buf["fault_active"][:, : widths[i]]
        result = _window(buf, setup.scenario.name, 0, int(stop[i]))
        result.status, result.status_time, result.status_reason = (
            status[i], status_time[i], reason[i])
        result.metrics = metrics_mod.compute(result, setup.scenario)
        results.append(result)
    return results
