"""The suite file: controllers × scenarios × seeds, validated before any run.

A suite (docs/benchmark.md) names controllers (each a scenario ``controller:``
section, validated by the scenario's own ``ControllerConfig`` through `load_scenario`),
scenarios (a scenario file, fixed overrides, a tier and the random draws a seed makes),
the seeds, the reference controller and how runs are scored. `load_suite` expands it
into the sweep's `Point`\\ s: one per controller, scenario and seed.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

from pydantic import Field, field_validator, model_validator

from fsmc_mj.benchmark.measures import BenchMetrics
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.metrics import compute, flatten_metrics
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import (
    AtKey,
    ControllerConfig,
    OverrideError,
    Real,
    Strict,
    error_at,
    load_scenario,
    validated,
)
from fsmc_mj.core.yamlfiles import parse_yaml, read_text
from fsmc_mj.sweep import Axis, Point, override, point_of

Tier = Literal["easy", "medium", "hard"]
TIERS: tuple[str, ...] = ("easy", "medium", "hard")
#: The columns of a run's values in the table, in order.
AXES: list[str] = ["controller", "scenario", "tier", "seed"]
#: Seeds `--quick` keeps (the first ones of the suite).
QUICK_SEEDS = 3
#: The metrics reported unless the suite lists its own (columns of the run table).
DEFAULT_METRICS: tuple[str, ...] = (
    "norm.iae", "norm.ise", "norm.itae", "norm.max_steady_error", "norm.recovery_time",
    "norm.peak_error", "arm.effort", "arm.tv_per_s", "arm.hf_power_share",
    "arm.time_at_torque_limit",
)
#: The name of a controller's active-FTC entry is its own with this suffix
#: (``compare_active: true``).
ACTIVE_SUFFIX = "-ftc"


class SuiteScenario(Strict):
    """One scenario of a suite: the file (relative to the suite file), fixed overrides,
    its tier, and ``random``: sweep random axes each seed draws once."""

    file: str = Field(min_length=1)
    overrides: dict[str, Any] = Field(default_factory=dict)
    tier: Tier
    random: list[Axis] = Field(default_factory=list)

    @field_validator("random")
    @classmethod
    def _random_only(cls, v: list[Axis]) -> list[Axis]:
        for axis in v:
            if not axis.is_random:
                raise ValueError(f"{axis.key}: a random draw needs a distribution "
                                 "(uniform, loguniform, normal or choice)")
        return v


class Recovery(Strict):
    """How recovery after a fault onset is scored: ``band`` (rad), ``dwell`` (s) the
    error must stay inside it, ``window`` (s) after the onset the peak is taken in."""

    band: Real = Field(default=0.05, gt=0.0)
    dwell: Real = Field(default=0.5, gt=0.0)
    window: Real = Field(default=1.0, gt=0.0)


class Tuning(Strict):
    """An equal tuning budget for every controller: ``trials`` Optuna trials each, on
    ``seeds`` kept apart from the evaluation seeds; ``space`` gives, per controller, the
    keys of its section searched and their ``[low, high]`` ranges (log-uniform)."""

    trials: int = Field(ge=1, le=1000)
    seeds: list[int] = Field(min_length=1)
    sampler_seed: int = Field(default=0, ge=0)
    space: dict[str, dict[str, list[Real]]]

    @field_validator("space")
    @classmethod
    def _ranges(cls, v: dict[str, dict[str, list[float]]]) -> dict[str, dict[str, list[float]]]:
        for controller, keys in v.items():
            if not keys:
                raise ValueError(f"{controller}: give at least one key to search")
            for key, bounds in keys.items():
                if len(bounds) != 2:
                    raise ValueError(f"{controller}.{key}: a range is [low, high]")
                low, high = bounds
                if not 0 < low < high:
                    raise ValueError(f"{controller}.{key}: need 0 < low < high, got "
                                     f"[{low}, {high}]")
        return v


class DiagnosisCalibration(Strict):
    """Fixed detection thresholds set on fault-free runs under ``seeds`` (kept apart from
    the evaluation seeds) for a false-alarm rate of ``false_alarm_rate`` alarms per
    second over the arm (`fsmc_mj.benchmark.calibration`)."""

    seeds: list[int] = Field(min_length=1)
    false_alarm_rate: Real = Field(default=0.01, gt=0.0)


class SuiteSpec(Strict):
    """The validated content of a suite file."""

    description: str = ""
    controllers: dict[str, dict[str, Any]] = Field(min_length=2)
    scenarios: dict[str, SuiteScenario] = Field(min_length=1)
    seeds: list[int] | int = 20
    reference: str
    primary: str = "norm.iae"
    metrics: list[str] = Field(default_factory=lambda: list(DEFAULT_METRICS), min_length=1)
    #: A run fails when it diverged or its steady-state ‖e‖ exceeds this, rad.
    failure_bound: Real = Field(default=1.0, gt=0.0)
    recovery: Recovery = Recovery()
    #: Resamples of each bootstrap interval, and the seed of their generator.
    bootstrap_resamples: int = Field(default=2000, ge=100, le=100_000)
    stats_seed: int = Field(default=0, ge=0)
    tuning: Tuning | None = None
    #: A scenario ``diagnosis:`` section every run gets (docs/diagnosis.md).
    diagnosis: dict[str, Any] | None = None
    #: Each controller runs twice, passive and active (``diagnosis.active``), as two
    #: entries: its name and its name with `ACTIVE_SUFFIX`.
    compare_active: bool = False
    diagnosis_calibration: DiagnosisCalibration | None = None

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v: list[int] | int) -> list[int] | int:
        if isinstance(v, int) and not 1 <= v <= 10_000:
            raise ValueError(f"a seed count must be from 1 to 10000, got {v}")
        if isinstance(v, list) and (not v or len(set(v)) != len(v) or min(v) < 0):
            raise ValueError("seeds must be distinct integers ≥ 0, at least one")
        return v

    @field_validator("controllers")
    @classmethod
    def _sections(cls, v: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for name, section in v.items():
            if "kind" not in section:
                raise ValueError(f"{name}: a controller needs a kind")
        return v

    @model_validator(mode="after")
    def _known_reference(self) -> SuiteSpec:
        if self.reference not in self.controllers:
            raise AtKey(("reference",), f"{self.reference!r} is not one of the controllers "
                        f"({', '.join(self.controllers)})")
        return self

    @model_validator(mode="after")
    def _equal_budget(self) -> SuiteSpec:
        if self.tuning is None:
            return self
        if set(self.tuning.space) != set(self.controllers):
            raise AtKey(("tuning", "space"), "every controller gets the same budget: give "
                        f"a space for each of {', '.join(self.controllers)}, no other")
        shared = sorted(set(self.tuning.seeds) & set(self.seed_list))
        if shared:
            raise AtKey(("tuning", "seeds"), f"seeds {shared} are evaluation seeds too: "
                        "tune on seeds kept apart")
        return self

    @model_validator(mode="after")
    def _comparison(self) -> SuiteSpec:
        if not self.compare_active:
            return self
        if self.diagnosis is None:
            raise AtKey(("compare_active",), "comparing passive and active FTC needs a "
                        "diagnosis: section")
        if "active" in self.diagnosis:
            raise AtKey(("diagnosis", "active"), "compare_active runs every controller "
                        "passive and active: drop this key")
        for name in self.controllers:
            passive = name.removesuffix(ACTIVE_SUFFIX)
            if passive != name and passive in self.controllers:
                raise AtKey(("controllers", name), f"{name!r} is the name of the active "
                            f"entry of {passive!r}: rename it")
        return self

    @model_validator(mode="after")
    def _calibration(self) -> SuiteSpec:
        cal = self.diagnosis_calibration
        if cal is None:
            return self
        if self.diagnosis is None:
            raise AtKey(("diagnosis_calibration",), "calibrating thresholds needs a "
                        "diagnosis: section")
        if self.diagnosis.get("detector", "threshold") != "threshold":
            raise AtKey(("diagnosis", "detector"), "the calibration sets a fixed threshold: "
                        "use detector: threshold")
        if self.diagnosis.get("active"):
            raise AtKey(("diagnosis", "active"), "the calibration's ROC reads passive runs: "
                        "use compare_active for the active ones")
        for key in ("threshold", "slope"):
            if key in self.diagnosis:
                raise AtKey(("diagnosis", key), "diagnosis_calibration sets the fixed "
                            "threshold: drop this key")
        shared = sorted(set(cal.seeds) & set(self.seed_list))
        if shared:
            raise AtKey(("diagnosis_calibration", "seeds"), f"seeds {shared} are evaluation "
                        "seeds too: calibrate on seeds kept apart")
        return self

    def variants(self, controller: str) -> list[tuple[str, bool | None]]:
        """The leaderboard entries of ``controller``: (name, ``diagnosis.active``), the
        active flag None where the suite does not set it."""
        if not self.compare_active:
            return [(controller, None)]
        return [(controller, False), (controller + ACTIVE_SUFFIX, True)]

    @property
    def entries(self) -> dict[str, str]:
        """The leaderboard's entries in order, each with its controller."""
        return {name: c for c in self.controllers for name, _ in self.variants(c)}

    @property
    def reported(self) -> list[str]:
        """The metrics the report gives: the primary one first."""
        return [self.primary, *(m for m in self.metrics if m != self.primary)]

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)


