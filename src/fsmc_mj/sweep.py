"""Parameter sweeps: one YAML file expands a base scenario into many runs and one table.

A sweep file names a ``base`` scenario, fixed ``overrides`` and a list of ``axes`` over
any scenario key (docs/sweeps.md). Grid axes combine as a product; random axes are
sampled ``samples`` times from a seeded generator; a mixed sweep is grid × samples.
Every point is validated by `load_scenario` before any run starts.

`run_sweep` runs the points over a process pool and writes ``sweep.csv`` (and
``sweep.parquet`` when pyarrow is importable): one row per run, sorted by run id, so
the table does not depend on the worker count or on the order in which runs finished.
A rerun skips the run ids already in the table. `plot_sweep` draws a metric over one
axis (lines) or two (heatmap).

Runs are cut into jobs (`Job`): batches of runs that step in lockstep
(`fsmc_mj.core.batch`, engine ``batch``, the default) or single runs (engine ``single``,
and every run when MCAP logs are kept). An executor runs the jobs: a local fork pool
or Ray tasks (docs/scale.md). The table is byte-identical whatever the engine,
executor and worker count.
"""

from __future__ import annotations

import contextlib
import csv
import difflib
import hashlib
import importlib.util
import io
import itertools
import json
import math
import multiprocessing
import os
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from fsmc_mj.core import shipped
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import output_dir, write_atomic, writing
from fsmc_mj.core.result import STATUSES, RunResult
from fsmc_mj.core.scenario import (
    OverrideError,
    Real,
    Scenario,
    Strict,
    error_at,
    load_scenario,
    validated,
)
from fsmc_mj.core.yamlfiles import parse_yaml, read_text

#: Columns before the axis values, and between them and the metrics.
ID_COLUMN = "run_id"
STATUS_COLUMNS = ("status", "status_time", "status_reason")
#: Last column: a hash of the run's resolved scenario, to refuse resuming a changed sweep.
SCENARIO_COLUMN = "scenario_sha"
#: Columns always read back as text (a run id may look like a number).
TEXT_COLUMNS = frozenset({ID_COLUMN, "status", "status_reason", SCENARIO_COLUMN})
TABLE_NAME = "sweep.csv"
#: At most this many points per sweep: a typo in ``num`` should not queue a billion runs.
MAX_POINTS = 100_000
#: Seconds between two rewrites of the table while a sweep runs (what a kill can lose).
FLUSH_SECONDS = 5.0

Distribution = Literal["uniform", "loguniform", "normal", "choice"]
#: The parameters each distribution takes (and requires).
DISTRIBUTION_PARAMS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "loguniform": ("low", "high"),
    "normal": ("mean", "std"),
    "choice": ("choices",),
}
_GRID_KINDS = ("values", "range", "logrange")
_RANDOM_PARAMS = ("low", "high", "mean", "std", "choices")

# ------------------------------------------------------------------- the file


class Span(Strict):
    """``num`` evenly spaced values from ``start`` to ``stop``, both included."""

    start: Real
    stop: Real
    num: int = Field(ge=1, le=MAX_POINTS)


