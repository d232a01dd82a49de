"""Per-step cost of the online fractional operators of `fsmc_mj.core.fractional`.

What is measured is the **marginal** cost at history length n: the operator is first
brought to ``n - k`` samples (untimed), then the wall time of the next ``k`` calls to
`Caputo.step` (k = 1000 unless the budget forces fewer) is divided by k. For the
full-memory methods (``l1``, ``gl``) this is the cost of step n, which grows like n;
for the others it should not depend on n.

The warm-up uses `Caputo.advance`, which fills the history buffers of ``l1``, ``gl``
and ``gl_short`` directly and runs ``soe`` in blocks (``oustaloup`` steps one sample
at a time). A cell whose projected time (warm-up plus timed steps, extrapolated from
the previous, shorter cell: linearly in n for full-memory methods) exceeds
``max_seconds_per_cell`` is shortened to fewer timed steps (at least 20) or skipped;
one whose history would exceed ``max_bytes`` is skipped. The input is a sinusoid per
channel (a constant input would drive decaying states into subnormal numbers).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from fsmc_mj.core.fractional import METHODS, Caputo

_MIN_TIMED = 20
_CHUNK_VALUES = 1 << 22  # samples x channels generated at once (32 MB)


def _signal(start: int, count: int, dt: float, phases: np.ndarray) -> np.ndarray:
    t = (start + np.arange(count))[:, None] * dt
    return np.sin(2.0 * np.pi * 0.5 * t + phases)


def _cell(
    method: str,
    width: int,
    n: int,
    timed: int,
    alpha: float,
    dt: float,
) -> tuple[float, float]:
    """(µs per step over the last ``timed`` of n steps, warm-up seconds per sample)."""
    op = Caputo(alpha, dt, method, channels=width)
    phases = np.linspace(0.0, np.pi, width)
    warm = n - timed
    chunk = max(1, _CHUNK_VALUES // width)
    start = time.perf_counter()
    for first in range(0, warm, chunk):
        op.advance(_signal(first, min(chunk, warm - first), dt, phases))
    warm_seconds = time.perf_counter() - start
    rows = list(_signal(warm, timed, dt, phases))
    start = time.perf_counter()
    for row in rows:
        op.step(row)
    elapsed = time.perf_counter() - start
    return elapsed / timed * 1e6, warm_seconds / max(warm, 1)


def run(
    sizes: Sequence[int] = (1_000, 10_000, 100_000, 600_000),
    channels: Iterable[int] = (2, 1000),
    methods: Iterable[str] = METHODS,
    max_seconds_per_cell: float = 20.0,
    *,
    timed_steps: int = 1000,
    alpha: float = 0.5,
    dt: float = 1e-3,
    max_bytes: float = 2e9,
) -> list[dict[str, Any]]:
    """Measure µs per step for every (method, channels, n).

    Parameters
    ----------
    sizes : sequence of int
        History lengths n (step counts) at which the marginal cost is measured.
    channels : iterable of int
        Channel counts (2: the arm; 1000: a batch).
    methods : iterable of str
        Operator methods, default all of `METHODS`.
    max_seconds_per_cell : float
        Time budget of one cell (warm-up + timed steps), s.
    timed_steps : int
        Steps timed at the end of each cell (fewer if the budget requires).
    alpha, dt : float
        Order and step of the operators.
    max_bytes : float
        Largest history (with growth slack) a full-memory method may allocate.

    Returns
    -------
    list of dict
        One row per cell: ``method``, ``channels``, ``n``, ``us_per_step`` (None if
        skipped), ``timed_steps``, ``warmup_s`` and ``status`` (``"ok"`` or
        ``"skipped (...)"``).
    """
    rows: list[dict[str, Any]] = []
    for width in channels:
        for method in methods:
            full = Caputo(alpha, dt, method, channels=1).full_memory
            previous: tuple[int, float, float] | None = None  # n, µs/step, s/warm sample
            for n in sorted(sizes):
                row: dict[str, Any] = {"method": method, "channels": width, "n": n}
                timed = min(timed_steps, n)
                history = 8.0 * width * 2 * n  # float64, doubling slack
                if full and history > max_bytes:
                    rows.append(
                        row
                        | {"us_per_step": None, "timed_steps": 0, "warmup_s": None}
                        | {"status": f"skipped (needs {history / 1e9:.1f} GB)"}
                    )
                    continue
                if previous is not None:
                    last_n, last_us, warm_rate = previous
                    per_step = last_us * 1e-6 * (n / last_n if full else 1.0)
                    warm_cost = warm_rate * (n - timed)
                    if warm_cost + timed * per_step > max_seconds_per_cell:
                        timed = int((max_seconds_per_cell - warm_cost) / per_step)
                    if timed < _MIN_TIMED:
                        projected = warm_cost + min(timed_steps, n) * per_step
                        rows.append(
                            row
                            | {"us_per_step": None, "timed_steps": 0, "warmup_s": None}
                            | {"status": f"skipped (projected {projected:.0f} s)"}
                        )
                        continue
                us, warm_rate = _cell(method, width, n, timed, alpha, dt)
                previous = (n, us, warm_rate)
                rows.append(
                    row
                    | {"us_per_step": us, "timed_steps": timed}
                    | {"warmup_s": warm_rate * (n - timed), "status": "ok"}
                )
    return rows


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown tables (one per channel count) of µs per step: methods × n."""
    out = []
    for width in dict.fromkeys(r["channels"] for r in rows):
        part = [r for r in rows if r["channels"] == width]
        sizes = list(dict.fromkeys(r["n"] for r in part))
        out.append(f"µs per step at step n, {width} channels\n")
        out.append("| method | " + " | ".join(f"n = {n:,}" for n in sizes) + " |")
        out.append("|---" * (len(sizes) + 1) + "|")
        for method in dict.fromkeys(r["method"] for r in part):
            cells = {r["n"]: r for r in part if r["method"] == method}
            text = []
            for n in sizes:
                r = cells[n]
                if r["us_per_step"] is None:
                    text.append(r["status"])
                else:
                    steps = "" if r["timed_steps"] >= 1000 else f" ({r['timed_steps']} steps)"
                    text.append(f"{_round(r['us_per_step'])}{steps}")
            out.append(f"| {method} | " + " | ".join(text) + " |")
        out.append("")
    return "\n".join(out)


def _round(us: float) -> str:
    """Three significant digits, without exponent notation."""
    digits = max(0, 2 - math.floor(math.log10(us))) if us > 0 else 0
    return f"{us:,.{digits}f}"