@dataclass(frozen=True)
class Suite:
    """A loaded suite: its file, spec, SHA-256 (of the file's bytes), every run, the
    evaluation seeds and the file's line index (to locate a mistake)."""

    path: Path
    spec: SuiteSpec
    sha: str
    points: list[Point]
    seeds: list[int]
    index: dict = dataclasses.field(repr=False, compare=False, default_factory=dict)
    #: The controllers' sections the points run (the suite's or the tuned ones).
    controllers: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    #: The ``diagnosis:`` section every run gets: the suite's, with the calibrated
    #: thresholds once `fsmc_mj.benchmark.calibration.calibrate` has set them.
    diagnosis: dict[str, Any] | None = None

    def expand(self, controllers: dict[str, dict[str, Any]], seeds: list[int],
               tag: dict[str, Any] | None = None, blame: tuple[Any, ...] | None = None,
               healthy: bool = False) -> list[Point]:
        """The runs of ``controllers`` × the scenarios × ``seeds``, as `Point` objects whose
        values are ``tag`` (e.g. a tuning trial) and `AXES`; with the suite's
        ``diagnosis:`` every run gets that section, and with ``compare_active`` each
        controller gives its two entries (`SuiteSpec.variants`) on the same draws. A
        controller the scenario refuses is blamed on ``blame`` (default: the suite's
        controller). ``healthy``: every scenario without its faults (``faults: []``, no
        draw of a ``faults`` key), each controller once, passive: the calibration runs.

        Raises
        ------
        UserError
            Located in the suite file: a scenario's overrides or draws, the
            ``diagnosis:`` section, or a controller the scenario's ``controller:``
            section refuses.
        """
        file, index = str(self.path), self.index
        points: list[Point] = []
        for sname, entry in self.spec.scenarios.items():
            base = (self.path.parent / entry.file).resolve()
            fixed = [override(k, v) for k, v in entry.overrides.items()]
            if healthy:
                fixed.append("faults=[]")
                entry = entry.model_copy(update={"random": [
                    a for a in entry.random if not a.key.startswith("faults")]})
            try:
                model = load_scenario(base, fixed).resolved()["controller"]["model"]
            except UserError as exc:
                if exc.file is None or isinstance(exc, OverrideError):  # the overrides'
                    raise _located(exc, f"scenario {sname}", file, index,
                                   ("scenarios", sname, "overrides")) from None
                # The scenario file itself: its own place is named.
                raise error_at(f"scenario {sname}: {exc}", file, index,
                               ("scenarios", sname, "file")) from None
            for cname, section in controllers.items():
                keep = "model" not in section and _takes_model(section["kind"])
                controller = {**section, "model": model} if keep else section
                variants = [(cname, False)] if healthy else self.spec.variants(cname)
                for ename, active in variants:
                    points += self._runs(base, entry, fixed, ename, controller, active,
                                         seeds, tag, blame or ("controllers", cname), sname)
        return points

    def _runs(self, base: Path, entry: SuiteScenario, fixed: list[str], name: str,
              controller: dict[str, Any], active: bool | None, seeds: list[int],
              tag: dict[str, Any] | None, blame: tuple[Any, ...], sname: str) -> list[Point]:
        """The runs of one leaderboard entry on one scenario, a point per seed."""
        diagnosis = self.diagnosis
        if diagnosis is not None and active is not None:
            diagnosis = {**diagnosis, "active": active}
        given = [] if diagnosis is None else [override("diagnosis", diagnosis)]
        points = []
        for seed in seeds:
            draws = {a.key: a.sample(1, seed)[0] for a in entry.random}
            overrides = [*fixed, override("controller", controller), *given, f"seed={seed}",
                         *(override(k, v) for k, v in draws.items()),
                         f"name={sname}-{name}-{seed}"]
            try:
                scenario = load_scenario(base, overrides)
            except UserError as exc:
                key = exc.key or ""
                # The draw to blame: at the key the error names, among the arguments an
                # OverrideError blames, or the override a path error quotes.
                blamed = getattr(exc, "overrides", ())
                culprit = next((k for k in draws if key.startswith(k)
                                or exc.message.startswith(f"--set {k}:")
                                or any(o.startswith(f"{k}=") for o in blamed)), None)
                loc = (("scenarios", sname, "random") if culprit
                       else ("diagnosis",) if given and key.startswith("diagnosis")
                       else blame)
                raise _located(exc, f"controller {name} on scenario {sname}, seed {seed}",
                               str(self.path), self.index, loc) from None
            values = {**(tag or {}), "controller": name, "scenario": sname,
                      "tier": entry.tier, "seed": seed}
            points.append(point_of(values, overrides, scenario))
        return points