class Axis(Strict):
    """One axis over the scenario key ``key``: a grid (exactly one of ``values``,
    ``range``, ``logrange``) or a random distribution with its parameters."""

    key: str = Field(pattern=r"^[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*$")
    values: list[Any] | None = Field(default=None, min_length=1)
    range: Span | None = None
    logrange: Span | None = None
    distribution: Distribution | None = None
    low: Real | None = None
    high: Real | None = None
    mean: Real | None = None
    std: Real | None = None
    choices: list[Any] | None = Field(default=None, min_length=1)

    @field_validator("values", "choices")
    @classmethod
    def _plain(cls, v: list[Any] | None) -> list[Any] | None:
        try:  # each value becomes a --set text, as JSON
            json.dumps(v, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"values must be finite numbers, strings, null or lists of them ({exc})"
            ) from None
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> Axis:
        given = [k for k in (*_GRID_KINDS, "distribution") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "an axis takes exactly one of values, range, logrange or distribution, got "
                + (", ".join(given) or "none")
            )
        params = {k for k in _RANDOM_PARAMS if getattr(self, k) is not None}
        wanted = set(DISTRIBUTION_PARAMS.get(self.distribution or "", ()))
        if params != wanted:
            what = f"distribution {self.distribution}" if self.distribution else "a grid axis"
            raise ValueError(
                f"{what} takes {', '.join(sorted(wanted)) or 'no low/high/mean/std/choices'}, "
                f"got {', '.join(sorted(params)) or 'none'}"
            )
        if self.distribution in ("uniform", "loguniform") and not self.low < self.high:
            raise ValueError(f"low ({self.low}) must be below high ({self.high})")
        if self.distribution == "loguniform" and self.low <= 0:
            raise ValueError(f"loguniform needs low > 0, got {self.low}")
        if self.distribution == "normal" and self.std <= 0:
            raise ValueError(f"std must be > 0, got {self.std}")
        if self.logrange is not None and min(self.logrange.start, self.logrange.stop) <= 0:
            raise ValueError("logrange needs start > 0 and stop > 0")
        return self

    @property
    def is_random(self) -> bool:
        return self.distribution is not None

    def grid(self) -> list[Any]:
        """The values of a grid axis, as plain Python values."""
        if self.values is not None:
            return list(self.values)
        if self.range is not None:
            r = self.range
            return [float(x) for x in np.linspace(r.start, r.stop, r.num)]
        r = self.logrange
        return [float(x) for x in np.geomspace(r.start, r.stop, r.num)]

    def sample(self, n: int, seed: int) -> list[Any]:
        """``n`` draws of a random axis.

        The generator is seeded by ``seed`` and the axis key (not its position), so
        reordering axes keeps every value, and the first ``n`` draws stay the same
        when ``samples`` grows.
        """
        key_int = int.from_bytes(hashlib.sha256(self.key.encode()).digest()[:8], "little")
        rng = np.random.default_rng([seed, key_int])
        if self.distribution == "uniform":
            draws = rng.uniform(self.low, self.high, n)
        elif self.distribution == "loguniform":
            draws = np.exp(rng.uniform(math.log(self.low), math.log(self.high), n))
        elif self.distribution == "normal":
            draws = rng.normal(self.mean, self.std, n)
        else:
            return [self.choices[i] for i in rng.integers(len(self.choices), size=n)]
        return [float(x) for x in draws]


class SweepSpec(Strict):
    """The validated content of a sweep file."""

    description: str = ""
    base: str = Field(min_length=1)
    overrides: dict[str, Any] = Field(default_factory=dict)
    axes: list[Axis] = Field(min_length=1)
    samples: int | None = Field(default=None, ge=1, le=MAX_POINTS)
    seed: int = Field(default=0, ge=0)




@dataclass(frozen=True)
class Point:
    """One run of a sweep.

    Attributes
    ----------
    run_id : str
        12 hex digits of a hash of the axis values: stable across runs and edits.
    values : dict
        Axis key -> value, in axis order.
    overrides : list of str
        ``KEY=VALUE`` strings for `load_scenario`: fixed ones, then the axis values.
    scenario_sha : str
        Hash of the resolved scenario (name excluded).
    scenario : Scenario
        The run's scenario, ``load_scenario(base, overrides)``, as validated.
    """

    run_id: str
    values: dict[str, Any]
    overrides: list[str]
    scenario_sha: str
    scenario: Scenario = field(compare=False, repr=False)


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep: its file, the base scenario's path and every point, in
    expansion order (grid product, first axis slowest, then the sample index)."""

    path: Path
    spec: SweepSpec
    base: Path
    points: list[Point]

    @property
    def axis_keys(self) -> list[str]:
        return [axis.key for axis in self.spec.axes]


def override(key: str, value: Any) -> str:
    """A ``KEY=VALUE`` override of ``key`` set to ``value``."""
    # JSON is a YAML flow value, and json.dumps writes floats with every digit.
    return f"{key}={json.dumps(value)}"


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:12]


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file and every run it expands to.

    Parameters
    ----------
    path : str or Path
        The sweep YAML file or the name of a shipped one (``sweeps/cgf_fsmc_alpha``);
        ``base`` resolves relative to it, else names a shipped scenario (``paper/cgf_40``).

    Returns
    -------
    Sweep

    Raises
    ------
    UserError
        Naming the file, key path and line of the first mistake: in the sweep file,
        in a fixed override or axis value (the sweep's line), or in the base scenario.
    """
    path = shipped.resolve(path, "sweep")
    file = str(path)
    data, index = parse_yaml(read_text(path), file)
    if not isinstance(data, dict):
        raise UserError("a sweep must be a mapping of keys", file=file)
    spec = validated(SweepSpec, data, index, file)
    keys = [axis.key for axis in spec.axes]
    for i, key in enumerate(keys):
        if key in keys[:i]:
            raise error_at(f"{key!r} is already an axis", file, index, ("axes", i, "key"))
    random_at = [i for i, axis in enumerate(spec.axes) if axis.is_random]
    if random_at and spec.samples is None:
        raise error_at("a random axis needs `samples: N`", file, index, ("axes", random_at[0]))
    if spec.samples is not None and not random_at:
        raise error_at("samples is only for random axes", file, index, ("samples",))
    base = path.parent / spec.base
    base = (base if base.is_file() else shipped.find(spec.base, "scenario") or base).resolve()
    if not base.is_file():
        raise error_at(f"no such scenario file {str(base)!r}", file, index, ("base",))

    fixed = [override(k, v) for k, v in spec.overrides.items()]
    _check(base, fixed, file, index, ("overrides",))
    name = load_scenario(base, fixed).name[:180]  # the run id is appended to it

    columns: list[list[Any]] = []
    for i, axis in enumerate(spec.axes):
        values = axis.sample(spec.samples, spec.seed) if axis.is_random else axis.grid()
        for j, value in enumerate(values):
            where = ("axes", i, "values", j) if axis.values is not None else ("axes", i)
            _check(base, [*fixed, override(axis.key, value)], file, index, where)
        columns.append(values)
    grid = [c for a, c in zip(spec.axes, columns, strict=True) if not a.is_random]
    random = [c for a, c in zip(spec.axes, columns, strict=True) if a.is_random]
    count = math.prod(len(c) for c in grid) * (spec.samples or 1)
    if count > MAX_POINTS:
        raise error_at(f"{count} points, more than {MAX_POINTS}", file, index, ("axes",))
    draws = list(zip(*random, strict=True)) if random else [()]
    points: dict[str, Point] = {}
    for grid_values, drawn in itertools.product(itertools.product(*grid), draws):
        # Back into axis order: each axis takes the next value of its kind.
        by_kind = {False: iter(grid_values), True: iter(drawn)}
        values = {axis.key: next(by_kind[axis.is_random]) for axis in spec.axes}
        point = _point(base, fixed, values, name, file)
        points.setdefault(point.run_id, point)  # equal values are one (deterministic) run
    return Sweep(path, spec, base, list(points.values()))


