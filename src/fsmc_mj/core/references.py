"""Joint references q_d(t) with their first two derivatives.

Each reference is a small callable object: ``ref(t) -> ReferenceSample`` at one time,
``ref.at(times)`` at many (rows of the sample arrays). `make_reference` builds one
from a scenario's ``reference:`` section; `read_csv` reads the table of a
``kind: csv`` reference; `first_outside` finds where a reference is not finite or
leaves the joint ranges.
"""

from __future__ import annotations

import csv
import io
import math
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy.interpolate import CubicSpline

if TYPE_CHECKING:
    import _csv

    from fsmc_mj.core import scenario as sc


class ReferenceSample(NamedTuple):
    """q_d, q̇_d, q̈_d at one instant, each of shape (n,) (one value per joint), or at
    m instants (`Reference.at`), each of shape (m, n)."""

    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray


class Reference(ABC):
    """A joint reference: `at` gives it at many times, a call at one."""

    @abstractmethod
    def at(self, times: np.ndarray) -> ReferenceSample:
        """q_d, q̇_d, q̈_d at each of ``times`` (shape (m,)), each of shape (m, n)."""

    def __call__(self, t: float) -> ReferenceSample:
        q, qdot, qddot = self.at(np.array([float(t)]))
        return ReferenceSample(q[0], qdot[0], qddot[0])


class Sinusoid(Reference):
    """q_d = offset + A sin(ω t + φ), ω = 2π f, per joint."""

    def __init__(self, amplitude, omega, phase, offset) -> None:
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.omega = np.asarray(omega, dtype=float)
        self.phase = np.asarray(phase, dtype=float)
        self.offset = np.asarray(offset, dtype=float)

    def __call__(self, t: float | np.ndarray) -> ReferenceSample:
        arg = self.omega * t + self.phase
        sin, cos = np.sin(arg), np.cos(arg)
        a = self.amplitude
        return ReferenceSample(
            self.offset + a * sin, a * self.omega * cos, -a * self.omega**2 * sin
        )

    def at(self, times: np.ndarray) -> ReferenceSample:
        # A column of times broadcasts against the per-joint rows.
        return self(np.asarray(times, dtype=float)[:, None])


def paper_sinusoid() -> Sinusoid:
    """The paper's references (section 4.2): q_1d = cos(π t), q_2d = sin(π t)."""
    return Sinusoid(amplitude=(1.0, 1.0), omega=(np.pi, np.pi), phase=(np.pi / 2, 0.0), offset=0)


class Step(Reference):
    """q_d = initial for t < at, final from then on; q̇_d = q̈_d = 0."""

    def __init__(self, initial, final, at: float) -> None:
        self.initial = np.asarray(initial, dtype=float)
        self.final = np.asarray(final, dtype=float)
        self.step_time = float(at)
        self._zero = np.zeros_like(self.final)

    def __call__(self, t: float) -> ReferenceSample:
        q = self.final if t >= self.step_time else self.initial
        return ReferenceSample(q.copy(), self._zero.copy(), self._zero.copy())

    def at(self, times: np.ndarray) -> ReferenceSample:
        after = np.asarray(times, dtype=float)[:, None] >= self.step_time
        q = np.where(after, self.final, self.initial)
        return ReferenceSample(q, np.zeros_like(q), np.zeros_like(q))


class MinJerk(Reference):
    """Minimum-jerk segments through ``waypoints`` (m × n) at ``times`` (m, increasing).

    Between waypoints i and i + 1, with τ = (t − t_i)/T, T = t_{i+1} − t_i and
    Δ = q_{i+1} − q_i (Flash and Hogan's quintic, zero velocity and acceleration at
    both ends):

        q_d = q_i + Δ (10 τ³ − 15 τ⁴ + 6 τ⁵)
        q̇_d = Δ · 30 τ² (1 − τ)² / T
        q̈_d = Δ · 60 τ (1 − τ)(1 − 2τ) / T²

    The first waypoint is held before ``times[0]``, the last after ``times[-1]``.
    """

    def __init__(self, waypoints: Sequence[Sequence[float]], times: Sequence[float]) -> None:
        self.points = np.asarray(waypoints, dtype=float)
        self.times = np.asarray(times, dtype=float)
        self.lengths = np.diff(self.times)
        # Squared once here: T² of a segment longer than 1e154 s overflows to inf (then
        # q̈_d = 0, its limit), which would otherwise warn at every sample.
        with np.errstate(over="ignore"):
            self.squares = self.lengths**2

    def at(self, times: np.ndarray) -> ReferenceSample:
        t = np.asarray(times, dtype=float)
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        start, length = self.times[i], self.lengths[i][:, None]
        # τ clipped to [0, 1]: the held first and last waypoints, at rest.
        tau = np.clip((t - start)[:, None] / length, 0.0, 1.0)
        delta = self.points[i + 1] - self.points[i]
        # At τ = 1 the next waypoint itself (q_i + Δ may differ from it in the last bit).
        q = np.where(tau >= 1.0, self.points[i + 1],
                     self.points[i] + delta * tau**3 * (10 - 15 * tau + 6 * tau**2))
        qdot = delta * 30 * tau**2 * (1 - tau) ** 2 / length
        qddot = delta * 60 * tau * (1 - tau) * (1 - 2 * tau) / self.squares[i][:, None]
        return ReferenceSample(q, qdot, qddot)