def _takes_model(kind: Any) -> bool:
    """Whether the controller ``kind`` of the scenario's ``ControllerConfig`` union has a
    ``model`` key (an unknown kind: True, and the scenario's validation names it)."""
    members = get_args(get_args(ControllerConfig)[0])
    for config in members:
        if kind in get_args(config.model_fields["kind"].annotation):
            return "model" in config.model_fields
    return True


def _located(exc: UserError, what: str, file: str, index: dict, loc: tuple[Any, ...]
             ) -> UserError:
    named = isinstance(exc, OverrideError) and exc.names_key  # its message names the key
    key = f"{exc.key}: " if exc.key and not named else ""
    return error_at(f"{what}: {key}{exc.message}", file, index, loc)


def load_suite(path: str | Path, quick: bool = False,
               controllers: dict[str, dict[str, Any]] | None = None) -> Suite:
    """Read and validate a suite file and every run it expands to.

    Parameters
    ----------
    path : str or Path
        The suite YAML file; scenario files resolve relative to it.
    quick : bool
        Keep only the first `QUICK_SEEDS` seeds (a smoke run of the same suite).
    controllers : dict, optional
        Sections that replace the suite's ``controllers`` (the tuned ones,
        `fsmc_mj.benchmark.tune`).

    Returns
    -------
    Suite

    Raises
    ------
    UserError
        Naming the file, key and line of the first mistake: in the suite, in a
        scenario's overrides or draws, or a controller that the scenario's
        ``controller:`` section refuses.
    """
    path = Path(path)
    file = str(path)
    raw = read_text(path)
    data, index = parse_yaml(raw, file)
    if not isinstance(data, dict):
        raise UserError("a suite must be a mapping of keys", file=file)
    spec = validated(SuiteSpec, data, index, file)
    seeds = spec.seed_list[:QUICK_SEEDS] if quick else spec.seed_list
    for sname, entry in spec.scenarios.items():
        if not (path.parent / entry.file).resolve().is_file():
            raise error_at(f"no such scenario file {str((path.parent / entry.file).resolve())!r}",
                           file, index, ("scenarios", sname, "file"))
    sections = spec.controllers if controllers is None else controllers
    suite = Suite(path, spec, hashlib.sha256(raw.encode()).hexdigest(), [], seeds, index,
                  sections, spec.diagnosis)
    points = suite.expand(sections, seeds)
    if spec.diagnosis_calibration is not None:  # the calibration runs, before any run
        suite.expand(sections, spec.diagnosis_calibration.seeds[:1], healthy=True,
                     blame=("diagnosis_calibration",))
    _check_metrics(spec, points, file, index)
    if spec.tuning is not None:  # both ends of every range, before any run
        for name, keys in spec.tuning.space.items():
            for end in (0, 1):
                section = {**spec.controllers[name], **{k: b[end] for k, b in keys.items()}}
                suite.expand({name: section}, spec.tuning.seeds[:1],
                             blame=("tuning", "space", name))
    return dataclasses.replace(suite, points=points)


def _check_metrics(spec: SuiteSpec, points: list[Point], file: str, index: dict) -> None:
    """A located `UserError` for a reported metric that a scenario's runs do not have.
    A run's columns are those of a run of no sample (their names do not depend on the
    values)."""
    seen: set[str] = set()
    for point in points:
        name = point.values["scenario"]
        if name in seen:
            continue
        seen.add(name)
        scenario = point.scenario
        empty = RunResult.empty(len(scenario.joint_names), len(scenario.faults))
        extra = BenchMetrics(spec.recovery.band, spec.recovery.dwell, spec.recovery.window)
        columns = [*flatten_metrics(compute(empty, scenario)), *extra(point, empty)]
        for metric in spec.reported:
            if metric in columns:
                continue
            close = difflib.get_close_matches(metric, columns, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            loc = ("primary",) if metric == spec.primary else ("metrics",
                                                               spec.metrics.index(metric))
            raise error_at(f"no metric {metric!r} for scenario {name}{hint}", file, index, loc)