def _check(base: Path, overrides: list[str], file: str, index: dict,
           loc: tuple[Any, ...]) -> None:
    """Validate ``overrides`` on ``base``; blame the sweep file's ``loc`` for a mistake
    (for the fixed overrides, the one whose key the error names, when there is one)."""
    try:
        load_scenario(base, overrides)
    except UserError as exc:
        named = isinstance(exc, OverrideError) and exc.names_key
        key = f"{exc.key}: " if exc.key and not named else ""
        culprit = overrides[-1] if overrides else ""
        if loc == ("overrides",):
            culprit = next((o for o in overrides if _same_key(o, exc.key)), "")
            loc = ("overrides", culprit.partition("=")[0]) if culprit else loc
        where = f"{culprit}: " if culprit else ""
        raise error_at(f"{where}{key}{exc.message}", file, index, loc) from None


def _same_key(override: str, key: str | None) -> bool:
    """Whether an override sets ``key``, a part of it, or a key inside it."""
    name = override.partition("=")[0]
    return key is not None and (key == name or key.startswith(name + ".")
                                or name.startswith(key + "."))


def _point(base: Path, fixed: list[str], values: dict[str, Any], name: str, file: str) -> Point:
    run_id = _digest(values)
    overrides = [*fixed, *(override(k, v) for k, v in values.items())]
    try:
        scenario = load_scenario(base, [*overrides, f"name={name}-{run_id}"])
    except UserError as exc:  # each value is valid alone, this combination is not
        raise UserError(f"run {run_id} ({', '.join(overrides)}): {exc}", file=file) from None
    return point_of(values, [*overrides, f"name={scenario.name}"], scenario)


def point_of(values: dict[str, Any], overrides: list[str], scenario: Scenario) -> Point:
    """The `Point` of a run: its id a hash of ``values``, its scenario hash of the resolved
    ``scenario`` (name excluded). Studies above the sweep (`fsmc_mj.benchmark`) make their
    runs with it."""
    resolved = scenario.resolved()
    resolved.pop("name")
    return Point(_digest(values), values, overrides, _digest(resolved), scenario)


# ------------------------------------------------------------------- the table


