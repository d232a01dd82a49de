"""The batched engine: runs that share a plant and a time base step in lockstep.

`simulate_batch` takes many scenarios and returns, for each, the `RunResult` that
`fsmc_mj.core.sim.simulate` returns for it alone (equal to 1e-9, in practice to the bit;
tests/test_batch.py). Runs with the same `physics_key` — duration, time step, control
period, integrator, plant, reference and disturbance — form one group; a group is one
`mujoco.batch.Batch` whose simulation ``b`` runs on run ``b``'s own `MjModel`
(``Batch.set_models``; `fsmc_mj.core.period.ManyRuns`), and steps through the same control
period as a single run (`fsmc_mj.core.period.Lockstep`), for the whole group at once: the
controllers with equal `Controller.batch_key` (same law, order α, operator and nominal
model; any per-joint gains) are one stacked controller (`Controller.stack`), each run
keeps its own fault layer, and a run that diverges ends alone while the others go on.

What runs alone (`fsmc_mj.core.sim.simulate`), transparently: a run that no other run
shares a group with, and a run whose controller is not `Controller.batchable` (user
controllers, the template laws, a controller wrapped by ``rho_on: model`` faults; FSMC
with a fractional method other than ``soe``). Each run's recorders are written
exactly what they are written alone (`fsmc_mj.paper` logs its cells this way).
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from fsmc_mj.core import metrics as metrics_mod
from fsmc_mj.core import scenario as sc
from fsmc_mj.core.period import ManyRuns
from fsmc_mj.core.recording import Recorder
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import Scenario
from fsmc_mj.core.sim import prepare, run_lockstep, run_prepared

__all__ = ["physics_key", "simulate_batch"]

#: Scenario sections that may differ between the runs of one group.
_PER_RUN = ("name", "description", "seed", "initial", "controller", "faults", "metrics",
            "divergence", "sensing", "diagnosis")
def physics_key(scenario: Scenario) -> str:
    """What runs of one lockstep group share: everything but the per-run sections.

    Duration, time step, control period and integrator (one time base), the plant
    section and MJCF file (one model structure), the reference and the disturbance
    (evaluated once per period for the group; a noise disturbance also shares its
    seed). Initial state, controller, faults, seed, metrics, divergence limit and
    sensing may differ.
    """
    resolved = scenario.resolved()
    for section in _PER_RUN:
        resolved.pop(section, None)  # ``sensing`` is left out of `resolved` at its default
    resolved["plant_path"] = str(scenario.plant_path)
    if isinstance(scenario.disturbance, sc.NoiseDisturbance):
        resolved["seed"] = scenario.seed
    return json.dumps(resolved, sort_keys=True)


def simulate_batch(scenarios: Sequence[Scenario], nthread: int = 1,
                   recorders: Sequence[Sequence[Recorder]] | None = None) -> list[RunResult]:
    """Run many scenarios, in lockstep where they share a `physics_key`.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Any scenarios, in any order.
    nthread : int
        Threads of each `mujoco.batch.Batch` (1: the caller parallelises over processes).
    recorders : sequence of sequences of Recorder, optional
        Per scenario, its recorders: they are written exactly what ``simulate(scenario,
        recorders)`` writes them.

    Returns
    -------
    list of RunResult
        One per scenario, in their order, each equal to ``simulate(scenario)``. Once a
        signal interrupted a run (SIGINT, or SIGTERM and SIGHUP under
        `fsmc_mj.core.interrupts.handled`), no further run starts: those are
        ``interrupted`` with no sample.

    Raises
    ------
    UserError
        As `fsmc_mj.core.sim.prepare`, for a scenario whose plant or controller cannot be
        built; every one is built before any run starts.
    """
    sinks = list(recorders) if recorders is not None else [()] * len(scenarios)
    if len(sinks) != len(scenarios):
        raise ValueError(f"recorders has {len(sinks)} entries for {len(scenarios)} scenarios")
    groups: dict[str, list[int]] = {}
    for i, scenario in enumerate(scenarios):
        groups.setdefault(physics_key(scenario), []).append(i)
    # Every plant and controller is built before any run starts: a bad one writes nothing.
    setups = [prepare(scenario) for scenario in scenarios]
    results: list[RunResult | None] = [None] * len(scenarios)
    for members in groups.values():
        together = [i for i in members if setups[i].controller.batchable]
        if len(together) < 2:
            together = []
        for i in members:
            if i not in together and not _stopped(results):
                results[i] = run_prepared(setups[i], sinks[i])
        if together and not _stopped(results):
            group = [setups[i] for i in together]
            done = run_lockstep(group, ManyRuns([s.model for s in group], nthread),
                                [sinks[i] for i in together])
            for i, result in zip(together, done, strict=True):
                results[i] = result
    why = _stopped(results)
    for i, result in enumerate(results):
        if result is None:  # a signal ended the runs before this one started
            scenario = scenarios[i]
            results[i] = result = RunResult.empty(setups[i].model.nu, len(scenario.faults),
                                                  scenario.name)
            result.status, result.status_time, result.status_reason = "interrupted", 0.0, why
            result.metrics = metrics_mod.compute(result, scenario)
    return results  # type: ignore[return-value]


def _stopped(results: Sequence[RunResult | None]) -> str:
    """The reason of the first interrupted run, or ``""``: no further run starts then."""
    return next((r.status_reason for r in results if r is not None and r.status == "interrupted"),
                "")


