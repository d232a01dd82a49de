"""The paper's experiments side by side with the paper's numbers.

Table 1 (constant gain faults, sinusoid references), Table 2 (constant deviation
faults, step references) and the two hardware extremes (Figs. 6, 7), each under
SMC, FSMC and the PD baseline, in one of three profiles:

- ``literal``: every value the paper states, every omitted value at the default
  documented in docs/reproduction.md (the scenario files as they are);
- ``calibrated``: the omitted values fitted to Tables 1 and 2 by
  ``fsmc-mj calibrate`` and stored in scenarios/paper/profiles/calibrated.yaml;
- ``template``: the textbook example the paper's model comes from
  (docs/paper-origin.md): its bound-based SMC, the same law with the
  paper's fractional terms as the FSMC, its gravity sign, initial state and
  0.8-scaled nominal model (scenarios/paper/profiles/template.yaml).

Every profile runs under a fault-model `Reading` (where ρ and T_off enter, how
"CGF x %" maps to ρ); its default is the paper's text, and ``--reading NAME``
picks one of `READINGS` (docs/reproduction.md "Fault-model readings").

A profile is named (``literal`` or a file in scenarios/paper/profiles/) or given as
the path of a profile file (what ``fsmc-mj calibrate --out`` writes).

The paper's values and the tolerances of ``--check`` live in
scenarios/paper/check/expected.yaml. Data flows one way: cells → runs (`simulate`) →
`build_report` (tables, claims) → `check` / writers / figures.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import multiprocessing
import os
import re
import shutil
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, PrivateAttr

from fsmc_mj import metrics, shipped
from fsmc_mj.errors import UserError
from fsmc_mj.io import json_text, write_atomic
from fsmc_mj.result import RunResult
from fsmc_mj.scenario import (
    NAME_MAX,
    NAME_PATTERN,
    M,
    OffsetOn,
    OverrideError,
    RhoOn,
    Strict,
    error_at,
    line_index,
    name_from_file,
    parse_yaml,
    read_text,
    validated,
)

CONTROLLERS: tuple[str, ...] = ("smc", "fsmc", "pd")
LABELS = {"smc": "SMC", "fsmc": "FSMC", "pd": "PD"}

#: Table → column → scenario file stem in scenarios/paper/.
EXPERIMENTS: dict[str, dict[str, str]] = {
    "table1": {"CGF60": "cgf_60", "CGF40": "cgf_40", "CGF20": "cgf_20"},
    "table2": {"CDF50": "cdf_50", "CDF100": "cdf_100", "CDF200": "cdf_200", "CDF300": "cdf_300"},
    "hardware": {"GAIN80": "hw_gain_80", "OFFSET300": "hw_offset_300"},
}
#: Metrics shown for the hardware extremes (Figs. 6, 7: ripple of the control output).
HARDWARE_METRICS = ("tv_per_s", "hf_power_share", "peak_torque", "max_steady_error")
#: Override groups of a profile: every cell, step-reference cells (Table 2),
#: sinusoid-reference cells (Table 1 and the hardware extremes), one controller.
GROUPS = ("all", "step", "sinusoid", *CONTROLLERS)
#: The kind of the two fault entries of each experiment's scenario file.
FAULT_KINDS: dict[str, Literal["gain", "offset"]] = {
    "CGF60": "gain", "CGF40": "gain", "CGF20": "gain", "GAIN80": "gain",
    "CDF50": "offset", "CDF100": "offset", "CDF200": "offset", "CDF300": "offset",
    "OFFSET300": "offset",
}
#: The files `write_outputs` writes into the report folder.
REPORT_FILES = ("report.md", "report.json", "cells.csv")
#: The PNG files `fsmc_mj.figures.write_figures` writes there (Figs. 3, 4, 6, 7).
FIGURE_FILES = ("fig3_cgf_errors.png", "fig4_cdf_errors.png", "fig6_gain80_torque.png",
                "fig7_offset300_torque.png")
#: The file that marks a log folder as written by `run_replacing_logs` (written last).
LOG_MARKER = ".fsmc-mj-paper-logs"


def paper_dir() -> Path:
    """scenarios/paper, where `fsmc_mj.shipped` finds the shipped files."""
    return shipped.path("scenarios", "paper")


# ------------------------------------------------------------------ data files


JointValues = dict[Literal["joint1", "joint2"], float]


class LooserCell(Strict):
    """A cell held to a looser tolerance, and why."""

    cell: str = Field(pattern=r"^table[12]\.\w+\.(SMC|FSMC)\.joint[12]$")
    tolerance: float = Field(gt=1.0)
    reason: str = Field(min_length=10)


class Expected(Strict):
    """scenarios/paper/check/expected.yaml: the paper's values and the check's tolerances."""

    metric: dict[Literal["table1", "table2"], str]
    tolerance: float = Field(gt=1.0)
    table1: dict[str, dict[Literal["SMC", "FSMC"], JointValues]]
    table2: dict[str, dict[Literal["SMC", "FSMC"], JointValues]]
    exceptions: list[LooserCell] = Field(default_factory=list)

    def paper(self, table: str, column: str, label: str, joint: str) -> float | None:
        values = getattr(self, table, {}) if table in ("table1", "table2") else {}
        return values.get(column, {}).get(label, {}).get(joint)

    def log_ratio(self, ours: float, table: str, column: str, label: str,
                  joint: str) -> float | None:
        """ln(ours / paper) of one cell and joint; None when the two cannot be compared
        (no paper value, or ours missing, not finite or not positive)."""
        target = self.paper(table, column, label, joint)
        if not target or not math.isfinite(ours) or ours <= 0:
            return None
        return math.log(ours / target)

    def tolerance_of(self, cell: str) -> float:
        return next((x.tolerance for x in self.exceptions if x.cell == cell), self.tolerance)


class Reading(Strict):
    """A fault-model reading of the paper (docs/reproduction.md "Fault-model readings").

    ``rho_on``: where a gain fault's ρ enters (``applied`` torque — the paper's text
    —, the controller's nominal ``model``, or ``both``); ``offset_on``: where T_off
    enters (``applied``: ρ u + T_off, the paper's text; ``command``: ρ (u + T_off));
    ``cgf``: "CGF x %" read as a ``loss`` (ρ = 1 − x, the scenario files) or as the
    ``remaining`` gain (ρ = x). The defaults are the paper's text (docs/reproduction.md).
    """

    rho_on: RhoOn = "applied"
    offset_on: OffsetOn = "applied"
    cgf: Literal["loss", "remaining"] = "loss"


#: The named readings `--reading` and `--compare-readings` know, default first.
READINGS: dict[str, Reading] = {
    "paper_text": Reading(),
    "rho_model": Reading(rho_on="model"),
    "rho_both": Reading(rho_on="both"),
    "offset_command": Reading(offset_on="command"),
    "cgf_remaining": Reading(cgf="remaining"),
    "cgf_remaining+rho_model": Reading(cgf="remaining", rho_on="model"),
    "cgf_remaining+rho_both": Reading(cgf="remaining", rho_on="both"),
}


def reading_named(name: str) -> Reading:
    """The `READINGS` entry ``name``; `UserError` naming the choices otherwise."""
    if name not in READINGS:
        raise UserError(f"--reading: unknown reading {name!r} "
                        f"(expected one of {', '.join(READINGS)})")
    return READINGS[name]


def reading_name(reading: Reading) -> str:
    """The `READINGS` name of ``reading`` (every combination of values has none)."""
    return next((n for n, r in READINGS.items() if r == reading), json.dumps(
        reading.model_dump()))


def profile_label(profile: Profile) -> str:
    """``NAME``, or ``NAME.READING`` when the profile runs under another reading than
    the paper's text: the name of its study files and generated doc sections."""
    name = reading_name(profile.reading)
    return profile.name if name == "paper_text" else f"{profile.name}.{name}"


class Profile(Strict):
    """A reproduction profile: scenario overrides per group (`GROUPS`) and a `Reading`.

    ``name`` follows the rule of scenario names (it names the report folder and the
    study files); a profile file without one is named after the file.
    """

    name: str = Field(min_length=1, max_length=NAME_MAX, pattern=NAME_PATTERN)
    description: str = ""
    overrides: dict[Literal["all", "step", "sinusoid", "smc", "fsmc", "pd"],
                    dict[str, Any]] = Field(default_factory=dict)
    reading: Reading = Reading()
    #: Where each override comes from (paper equation or the textbook example).
    sources: dict[str, str] = Field(default_factory=dict)
    #: Provenance of a fitted profile (command, objective, fitted and held-out cells).
    fit: dict[str, Any] = Field(default_factory=dict)
    #: Loaded by name from the shipped files (or ``literal``): only such a profile
    #: writes generated sections of docs/reproduction.md (`write_profile_section`).
    _shipped: bool = PrivateAttr(default=False)


def _read(model: type[M], path: Path, defaults: dict[str, Any] | None = None) -> M:
    """A data file of the paper application, read and validated like a scenario file
    (``defaults`` fill keys the file leaves out)."""
    data, index = parse_yaml(read_text(path), str(path))
    if isinstance(data, dict) and defaults:
        data = {**defaults, **data}
    return validated(model, data, index, str(path))


def load_expected(path: Path | None = None) -> Expected:
    path = path or paper_dir() / "check" / "expected.yaml"
    return _read(Expected, path)


def profile_names() -> list[str]:
    """``literal`` and the name of every shipped profile file."""
    return ["literal", *(e.name for e in shipped.entries("profile"))]


def load_profile(name: str, directory: Path | None = None) -> Profile:
    """A profile by name or path: ``literal`` (no overrides); a profile file at the path
    ``name``; else the shipped profile ``name`` (``calibrated``: written by ``fsmc-mj
    calibrate``; ``template``: hand-written), or ``NAME.yaml`` in ``directory``."""
    if name == "literal":
        literal = Profile(
            name="literal",
            description="every value the paper states; omitted values at the documented "
            "defaults (docs/reproduction.md)",
        )
        literal._shipped = True
        return literal
    if directory is not None:
        path = directory / f"{name}.yaml"
        if not path.is_file():
            hint = ": run `fsmc-mj calibrate` first" if name == "calibrated" else ""
            raise UserError(f"profile file missing{hint}", file=str(path))
    else:
        try:
            given = Path(name) if Path(name).is_file() else None
        except (OSError, ValueError):  # too long for the OS, a NUL byte: not a file
            given = None
        found = given or shipped.find(name, "profile")
        if found is None:
            raise UserError(f"unknown profile {name!r} (expected a profile file or one of "
                            f"{', '.join(profile_names())})")
        path = found
    profile = _read(Profile, path, {"name": name_from_file(path)})
    _check_overrides(profile, path)
    profile._shipped = directory is None and given is None
    return profile


def _check_overrides(profile: Profile, path: Path) -> None:
    """Validate every cell under the profile; a mistake in one of its overrides is
    blamed on the line of the profile file that sets it, not on the scenario file."""
    from fsmc_mj.scenario import load_scenario

    for cell in all_cells():
        try:
            load_scenario(paper_dir() / f"{cell.scenario}.yaml", cell_overrides(cell, profile))
        except OverrideError as exc:
            # The group applied last wins, as in `cell_overrides`.
            culprits = {text.partition("=")[0] for text in exc.overrides}
            setters = [(group, key) for group in reversed(cell_groups(cell))
                       for key in profile.overrides.get(group, {}) if key in culprits]
            if not setters:
                raise
            index = line_index(path.read_text(), str(path))
            raise error_at(exc.message, str(path), index, ("overrides", *setters[0])) from None


# ---------------------------------------------------------------------- cells


@dataclass(frozen=True)
class Cell:
    """One run of the suite: a paper experiment under one controller."""

    table: str
    column: str
    controller: str

    @property
    def scenario(self) -> str:
        return EXPERIMENTS[self.table][self.column]

    @property
    def label(self) -> str:
        return LABELS[self.controller]

    @property
    def key(self) -> str:
        return f"{self.table}.{self.column}.{self.label}"


def all_cells(controllers: Sequence[str] = CONTROLLERS) -> list[Cell]:
    return [
        Cell(table, column, ctrl)
        for table, columns in EXPERIMENTS.items()
        for column in columns
        for ctrl in controllers
    ]


def reading_overrides(cell: Cell, reading: Reading) -> list[str]:
    """``KEY=VALUE`` overrides that put ``reading`` into the cell's two fault entries
    (none for the default reading: the scenario files are the paper's text)."""
    out = []
    kind = FAULT_KINDS[cell.column]
    for i in range(2):
        if kind == "gain" and reading.rho_on != "applied":
            out.append(f"faults.{i}.rho_on={reading.rho_on}")
        if kind == "offset" and reading.offset_on != "applied":
            out.append(f"faults.{i}.offset_on={reading.offset_on}")
        if cell.column.startswith("CGF") and reading.cgf == "remaining":
            out.append(f"faults.{i}.value={int(cell.column.removeprefix('CGF')) / 100}")
    return out


def cell_groups(cell: Cell) -> tuple[str, str, str]:
    """The profile groups (`GROUPS`) that apply to the cell, in the order applied."""
    return ("all", "step" if cell.table == "table2" else "sinusoid", cell.controller)


def cell_overrides(cell: Cell, profile: Profile) -> list[str]:
    """``KEY=VALUE`` overrides that turn the cell's scenario file into the cell."""
    out = [f"controller.kind={cell.controller}"]
    for group in cell_groups(cell):
        out += [f"{k}={json.dumps(v)}" for k, v in profile.overrides.get(group, {}).items()]
    return out + reading_overrides(cell, profile.reading)


@dataclass
class CellRun:
    cell: Cell
    result: RunResult
    log: str | None


def _run_cells(args: tuple[list[tuple[Cell, list[str]]], str, str | None, bool]
               ) -> list[CellRun]:
    """One job: cells that share a time base, plant and reference run in lockstep
    (`fsmc_mj.batch.simulate_batch`), each with its own log."""
    from fsmc_mj.batch import simulate_batch
    from fsmc_mj.recorders.mcap_log import McapRecorder
    from fsmc_mj.scenario import load_scenario

    cells, directory, log_dir, ros2 = args
    scenarios = [load_scenario(Path(directory) / f"{cell.scenario}.yaml", overrides)
                 for cell, overrides in cells]
    recorders = [[McapRecorder(Path(log_dir), ros2=ros2)] if log_dir else [] for _ in cells]
    results = simulate_batch(scenarios, recorders=recorders)
    return [CellRun(cell, result, str(recs[0].path) if recs else None)
            for (cell, _), result, recs in zip(cells, results, recorders, strict=True)]


def _jobs(keys: Sequence[str], samples: Sequence[int], workers: int) -> list[list[int]]:
    """Cells cut into jobs for ``workers`` processes, as lists of cell indices.

    Cells of one physics key (`fsmc_mj.batch.physics_key`) run together in lockstep: a
    period costs about the same for few runs as for many, so a key is one job, and the
    largest job (in samples) is halved only while there are fewer jobs than workers.
    The largest come first.
    """
    by_key: dict[str, list[int]] = {}
    for i, key in enumerate(keys):
        by_key.setdefault(key, []).append(i)
    jobs = list(by_key.values())

    def work(job: list[int]) -> int:
        return sum(samples[i] for i in job)

    while len(jobs) < workers:
        largest = max(jobs, key=work)
        if len(largest) < 2:
            break
        jobs.remove(largest)
        half = len(largest) // 2
        jobs += [largest[:half], largest[half:]]
    return sorted(jobs, key=work, reverse=True)


def run_cells(
    cells: Sequence[Cell],
    profile: Profile,
    *,
    workers: int | None = None,
    log_dir: Path | None = None,
    progress: Callable[[Iterable[CellRun], int], Iterable[CellRun]] | None = None,
    directory: Path | None = None,
    extra: Callable[[Cell], list[str]] | None = None,
    ros2: bool = False,
) -> list[CellRun]:
    """Run cells in parallel over ``workers`` processes (default: all cores), those that
    share a physics key in lockstep (`_jobs`).

    ``extra(cell)`` adds overrides after the profile's (the sensitivity studies).
    ``ros2`` writes the logs into ``log_dir`` in the all-ROS 2 flavour.
    Results do not depend on the worker count: every run is independent and
    deterministic, alone or in lockstep. Returned in the order of ``cells``.
    """
    from fsmc_mj.batch import physics_key
    from fsmc_mj.scenario import load_scenario

    directory = directory or paper_dir()
    given = [(c, cell_overrides(c, profile) + (extra(c) if extra else [])) for c in cells]
    # Validate every cell before starting any, so bad overrides write nothing.
    scenarios = [load_scenario(directory / f"{cell.scenario}.yaml", overrides)
                 for cell, overrides in given]
    workers = max(1, min(workers or os.cpu_count() or 1, len(given)))
    indices = _jobs([physics_key(s) for s in scenarios], [s.n_samples for s in scenarios],
                    workers)
    jobs = [([given[i] for i in job], str(directory), str(log_dir) if log_dir else None, ros2)
            for job in indices]
    runs: list[CellRun | None] = [None] * len(given)

    def placed(done: Iterable[list[CellRun]]) -> Iterable[CellRun]:
        for job, job_runs in zip(indices, done, strict=True):
            for i, run in zip(job, job_runs, strict=True):
                runs[i] = run
                yield run

    if workers == 1:
        done = placed(map(_run_cells, jobs))
        for _ in progress(done, len(given)) if progress else done:
            pass
    else:
        context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            done = placed(pool.map(_run_cells, jobs))
            for _ in progress(done, len(given)) if progress else done:
                pass
    return runs  # type: ignore[return-value]


def _written_by_paper(log_dir: Path) -> bool:
    """Whether ``log_dir`` holds a paper run's logs: it has `LOG_MARKER`, or (written before
    the marker existed) nothing but logs named as the suite names them, ``CELL-STAMP.mcap``
    (a sweep's have the run id between: ``cgf_40-0317ca4d4cd4-STAMP.mcap``)."""
    if (log_dir / LOG_MARKER).is_file():
        return True
    cells = "|".join(sorted({s for row in EXPERIMENTS.values() for s in row.values()}))
    log = re.compile(rf"(?:{cells})-\d{{8}}T\d{{6}}_\d{{6}}(?:-\d+)?\.mcap(?:\.part)?")
    entries = list(log_dir.iterdir())
    return bool(entries) and all(e.is_file() and log.fullmatch(e.name) for e in entries)


def run_replacing_logs(cells: Sequence[Cell], profile: Profile, log_dir: Path,
                       **kwargs: Any) -> list[CellRun]:
    """`run_cells` with one log per cell in ``log_dir``, replacing the logs there.

    The new logs are written into a temporary sibling folder, which is renamed to
    ``log_dir`` only once every cell has finished (the previous folder is removed then).
    A run that fails or is interrupted (`KeyboardInterrupt`, also raised when a cell
    reports ``interrupted``) removes the temporary folder and leaves ``log_dir`` as it was;
    the folders of a killed run are removed by the next (`_fresh_dir`).

    Raises
    ------
    UserError
        ``log_dir`` exists and was not written by a paper run (`_written_by_paper`): its
        files stay.
    """
    if log_dir.exists() and not _written_by_paper(log_dir):
        raise UserError(f"is not a log folder of `fsmc-mj paper` (it has no {LOG_MARKER}), "
                        "which the run would replace: give another --out", file=str(log_dir))
    tmp = _fresh_dir(log_dir.parent, f".{log_dir.name}-new-")
    try:
        runs = run_cells(cells, profile, log_dir=tmp, **kwargs)
        if any(r.result.status == "interrupted" for r in runs):
            raise KeyboardInterrupt
        write_atomic(tmp / LOG_MARKER, "Logs of `fsmc-mj paper`: its next run into the "
                     "parent folder replaces this folder.\n")
        _swap_in(tmp, log_dir)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # gone already after the swap
    for r in runs:
        r.log = str(log_dir / Path(r.log).name) if r.log else None
    return runs


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def _fresh_dir(parent: Path, prefix: str) -> Path:
    """A new folder ``parent/PREFIX PID-N`` of this process (mode as `Path.mkdir`, under
    the umask), after removing the ``PREFIX PID-N`` folders of processes no longer alive
    (a killed run's); those of running processes (a run beside this one) stay."""
    for old in parent.glob(f"{prefix}*-*"):
        pid = old.name.removeprefix(prefix).partition("-")[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
    for counter in itertools.count():
        path = parent / f"{prefix}{os.getpid()}-{counter}"
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise AssertionError("unreachable")


def _swap_in(new: Path, target: Path) -> None:
    """Rename folder ``new`` to ``target``: a previous ``target`` is moved aside first
    (a rename cannot replace a folder that has files), put back if the rename fails,
    and removed once ``new`` is in place."""
    aside = _fresh_dir(target.parent, f".{target.name}-old-")
    try:
        if target.exists():
            os.replace(target, aside / target.name)
        try:
            os.replace(new, target)
        except OSError:
            if (aside / target.name).exists():
                os.replace(aside / target.name, target)
            raise
    finally:
        shutil.rmtree(aside, ignore_errors=True)


# --------------------------------------------------------------------- report


def _value(x: float) -> float | None:
    """A metric for the report: None when missing or NaN; ±inf kept (a band never
    reached), shown as ``inf`` in the tables and ``"inf"`` in the JSON (`fsmc_mj.io.json_text`)."""
    return None if x is None or math.isnan(x) else float(x)


def _finite(x: float | None) -> float | None:
    # A claim compares values only: an infinite one holds no claim, as a missing one.
    return x if x is not None and math.isfinite(x) else None


def _ratio(ours: float | None, paper: float | None) -> float | None:
    if ours is None or paper is None or paper == 0:
        return None
    return ours / paper


def _entry(runs: dict[str, CellRun], cell: Cell, metric: str, expected: Expected) -> dict:
    out = {}
    result = runs[cell.key].result
    for joint in metrics.joints_of(result.metrics):
        ours = result.metrics[joint][metric] if result.status == "ok" else math.nan
        paper = expected.paper(cell.table, cell.column, cell.label, joint)
        ours_v = _value(ours)
        out[joint] = {"paper": paper, "ours": ours_v, "ratio": _ratio(ours_v, paper)}
        if math.isinf(ours):
            out[joint]["note"] = "never inside the band"
    return out


def _all(values: Iterable[bool | None]) -> bool:
    vals = list(values)
    return bool(vals) and all(v is True for v in vals)


def _less(a: float | None, b: float | None) -> bool | None:
    return None if a is None or b is None else a < b


def _factor(a: float | None, b: float | None, at_least: float) -> bool | None:
    return None if a is None or not b else a / b >= at_least


#: The paper's claims, by name (the keys of a report's ``claims``).
CLAIMS: dict[str, str] = {
    "table1_fsmc_error_below_smc":
        "CGF: FSMC steady-state error below SMC's in every cell (Table 1)",
    "table1_joint1_about_10x":
        "CGF: joint 1 error about 10x smaller under FSMC (held: >= 5x in every cell)",
    "table1_joint2_about_5x":
        "CGF: joint 2 error about 5x smaller under FSMC (held: >= 2.5x in every cell)",
    "table1_error_falls_with_cgf": "CGF: error falls from CGF 60 % to 20 % under both laws",
    "table2_fsmc_faster": "CDF: FSMC reaches the 5 % band before SMC in every cell (Table 2)",
    "table2_about_3x_faster": "CDF: FSMC about 3x faster (held: >= 1.5x in every cell)",
    "table2_time_independent_of_cdf":
        "CDF: the response time hardly depends on the fault size (max/min <= 1.5)",
    "fsmc_smoother_control":
        "FSMC torque smoother than SMC's (lower total variation) in both hardware cases",
}


def claims(report: dict[str, Any]) -> dict[str, bool]:
    """The paper's claims (`CLAIMS`), each held (True) or not (False) in this report.

    Stated factors ("about ten times") are held when at least half of them is
    reached in every cell.
    """
    t1, t2, hw = report["table1"], report["table2"], report["hardware"]
    # The joints of the paper's arm, as every table names them.
    arm = list(next(iter(next(iter(t1.values())).values())))

    def ours(table: dict, col: str, label: str, joint: str) -> float | None:
        return _finite(table[col][label][joint]["ours"])

    def every(table: dict, test: Callable[[str, str], bool | None]) -> bool:
        return _all(test(col, j) for col in table for j in arm)

    def monotone(label: str) -> bool:
        return _all(
            _less(ours(t1, b, label, j), ours(t1, a, label, j))
            for j in arm
            for a, b in (("CGF60", "CGF40"), ("CGF40", "CGF20"))
        )

    def flat(label: str) -> bool:
        ok = []
        for j in arm:
            vals = [ours(t2, col, label, j) for col in t2]
            ok.append(None not in vals and max(vals) <= 1.5 * min(vals))
        return _all(ok)

    def below(table: dict, a: str, b: str) -> Callable[[str, str], bool | None]:
        return lambda c, j: _less(ours(table, c, a, j), ours(table, c, b, j))

    def factor(table: dict, at_least: float) -> Callable[[str, str], bool | None]:
        return lambda c, j: _factor(ours(table, c, "SMC", j), ours(table, c, "FSMC", j),
                                    at_least)

    held = {
        "table1_fsmc_error_below_smc": every(t1, below(t1, "FSMC", "SMC")),
        "table1_joint1_about_10x": _all(factor(t1, 5.0)(c, "joint1") for c in t1),
        "table1_joint2_about_5x": _all(factor(t1, 2.5)(c, "joint2") for c in t1),
        "table1_error_falls_with_cgf": monotone("SMC") and monotone("FSMC"),
        "table2_fsmc_faster": every(t2, below(t2, "FSMC", "SMC")),
        "table2_about_3x_faster": every(t2, factor(t2, 1.5)),
        "table2_time_independent_of_cdf": flat("SMC") and flat("FSMC"),
        "fsmc_smoother_control": _all(
            _less(_finite(hw[c]["FSMC"][j]["tv_per_s"]), _finite(hw[c]["SMC"][j]["tv_per_s"]))
            for c in hw for j in arm),
    }
    return {name: bool(value) for name, value in held.items()}


def build_report(profile: Profile, runs: Sequence[CellRun], expected: Expected) -> dict[str, Any]:
    """The JSON-shaped report (the contract of ``fsmc-mj paper --json``)."""
    by_key = {r.cell.key: r for r in runs}
    report: dict[str, Any] = {"profile": profile.name, "description": profile.description,
                              "overrides": profile.overrides,
                              "reading": {"name": reading_name(profile.reading),
                                          **profile.reading.model_dump()},
                              "sources": profile.sources, "metric": dict(expected.metric)}
    for table in ("table1", "table2"):
        report[table] = {
            column: {
                LABELS[c]: _entry(by_key, Cell(table, column, c), expected.metric[table], expected)
                for c in CONTROLLERS
            }
            for column in EXPERIMENTS[table]
        }
    def hardware(cell: Cell) -> dict[str, dict[str, float | None]]:
        measured = by_key[cell.key].result.metrics
        return {joint: {m: _value(measured[joint][m]) for m in HARDWARE_METRICS}
                for joint in metrics.joints_of(measured)}

    report["hardware"] = {
        column: {LABELS[c]: hardware(Cell("hardware", column, c)) for c in CONTROLLERS}
        for column in EXPERIMENTS["hardware"]
    }
    report["claims"] = claims(report)
    report["claim_texts"] = dict(CLAIMS)
    report["runs"] = [
        {"scenario": r.cell.scenario, "controller": r.cell.controller, "cell": r.cell.key,
         "status": r.result.status, "status_time": r.result.status_time, "log": r.log}
        for r in runs
    ]
    return report


#: Claims ``--check`` requires in the calibrated profile.
REQUIRED_CLAIMS = ("table1_fsmc_error_below_smc", "table2_fsmc_faster")


def check(report: dict[str, Any], expected: Expected) -> list[str]:
    """Why the report fails the CI comparison (empty when it passes)."""
    failures = [
        f"claim not held: {CLAIMS[name]}"
        for name in REQUIRED_CLAIMS
        if not report["claims"][name]
    ]
    for table in ("table1", "table2"):
        for column, row in report[table].items():
            for label in ("SMC", "FSMC"):
                for joint, cell in row[label].items():
                    key = f"{table}.{column}.{label}.{joint}"
                    tol = expected.tolerance_of(key)
                    ratio = cell["ratio"]
                    if ratio is None or not 1 / tol <= ratio <= tol:
                        shown = "no value" if ratio is None else f"ratio {ratio:.3g}"
                        failures.append(f"{key}: {shown} outside x{tol:g} "
                                        f"(paper {cell['paper']}, ours {cell['ours']})")
    failures += [f"{r['cell']}: run {r['status']}" for r in report["runs"] if r["status"] != "ok"]
    return failures


# -------------------------------------------------------------------- writers


def _fmt(x: float | None, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}g}"


def table_rows(report: dict[str, Any], table: str) -> list[list[str]]:
    """Rows ``[column, law, joint, paper, ours, ratio]`` of Table 1 or 2."""
    rows = []
    for column, row in report[table].items():
        for label, joints in row.items():
            for joint, cell in joints.items():
                rows.append([column, label, joint, _fmt(cell["paper"]), _fmt(cell["ours"]),
                             _fmt(cell["ratio"])])
    return rows


def hardware_rows(report: dict[str, Any]) -> list[list[str]]:
    return [
        [column, label, joint, *(_fmt(vals[m]) for m in HARDWARE_METRICS)]
        for column, row in report["hardware"].items()
        for label, joints in row.items()
        for joint, vals in joints.items()
    ]


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


TABLE_HEADER = ("fault", "law", "joint", "paper", "ours", "ours/paper")


def markdown(report: dict[str, Any], failures: Sequence[str] | None = None) -> str:
    metric = report["metric"]
    parts = [
        f"# fsmc-mj paper reproduction — profile `{report['profile']}`",
        report["description"],
        f"Overrides: `{json.dumps(report['overrides'])}`" if report["overrides"] else "",
        f"Fault-model reading: `{report['reading']['name']}`",
        _md_table(("override", "where it comes from"),
                  [[f"`{k}`", v] for k, v in report["sources"].items()])
        if report["sources"] else "",
        f"## Table 1 — max steady-state error (rad), metric `{metric['table1']}`",
        _md_table(TABLE_HEADER, table_rows(report, "table1")),
        f"## Table 2 — time to the 5 % band (s), metric `{metric['table2']}`",
        _md_table(TABLE_HEADER, table_rows(report, "table2")),
        "## Hardware extremes (Figs. 6, 7 analog) — torque ripple",
        _md_table(("case", "law", "joint", *HARDWARE_METRICS), hardware_rows(report)),
        "## The paper's claims",
        _md_table(("claim", "held"), [[CLAIMS[name], "held" if held else "**not held**"]
                                      for name, held in report["claims"].items()]),
        "## Runs",
        _md_table(("cell", "status", "log"),
                  [[r["cell"], r["status"], r["log"] or "—"] for r in report["runs"]]),
    ]
    if failures is not None:
        parts += ["## Check", "passed" if not failures else
                  "\n".join(f"- {f}" for f in failures)]
    return "\n\n".join(p for p in parts if p) + "\n"


def write_outputs(report: dict[str, Any], out: Path, failures: Sequence[str] | None) -> list[Path]:
    """`REPORT_FILES` (report.md, report.json, cells.csv) in ``out``, each written then
    renamed."""
    rows = [[t, *r] for t in ("table1", "table2") for r in table_rows(report, t)]
    cells = io.StringIO(newline="")
    w = csv.writer(cells)
    w.writerow(["table", *TABLE_HEADER])
    w.writerows(rows)
    texts = (markdown(report, failures), json_text(report), cells.getvalue())
    return [write_atomic(out / name, text) for name, text in zip(REPORT_FILES, texts, strict=True)]


def remove_figures(out: Path) -> None:
    """Remove the `FIGURE_FILES` a previous run left in ``out`` (a run without figures
    must not show another run's)."""
    for name in FIGURE_FILES:
        if (out / name).is_file():
            (out / name).unlink()


def _generated_markers(name: str) -> tuple[str, str]:
    return (f"<!-- generated: {name} (fsmc-mj writes this section; do not edit) -->",
            f"<!-- end generated: {name} -->")


def write_generated_section(name: str, text: str, doc: Path | None = None) -> Path | None:
    """Replace the section between the ``generated: NAME`` markers of ``doc``
    (default: docs/reproduction.md of the source tree) by ``text``.

    Returns the file written, or None when there is no such file or it has no
    such markers (an installed package, or a section nobody asked for): tables
    in the docs come from runs, never typed.
    """
    doc = doc or shipped.path("docs", "reproduction.md")
    if not doc.is_file():
        return None
    start, end = _generated_markers(name)
    current = doc.read_text()
    head, sep, rest = current.partition(start)
    _, sep2, tail = rest.partition(end)
    if not (sep and sep2):
        return None
    return write_atomic(doc, f"{head}{start}\n{text.rstrip()}\n{end}{tail}")


def write_profile_section(profile: Profile, name: str, text: str,
                          doc: Path | None = None) -> Path | None:
    """`write_generated_section` for a result of ``profile``, only when it is a shipped
    profile loaded by name: the tracked docs describe the shipped profiles, never a
    user's file of the same name. None when nothing is written."""
    return write_generated_section(name, text, doc) if profile._shipped else None