def _cell(value: Any) -> str:
    """The CSV text of a value: floats with every digit, so the table round-trips."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return value if isinstance(value, str) else json.dumps(value)


def parse_cell(column: str, text: str) -> Any:
    """Inverse of `_cell` (outside `TEXT_COLUMNS`, a string that reads as a number comes
    back as one)."""
    if column in TEXT_COLUMNS:
        return text
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _normal(row: dict[str, Any]) -> dict[str, Any]:
    # What a row holds is what reading the table back gives: resumed and fresh rows match.
    return {c: parse_cell(c, _cell(v)) for c, v in row.items()}


def read_table(path: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """The columns and rows of a sweep table (``sweep.csv``), values typed back.

    Raises
    ------
    UserError
        Naming the file and line of what is not a row of a sweep table (text that is
        not UTF-8 or not CSV, a row whose cell count is not the header's, a status that
        is not a run's, a status time or metric that is not a number).
    """
    file = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        line = exc.object.count(b"\n", 0, exc.start) + 1
        raise UserError("not a sweep table: not UTF-8 text", file=file, line=line) from None
    except OSError as exc:
        raise UserError(f"cannot read: {exc.strerror}", file=file) from None
    reader = csv.reader(text.splitlines(keepends=True))
    try:
        columns = next(reader, [])
        if columns[:1] != [ID_COLUMN] or "status" not in columns:
            raise UserError("not a sweep table (its header is not run_id, ..., status, ...)",
                            file=file, line=1)
        rows = []
        for r in reader:
            if len(r) != len(columns):
                raise UserError(f"a row of {len(r)} cells; the header has {len(columns)}",
                                file=file, line=reader.line_num)
            row = {c: parse_cell(c, t) for c, t in zip(columns, r, strict=True)}
            _check_row(row, columns, file, reader.line_num)
            rows.append(row)
    except csv.Error as exc:
        raise UserError(f"not a sweep table: {exc}", file=file, line=reader.line_num) from None
    return columns, rows


def _check_row(row: dict[str, Any], columns: list[str], file: str, line: int) -> None:
    """A `UserError` for a row whose status is not a run's, or whose status time or a
    metric is not a number (or empty)."""
    if row["status"] not in STATUSES:
        raise UserError(f"status {row['status']!r} is not one of {', '.join(STATUSES)}",
                        file=file, line=line)
    status_index = columns.index(STATUS_COLUMNS[0])
    for column in ["status_time", *columns[status_index + len(STATUS_COLUMNS) : -1]]:
        if isinstance(row[column], str):  # a number, a flag or empty parse as one
            raise UserError(f"{column} {row[column]!r} is not a number", file=file, line=line)


def axis_columns(columns: list[str]) -> list[str]:
    """The axis keys of a table: the columns between ``run_id`` and ``status``."""
    return columns[1 : columns.index(STATUS_COLUMNS[0])]


def write_table(path: Path, columns: list[str], rows: list[dict[str, Any]],
                parquet: bool) -> None:
    """Write a table as CSV at ``path`` (and its parquet copy beside it, when
    ``parquet``) with `write_atomic`: never half a file. Rows in their given order."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([_cell(r.get(c)) for c in columns] for r in rows)
    write_atomic(path, text.getvalue())
    if parquet:
        _write_parquet(path.with_suffix(".parquet"), columns, rows)


def _write_parquet(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = []
    for c in columns:
        values = [r.get(c) for r in rows]
        try:
            arrays.append(pa.array(values))
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: keep the CSV text
            arrays.append(pa.array([None if v is None else _cell(v) for v in values]))
    buffer = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_arrays(arrays, names=columns), buffer)
    write_atomic(path, buffer.getvalue().to_pybytes())


def has_pyarrow() -> bool:
    """Whether pyarrow is importable: tables get a parquet copy only then."""
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


# -------------------------------------------------------------------- running


#: More metrics of a run, from its point and its samples: ``{column: number}``, added
#: after the `fsmc_mj.core.metrics` columns (a module-level callable: jobs are pickled).
Extra = Callable[[Point, RunResult], dict[str, Any]]


@dataclass(frozen=True)
class Job:
    """One unit of work for an executor: runs of a sweep and how to run them.

    ``batched``: one call of `fsmc_mj.core.batch.simulate_batch` (runs of one lockstep
    group); otherwise each run alone with `fsmc_mj.core.sim.simulate`, its MCAP log into
    ``log_dir`` if given (the ROS 2 flavour if ``ros2``). The points carry their
    loaded scenarios.
    """

    points: tuple[Point, ...]
    batched: bool = False
    log_dir: str | None = None
    ros2: bool = False
    extra: Extra | None = None


def _run_job(job: Job) -> list[dict[str, Any]]:
    """The table rows of a job's runs (runs in a worker process or a Ray task)."""
    from fsmc_mj.core.batch import simulate_batch
    from fsmc_mj.core.sim import simulate
    from fsmc_mj.recorders.mcap_log import McapRecorder

    scenarios = [p.scenario for p in job.points]
    if job.batched:
        results = simulate_batch(scenarios)
    else:
        results = [simulate(s, recorders=[McapRecorder(Path(job.log_dir), ros2=job.ros2)]
                            if job.log_dir else []) for s in scenarios]
    return [_row(p, r, job.extra) for p, r in zip(job.points, results, strict=True)]


def _row(point: Point, result: RunResult, extra: Extra | None = None) -> dict[str, Any]:
    from fsmc_mj.core.metrics import flatten_metrics

    row = {ID_COLUMN: point.run_id, **point.values, "status": result.status,
           "status_time": result.status_time, "status_reason": result.status_reason,
           # flatten_metrics gives JSON text, which keeps every digit (and nan, inf).
           **{k: json.loads(v) for k, v in flatten_metrics(result.metrics).items()},
           **(extra(point, result) if extra is not None else {}),
           SCENARIO_COLUMN: point.scenario_sha}
    return _normal(row)


def _jobs(points: list[Point], engine: str, workers: int, log_dir: str | None,
          ros2: bool = False, extra: Extra | None = None) -> list[Job]:
    """The jobs of ``points``: lockstep groups (engine ``batch``, no logs) cut into
    batches of at most `batch_size` runs, at least ``workers`` of them when the
    group is large enough; every other run alone."""
    from fsmc_mj.core.batch import physics_key

    if engine == "single" or log_dir is not None:
        return [Job((p,), log_dir=log_dir, ros2=ros2, extra=extra) for p in points]
    groups: dict[str, list[Point]] = {}
    for point in points:
        groups.setdefault(physics_key(point.scenario), []).append(point)
    jobs = []
    for members in groups.values():
        if len(members) == 1:
            jobs.append(Job((members[0],), extra=extra))
            continue
        size = batch_size(members[0].scenario.n_samples)
        pieces = max(math.ceil(len(members) / size), min(workers, len(members) // 2))
        for part in np.array_split(np.arange(len(members)), pieces):
            jobs.append(Job(tuple(members[i] for i in part), batched=True, extra=extra))
    # Largest first: the last job to finish is a short one.
    return sorted(jobs, key=lambda job: -len(job.points))


#: Most runs in one lockstep batch, and the memory its buffers may take (bytes).
MAX_BATCH = 64
BATCH_BYTES = 256e6


def batch_size(samples: int) -> int:
    """Runs per batch for runs of ``samples`` control periods: at most `MAX_BATCH`, and
    their sampled arrays (at most 16 float64 pairs per sample) within `BATCH_BYTES`."""
    return int(max(2, min(MAX_BATCH, BATCH_BYTES // (samples * 16 * 2 * 8))))


def _local(jobs: list[Job], workers: int) -> Iterator[list[dict[str, Any]]]:
    """Rows of each job as it finishes, on a fork pool of ``workers`` processes."""
    if workers == 1:
        yield from map(_run_job, jobs)
        return
    context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        futures = [pool.submit(_run_job, job) for job in jobs]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


#: Longest wait for the Ray cluster of ``RAY_ADDRESS`` to accept a connection, s.
RAY_PROBE_TIMEOUT_S = 3.0


def _ray_host_port(address: str) -> tuple[str, int] | None:
    """The host and port of ``RAY_ADDRESS`` (``host:port`` or ``ray://host:port``), or
    None for ``auto``/``local`` (Ray looks the cluster up itself and fails fast).

    Raises
    ------
    UserError
        For any other form, naming what is wrong (Ray itself answers with a traceback).
    """
    if address in ("auto", "local"):
        return None
    scheme, sep, rest = address.partition("://")
    if sep and scheme in ("http", "https"):
        raise UserError(f"RAY_ADDRESS={address}: a dashboard URL, not a cluster address "
                        "(give host:port of the head, e.g. 127.0.0.1:6379, or "
                        "ray://host:10001)")
    if sep and scheme != "ray":
        raise UserError(f"RAY_ADDRESS={address}: unknown scheme {scheme}:// (expected "
                        "host:port, ray://host:port, auto or local)")
    host, colon, port = (rest if sep else address).rpartition(":")
    if not colon or not host.strip("[]") or " " in host:
        raise UserError(f"RAY_ADDRESS={address}: not host:port (expected host:port, "
                        "ray://host:port, auto or local)")
    if not (port.isascii() and port.isdigit() and 0 < int(port) < 65536):
        raise UserError(f"RAY_ADDRESS={address}: port {port!r} is not a number from 1 to "
                        "65535")
    return host.strip("[]"), int(port)


def _ray_probe(address: str) -> None:
    """A `UserError` unless the ``host:port`` of ``address`` accepts a TCP connection:
    Ray itself retries an unreachable cluster for minutes."""
    host_port = _ray_host_port(address)
    if host_port is None:
        return
    try:
        socket.create_connection(host_port, timeout=RAY_PROBE_TIMEOUT_S).close()
    except OSError as exc:
        reason = "timed out" if isinstance(exc, TimeoutError) else exc.strerror or str(exc)
        raise UserError(f"RAY_ADDRESS={address}: no Ray cluster reachable ({reason})") from None


def _ray(jobs: list[Job], workers: int) -> Iterator[list[dict[str, Any]]]:
    """Rows of each job as it finishes, as Ray tasks: on the cluster named by
    ``RAY_ADDRESS``, else on a local Ray instance of ``workers`` CPUs.

    Connects at the call, not at the first row, so that a cluster that cannot be
    reached or refuses the credentials is a `UserError` before any table is written.
    """
    import ray

    started = not ray.is_initialized()
    address = os.environ.get("RAY_ADDRESS")
    try:
        if started and address:
            _ray_probe(address)
            ray.init()
        elif started:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     logging_level="warning")
    except ConnectionError as exc:  # ray.exceptions.AuthenticationError is one too
        where = f"RAY_ADDRESS={address}: " if address else ""
        raise UserError(f"{where}cannot connect to Ray: {' '.join(str(exc).split())}") \
            from None
    return _ray_rows(ray, jobs, started)


def _ray_rows(ray: Any, jobs: list[Job], started: bool) -> Iterator[list[dict[str, Any]]]:
    try:
        task = ray.remote(num_cpus=1)(_run_job)
        pending = [task.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


#: ``engine``: how runs are simulated; ``executor``: where jobs run.
ENGINES = ("batch", "single")
EXECUTORS = {"local": _local, "ray": _ray}


def check_options(engine: str, executor: str, logs: bool = False, ros2: bool = False) -> None:
    """A `UserError` for an unknown engine or executor, for ``ray``, Ray missing or a
    malformed ``RAY_ADDRESS``, or ``ros2`` (the logs' flavour) without ``logs``."""
    if ros2 and not logs:
        raise UserError("--ros2 is the flavour of the logs: it needs --logs")
    if engine not in ENGINES:
        raise UserError(f"unknown engine {engine!r} (expected {' or '.join(ENGINES)})")
    if executor not in EXECUTORS:
        raise UserError(f"unknown executor {executor!r} (expected {' or '.join(EXECUTORS)})")
    if executor == "ray" and importlib.util.find_spec("ray") is None:
        raise UserError("--executor ray needs Ray: pip install 'fsmc-mj[ray]'")
    if executor == "ray" and os.environ.get("RAY_ADDRESS"):
        _ray_host_port(os.environ["RAY_ADDRESS"])


def _columns(axis_keys: list[str], rows: Iterable[dict[str, Any]]) -> list[str]:
    fixed = {ID_COLUMN, *axis_keys, *STATUS_COLUMNS, SCENARIO_COLUMN}
    metrics = dict.fromkeys(k for r in rows for k in r if k not in fixed)
    return [ID_COLUMN, *axis_keys, *STATUS_COLUMNS, *metrics, SCENARIO_COLUMN]


def _done_rows(axis_keys: list[str], points: list[Point], table: Path
               ) -> list[dict[str, Any]]:
    """The rows of an existing table, checked to belong to these points."""
    if not table.is_file():
        return []
    columns, rows = read_table(table)
    if axis_columns(columns) != axis_keys:
        raise UserError(f"not the table of this sweep (axes {axis_keys}); "
                        "choose another output directory", file=str(table))
    by_id = {p.run_id: p for p in points}
    for row in rows:
        point = by_id.get(row[ID_COLUMN])
        if point is None:
            continue
        if point.scenario_sha != row[SCENARIO_COLUMN]:
            raise UserError(f"run {row[ID_COLUMN]} was made from a different scenario "
                            "(base or overrides changed); choose another output directory",
                            file=str(table))
        values = _normal(point.values)
        for key in axis_keys:
            if row[key] != values[key]:
                raise UserError(f"run {row[ID_COLUMN]}: {key} is {_cell(row[key])!r}, the "
                                f"sweep's point has {_cell(values[key])!r}", file=str(table))
    return rows


def run_sweep(
    sweep: Sweep | str | Path,
    *,
    workers: int | None = None,
    out_dir: str | Path,
    logs: bool = False,
    progress: Callable[[Iterable[dict[str, Any]], int], Iterable[dict[str, Any]]] | None = None,
    engine: str = "batch",
    executor: str = "local",
    ros2: bool = False,
) -> Path:
    """Run every point of a sweep not yet in its table, in parallel.

    Parameters
    ----------
    sweep : Sweep, str or Path
        The sweep file, or the `Sweep` `load_sweep` read from it.
    workers : int, optional
        Processes, or CPUs of a local Ray instance (default: all cores). The table
        does not depend on it.
    out_dir : str or Path
        Where ``sweep.csv``, ``sweep.parquet`` and ``mcap/`` go; created if missing.
    logs : bool
        Also write each run's MCAP log into ``out_dir/mcap`` (runs each run alone).
    progress : callable, optional
        ``progress(rows, total)`` wraps the iterator of finished rows (e.g. tqdm).
    engine : {"batch", "single"}
        ``batch``: runs that share a lockstep group step together
        (`fsmc_mj.core.batch`); ``single``: each run alone. The table is byte-identical.
    executor : {"local", "ray"}
        ``local``: a fork pool of ``workers`` processes; ``ray``: Ray tasks on the
        cluster of ``RAY_ADDRESS``, or on a local Ray instance (docs/scale.md).
    ros2 : bool
        Write the logs in the all-ROS 2 flavour (docs/logging.md); needs ``logs``.

    Returns
    -------
    Path
        The table, ``out_dir/sweep.csv``.

    Raises
    ------
    UserError
        A bad sweep file or run (nothing is written), an ``out_dir`` table of
        another sweep or damaged, an unknown engine or executor, Ray not installed or
        its cluster unreachable (nothing is written), ``ros2`` without ``logs``, or a disk
        that cannot take the table or a log (the rows saved before stay).
    KeyboardInterrupt
        After saving every finished run, if a run was interrupted (it is not recorded).
    """
    check_options(engine, executor, logs, ros2)
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    return run_points(sweep.points, sweep.axis_keys, Path(out_dir) / TABLE_NAME,
                      workers=workers, logs=logs, progress=progress, engine=engine,
                      executor=executor, ros2=ros2)


def run_points(
    points: list[Point],
    axis_keys: list[str],
    table: Path,
    *,
    workers: int | None = None,
    logs: bool = False,
    progress: Callable[[Iterable[dict[str, Any]], int], Iterable[dict[str, Any]]] | None = None,
    engine: str = "batch",
    executor: str = "local",
    ros2: bool = False,
    extra: Extra | None = None,
    what: str = "the sweep",
) -> Path:
    """Run every point not yet in the table ``table``: `run_sweep`'s engine, executors,
    table and resume for any list of points (a sweep's, a benchmark's).

    ``axis_keys`` are the columns of ``Point.values``; ``extra`` adds metric columns to
    each row (`Extra`); ``what`` names the study in a write error. The other
    parameters, the return value and the errors are `run_sweep`'s; the table's
    directory takes the MCAP logs.
    """
    out_dir = table.parent
    rows = _done_rows(axis_keys, points, table)
    done = {r[ID_COLUMN] for r in rows}
    pending = [p for p in points if p.run_id not in done]
    workers = max(1, min(workers or os.cpu_count() or 1, len(pending) or 1))
    log_dir = str(out_dir / "mcap") if logs else None
    jobs = _jobs(pending, engine, workers, log_dir, ros2, extra)
    batches = EXECUTORS[executor](jobs, workers)  # connects first: a failure writes nothing
    output_dir(out_dir)
    parquet = has_pyarrow()
    interrupted = False

    def save() -> None:
        # Columns in the order of the sorted rows, not of the runs' finishing: the same
        # table for any worker count when the rows' metrics differ (a sensor fault adds
        # the measured error to some rows).
        ordered = sorted(rows, key=lambda r: r[ID_COLUMN])
        write_table(table, _columns(axis_keys, ordered), ordered, parquet)

    with writing(what, table), contextlib.closing(batches):
        finished = (row for batch in batches for row in batch)
        last = time.monotonic()
        try:
            for row in progress(finished, len(pending)) if progress else finished:
                if row["status"] == "interrupted":  # not a result: rerun it next time
                    interrupted = True
                    continue
                rows.append(row)
                if time.monotonic() - last > FLUSH_SECONDS:
                    save()
                    last = time.monotonic()
        finally:
            save()
    if interrupted:
        raise KeyboardInterrupt
    return table


# ------------------------------------------------------------------- plotting


def _numbers(values: Iterable[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _ordered(values: Iterable[Any]) -> list[Any]:
    """Distinct axis values, numbers in numeric order, anything else by its text."""
    distinct = list(dict.fromkeys(values))
    return sorted(distinct) if _numbers(distinct) else sorted(distinct, key=_cell)


def _label(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else _cell(value)


def _positions(axis: Any, ordered: list[Any], values: list[Any]) -> list[float]:
    """Numbers where they are; anything else at its index, labelled on ``axis``."""
    if _numbers(ordered):
        return [float(v) for v in values]
    axis.set_ticks(range(len(ordered)), [_label(v) for v in ordered])
    return [float(ordered.index(v)) for v in values]


def _check_plot(metric: str, metrics: list[str], n_axes: int, file: str) -> None:
    """A `UserError` (in ``file``) for a ``metric`` not in ``metrics`` or a sweep of
    other than one or two axes: what `plot_sweep` cannot draw."""
    if metric not in metrics:
        close = difflib.get_close_matches(metric, metrics, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise UserError(f"--metric: no metric {metric!r} ({hint}the metrics: "
                        f"{', '.join(metrics)})", file=file)
    if n_axes not in (1, 2):
        raise UserError(f"--plot draws one or two axes, the sweep has {n_axes}", file=file)


#: The metric `plot_sweep` draws unless told: this metric of the first joint.
DEFAULT_METRIC = "max_steady_error"


def _metric_or_default(metric: str | None, metrics: list[str]) -> str:
    """``metric``, or (None) the first of ``metrics`` that is a joint's `DEFAULT_METRIC`."""
    if metric is not None:
        return metric
    return next((m for m in metrics if m.endswith(f".{DEFAULT_METRIC}")), DEFAULT_METRIC)


def check_plot(sweep: Sweep, metric: str | None = None) -> None:
    """Before any run: a `UserError` if `plot_sweep` would refuse ``metric`` (None: its
    default) on this sweep's table. The metric columns are those of any point's run (an
    axis may add a metric, e.g. a sensor fault the measured error), each known from a run
    of no sample (their names do not depend on the values)."""
    from fsmc_mj.core.metrics import compute, flatten_metrics

    metrics = list(dict.fromkeys(
        name for point in sweep.points
        for name in flatten_metrics(compute(RunResult.empty(len(point.scenario.joint_names)),
                                            point.scenario))))
    _check_plot(_metric_or_default(metric, metrics), metrics, len(sweep.axis_keys),
                str(sweep.path))


def plot_sweep(table_path: str | Path, out_png: str | Path,
               metric: str | None = None) -> Path:
    """Plot ``metric`` of a sweep table: lines over one axis, a heatmap over two.

    Runs that did not end ``ok`` are left blank (their metric covers only a prefix).
    Two axes that are not a full grid (random axes) are drawn as a coloured scatter.

    Parameters
    ----------
    table_path : str or Path
        A ``sweep.csv`` written by `run_sweep`.
    out_png : str or Path
        The image to write.
    metric : str, optional
        A metric column, e.g. ``joint1.max_steady_error`` or
        ``run.lyapunov_violation_share``. Default: the first joint's `DEFAULT_METRIC`.

    Returns
    -------
    Path
        ``out_png``.

    Raises
    ------
    UserError
        An unknown metric, or a table with more than two axes.
    """
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    columns, rows = read_table(table_path)
    axes = axis_columns(columns)
    metrics = columns[columns.index(STATUS_COLUMNS[-1]) + 1 : -1]
    metric = _metric_or_default(metric, metrics)
    _check_plot(metric, metrics, len(axes), str(table_path))

    def value(row: dict[str, Any]) -> float:
        v = row[metric]
        return float(v) if row["status"] == "ok" and isinstance(v, int | float) else math.nan

    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.add_subplot()
    xs = _ordered(r[axes[0]] for r in rows)
    ys = _ordered(r[axes[-1]] for r in rows)
    if len(axes) == 2 and len(xs) * len(ys) == len(rows):  # a full grid: a heatmap
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            grid[ys.index(r[axes[1]]), xs.index(r[axes[0]])] = value(r)
        image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto")
        ax.set_xticks(range(len(xs)), [_label(x) for x in xs], rotation=45)
        ax.set_yticks(range(len(ys)), [_label(y) for y in ys])
    else:
        x = _positions(ax.xaxis, xs, [r[axes[0]] for r in rows])
        if len(axes) == 1:
            order = np.argsort(x, kind="stable")
            ax.plot(np.asarray(x)[order], np.asarray([value(r) for r in rows])[order], "o-")
        else:
            y = _positions(ax.yaxis, ys, [r[axes[1]] for r in rows])
            image = ax.scatter(x, y, c=[value(r) for r in rows])
    if len(axes) == 2:
        fig.colorbar(image, ax=ax, label=metric)
    ax.set_xlabel(axes[0])
    ax.set_ylabel(axes[1] if len(axes) == 2 else metric)
    ax.set_title(f"{metric} ({sum(r['status'] == 'ok' for r in rows)}/{len(rows)} runs ok)")
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=120)
    return write_atomic(Path(out_png), png.getvalue())