class Tabulated(Reference):
    """A cubic spline through the rows of a table: ``values[k]`` (n joints) at
    ``times[k]`` (increasing), SciPy's `CubicSpline` with not-a-knot end conditions
    (twice continuously differentiable; any cubic is reproduced exactly; two rows give
    the straight line). q̇_d and q̈_d are the spline's own derivatives. Before the first
    row and after the last the reference holds that row, at rest (q̇_d = q̈_d = 0).
    """

    def __init__(self, times: np.ndarray, values: np.ndarray) -> None:
        self.span = (float(times[0]), float(times[-1]))
        self.ends = (values[0], values[-1])
        self.spline = CubicSpline(times, values, axis=0, bc_type="not-a-knot")

    def at(self, times: np.ndarray) -> ReferenceSample:
        t = np.asarray(times, dtype=float)[:, None]
        inside = (t >= self.span[0]) & (t <= self.span[1])
        held = np.clip(t[:, 0], *self.span)
        # From the first and last times on, the rows themselves (the spline there may
        # differ from them in the last bit).
        q = np.where(t <= self.span[0], self.ends[0],
                     np.where(t >= self.span[1], self.ends[1], self.spline(held)))
        return ReferenceSample(q, np.where(inside, self.spline(held, 1), 0.0),
                               np.where(inside, self.spline(held, 2), 0.0))


def make_reference(cfg: sc.ReferenceConfig) -> Reference:
    """The reference object for a scenario's ``reference:`` section."""
    # An overflow here (2π · 1e308 Hz, rows 1e-300 s apart) gives a reference that is not
    # finite: `first_outside` refuses it when the scenario loads, naming where.
    with np.errstate(all="ignore"):
        match cfg.kind:
            case "paper_sinusoid":
                return paper_sinusoid()
            case "step":
                return Step(cfg.initial, cfg.final, cfg.at)
            case "sinusoid":
                return Sinusoid(cfg.amplitude, 2 * np.pi * np.asarray(cfg.frequency),
                                cfg.phase, cfg.offset)
            case "constant":
                return Step(cfg.value, cfg.value, 0.0)
            case "min_jerk":
                return MinJerk(cfg.waypoints, cfg.times)
            case "csv":
                return Tabulated(*cfg.table)
    raise TypeError(f"unknown reference config {cfg!r}")


def read_csv(content: bytes, path: Path, joints: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """The table of a ``kind: csv`` reference: times (m,) and values (m, n) in the
    order of ``joints``.

    The file ``path`` (its bytes: ``content``) has a header row ``t`` then one column
    per joint named as the joint, in any order, then at least two rows of finite
    numbers with t strictly increasing from t >= 0.

    Raises
    ------
    ValueError
        One line naming the file, the row (its line) and what is wrong.
    """
    try:
        text = content.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    # newline="": the csv module splits the lines itself (LF, CRLF or CR).
    reader = csv.reader(io.StringIO(text, newline=""))
    records = _records(reader, path)
    header = [cell.strip() for cell in next(records, [])]
    if not header or header[0] != "t":
        raise ValueError(f"{path}:1: the header must be t, then one column per joint "
                         f"({', '.join(joints)}), got {', '.join(header) or 'nothing'}")
    for k, name in enumerate(header[1:], start=2):
        if name not in joints:
            raise ValueError(f"{path}:1: column {k} {name!r} is not a joint of the plant "
                             f"({', '.join(joints)})")
        if name in header[1:k - 1]:
            raise ValueError(f"{path}:1: column {k} names joint {name!r} a second time")
    missing = [name for name in joints if name not in header]
    if missing:
        raise ValueError(f"{path}:1: no column for joint {missing[0]!r} (the header is "
                         f"{', '.join(header)})")
    rows: list[list[float]] = []
    for cells in records:
        line = reader.line_num
        if not any(cell.strip() for cell in cells):
            continue  # a blank line
        if len(cells) != len(header):
            raise ValueError(f"{path}:{line}: {len(cells)} values, the header has "
                             f"{len(header)} columns")
        row = []
        for name, cell in zip(header, cells, strict=True):
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"{path}:{line}: column {name!r}: not a number, got "
                                 f"{cell.strip()!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"{path}:{line}: column {name!r}: must be finite, got "
                                 f"{cell.strip()!r}")
            row.append(value)
        if rows and row[0] <= rows[-1][0]:
            raise ValueError(f"{path}:{line}: t = {_num(row[0])} is not after the "
                             f"previous row's {_num(rows[-1][0])}: t must increase")
        if not rows and row[0] < 0:
            raise ValueError(f"{path}:{line}: t must be >= 0 (a run starts at t = 0), got "
                             f"{cells[0].strip()!r}")
        rows.append(row)
    if len(rows) < 2:
        raise ValueError(f"{path}: {len(rows)} data rows, at least 2 are needed")
    table = np.array(rows)
    order = [header.index(name) for name in joints]
    return table[:, 0], table[:, order]


