"""One run of a scenario: `simulate`, and the set-up it is built from (`prepare`).

The run is the control period of `fsmc_mj.core.period` repeated for a single run (an
``MjData``; `fsmc_mj.core.period.OneRun`): measure → controller → fault layer → MuJoCo
step(s) → checks → record. It ends early with status ``diverged`` (non-finite state
or torque, a joint speed above the limit, or any MuJoCo warning:
`fsmc_mj.core.period.divergence`) or ``interrupted`` (Ctrl-C, or SIGTERM and SIGHUP under
`fsmc_mj.core.interrupts.handled`); `simulate` never raises for a run that goes wrong.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco

from fsmc_mj.core import interrupts, provenance
from fsmc_mj.core import metrics as metrics_mod
from fsmc_mj.core.controllers import Controller, make_controller
from fsmc_mj.core.controllers.base import signals_of
from fsmc_mj.core.diagnosed import with_diagnosis
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.faults import label as fault_label
from fsmc_mj.core.faults import with_model_faults
from fsmc_mj.core.period import (
    Controllers,
    Lockstep,
    OneRun,
    Physics,
    drive,
    stepping,
)
from fsmc_mj.core.plant import build_plant
from fsmc_mj.core.recording import Recorder, RunInfo
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import Scenario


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
    # Faults read `rho_on: model` / `both` act on the controller's nominal model; the
    # diagnosis sees the command the controller issues, around both.
    try:
        controller = with_diagnosis(with_model_faults(controller, scenario.faults),
                                    scenario.diagnosis)
    except ValueError as exc:  # a user's controller the diagnosis cannot wrap
        raise UserError(str(exc), file=_where(scenario), key="diagnosis") from None
    return Setup(scenario, model, controller, mjcf_xml)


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
        measured=sc.measured_apart,
        signals=signals_of(setup.controller),
    )


def simulate(
    scenario: Scenario,
    recorders: Sequence[Recorder] = (),
    controller: Controller | None = None,
    keep: bool = True,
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
    keep : bool
        Return every sample (``False``: the samples go to the recorders and the metrics
        only, and memory does not grow with the run's duration; docs/performance.md).

    Returns
    -------
    RunResult
        Sampled once per control period, with ``status`` and ``metrics`` (no samples with
        ``keep=False``).
    """
    return run_prepared(prepare(scenario, controller), recorders, keep)


def run_prepared(setup: Setup, recorders: Sequence[Recorder] = (), keep: bool = True
                 ) -> RunResult:
    """`simulate` of a run already prepared (`prepare`)."""
    return run_lockstep([setup], OneRun(setup.model), [recorders], keep)[0]


class Recording:
    """The recorders of one or more runs, as a context: each run's recorders are started
    on entry (`run_info`) and finished with its result by `finish`; if anything fails
    before, those not finished are aborted (the MCAP log keeps its ``.part`` for
    ``fsmc-mj recover``).

    Parameters
    ----------
    setups : sequence of Setup
        The runs.
    recorders : sequence of sequences of Recorder
        Per run, its recorders (may be empty).
    """

    def __init__(self, setups: Sequence[Setup], recorders: Sequence[Sequence[Recorder]]
                 ) -> None:
        self._setups, self._recorders = setups, recorders
        self._open: list[tuple[int, Recorder]] = []  # started, not yet finished

    def __enter__(self) -> Recording:
        try:
            for i, (setup, recorders) in enumerate(zip(self._setups, self._recorders,
                                                       strict=True)):
                info = run_info(setup) if recorders else None
                for rec in recorders:
                    rec.start(info)
                    self._open.append((i, rec))
        except BaseException:
            self._abort()
            raise
        return self

    def finish(self, results: Sequence[RunResult]) -> None:
        """Finish each run's recorders with its result (signals wait until all are)."""
        with interrupts.held():
            while self._open:
                i, rec = self._open[0]
                rec.finish(results[i])
                self._open.pop(0)

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        if kind is not None:
            self._abort()

    def _abort(self) -> None:
        for _, rec in self._open:
            # An abort that fails too (the disk is still full) must neither hide the
            # first error nor keep the other recorders from closing their files.
            with contextlib.suppress(Exception):
                rec.abort()
        self._open.clear()


def run_lockstep(setups: Sequence[Setup], physics: Physics,
                 recorders: Sequence[Sequence[Recorder]], keep: bool = True
                 ) -> list[RunResult]:
    """Prepared runs that share a time base, in ``physics`` (`fsmc_mj.core.period.OneRun`
    for one, `~fsmc_mj.core.period.ManyRuns` for many), inside
    `fsmc_mj.core.period.stepping`: each run's recorders started, its samples written to
    them as they come, then finished with its result (or aborted, `Recording`). The
    results carry their metrics, computed as the samples come when they are not kept."""
    with stepping(), Recording(setups, recorders) as recording:
        controllers = Controllers([s.controller for s in setups], setups[0].model.nu)
        lockstep = Lockstep([s.scenario for s in setups], [s.model for s in setups], physics,
                            keep=keep, signals=controllers.names)
        lockstep.start()
        online = None if keep else [metrics_mod.Accumulator(s.scenario) for s in setups]
        takers = [[rec.write for rec in recs] + ([] if online is None else [online[i].add])
                  for i, recs in enumerate(recorders)]
        drive(lockstep, controllers, takers)
        results = []
        for i, setup in enumerate(setups):
            result = lockstep.result(i)
            result.metrics = (metrics_mod.compute(result, setup.scenario) if online is None
                              else online[i].metrics(result.status))
            results.append(result)
        recording.finish(results)
    return results
