"""Cells — one experiment under one law — turned into scenarios and run (in lockstep
where they share a physics key), with their logs swapped in only when every cell is
done."""

from __future__ import annotations

import itertools
import json
import multiprocessing
import os
import re
import shutil
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fsmc_mj.core import interrupts
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import write_atomic
from fsmc_mj.core.result import RunResult
from fsmc_mj.paper.experiments import (
    CONTROLLERS,
    EXPERIMENTS,
    FAULT_KINDS,
    LABELS,
    LOG_MARKER,
    paper_dir,
)

if TYPE_CHECKING:  # annotations only: profiles are read above the cells
    from fsmc_mj.paper.profiles import Profile, Reading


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
    (`fsmc_mj.core.batch.simulate_batch`), each with its own log."""
    from fsmc_mj.core.batch import simulate_batch
    from fsmc_mj.core.scenario import load_scenario
    from fsmc_mj.recorders.mcap_log import McapRecorder

    cells, directory, log_dir, ros2 = args
    scenarios = [load_scenario(Path(directory) / f"{cell.scenario}.yaml", overrides)
                 for cell, overrides in cells]
    recorders = [[McapRecorder(Path(log_dir), ros2=ros2)] if log_dir else [] for _ in cells]
    results = simulate_batch(scenarios, recorders=recorders)
    return [CellRun(cell, result, str(recs[0].path) if recs else None)
            for (cell, _), result, recs in zip(cells, results, recorders, strict=True)]


def _jobs(keys: Sequence[str], samples: Sequence[int], workers: int) -> list[list[int]]:
    """Cells cut into jobs for ``workers`` processes, as lists of cell indices.

    Cells of one physics key (`fsmc_mj.core.batch.physics_key`) run together in lockstep: a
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

    Raises
    ------
    fsmc_mj.core.interrupts.Interrupted
        Once a signal interrupted a run (its logs finished); no further job starts.
    """
    from fsmc_mj.core.batch import physics_key
    from fsmc_mj.core.scenario import load_scenario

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
                if run.result.status == "interrupted":  # a signal: no further job starts
                    raise interrupts.Interrupted(interrupts.signal_for(run.result.status_reason))

    if workers == 1:
        done = placed(map(_run_cells, jobs))
        for _ in progress(done, len(given)) if progress else done:
            pass
    else:
        context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            try:
                done = placed(pool.map(_run_cells, jobs))
                for _ in progress(done, len(given)) if progress else done:
                    pass
            except BaseException:
                pool.shutdown(cancel_futures=True)  # the jobs not yet started never start
                raise
    return runs  # type: ignore[return-value]


def _written_by_paper(log_dir: Path) -> bool:
    """Whether ``log_dir`` may be replaced by a paper run's logs: it has `LOG_MARKER`, or
    it holds nothing but logs named as the suite names them, ``CELL-STAMP.mcap`` (written
    before the marker existed; a sweep's have the run id between:
    ``cgf_40-0317ca4d4cd4-STAMP.mcap``), or nothing at all."""
    if (log_dir / LOG_MARKER).is_file():
        return True
    cells = "|".join(sorted({s for row in EXPERIMENTS.values() for s in row.values()}))
    log = re.compile(rf"(?:{cells})-\d{{8}}T\d{{6}}_\d{{6}}(?:-\d+)?\.mcap(?:\.part)?")
    entries = list(log_dir.iterdir())
    return all(e.is_file() and log.fullmatch(e.name) for e in entries)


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