def _records(reader: _csv.Reader, path: Path) -> Iterator[list[str]]:
    """The rows of ``reader``; a text the csv module refuses (a field beyond its size
    limit) as a ValueError naming the file and line."""
    try:
        yield from reader
    except csv.Error as exc:
        raise ValueError(f"{path}:{reader.line_num}: not a CSV table: {exc}") from None


def _num(value: float) -> str:
    """A number as a message shows it."""
    return f"{value:.6g}"


def _apart(value: float, limit: float) -> tuple[str, str]:
    """``value`` and ``limit`` as a message shows them, with as many significant digits
    as it takes (at least 6) for two different numbers to read differently."""
    digits = 6
    while digits < 17 and f"{value:.{digits}g}" == f"{limit:.{digits}g}":
        digits += 1
    return f"{value:.{digits}g}", f"{limit:.{digits}g}"


#: Times per evaluation of `first_outside`: its arrays stay small (a few hundred kB) however
#: long the run, so checking a reference adds little to the peak memory of a long run.
CHUNK = 4096
#: What `first_outside` calls q_d, q̇_d and q̈_d.
QUANTITIES = ("position q_d", "velocity q̇_d", "acceleration q̈_d")


def first_outside(reference: Reference, period: float, samples: int, joints: Sequence[str],
                  ranges: Sequence[tuple[float, float] | None], units: Sequence[str]) -> str | None:
    """Where ``reference`` first is not finite or leaves a limited joint's range on the
    control-period grid t_k = k · ``period``, k < ``samples`` (the times a run samples
    it): a message naming the joint, the time and the value (and the limit); None if it
    never does. q_d, q̇_d and q̈_d must be finite on every joint (the controllers use all
    three); q_d must be inside the range of every limited joint (range None: unlimited).
    """
    lower = np.array([-np.inf if r is None else r[0] for r in ranges])
    upper = np.array([np.inf if r is None else r[1] for r in ranges])
    for start in range(0, samples, CHUNK):
        times = np.arange(start, min(start + CHUNK, samples)) * period
        # An overflow (a huge frequency, rows 1e-300 s apart) is what is reported here.
        with np.errstate(all="ignore"):
            sample = reference.at(times)
        infinite = [~np.isfinite(x) for x in sample]
        # NaN compares false: a non-finite q_d is reported by `infinite`, not here.
        outside = (sample.q < lower) | (sample.q > upper)
        bad = outside | infinite[0] | infinite[1] | infinite[2]
        if not bad.any():
            continue
        k, j = np.argwhere(bad)[0]  # the earliest time, then the first joint
        at = f"at t = {_num(float(times[k]))} s"
        for name, values, mask in zip(QUANTITIES, sample, infinite, strict=True):
            if mask[k, j]:
                return (f"{joints[j]}: the reference's {name} is {float(values[k, j])} {at}: "
                        "it must be finite")
        value = float(sample.q[k, j])
        limit = float(lower[j] if value < lower[j] else upper[j])
        shown, bound = _apart(value, limit)
        side = "below its lower" if value < lower[j] else "above its upper"
        return f"{joints[j]} reaches {shown} {units[j]} {at}, {side} limit {bound} {units[j]}"
    return None
