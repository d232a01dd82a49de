"""Joint references q_d(t) with their first two derivatives.

Each reference is a small callable object: ``ref(t) -> ReferenceSample``.
`make_reference` builds one from a scenario's ``reference:`` section.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fsmc_mj.core import scenario as sc


class ReferenceSample(NamedTuple):
    """q_d, q̇_d, q̈_d at one instant, each of shape (n,) (one value per joint)."""

    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray


class Sinusoid:
    """q_d = offset + A sin(ω t + φ), ω = 2π f, per joint."""

    def __init__(self, amplitude, omega, phase, offset) -> None:
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.omega = np.asarray(omega, dtype=float)
        self.phase = np.asarray(phase, dtype=float)
        self.offset = np.asarray(offset, dtype=float)

    def __call__(self, t: float) -> ReferenceSample:
        arg = self.omega * t + self.phase
        sin, cos = np.sin(arg), np.cos(arg)
        a = self.amplitude
        return ReferenceSample(
            self.offset + a * sin, a * self.omega * cos, -a * self.omega**2 * sin
        )


def paper_sinusoid() -> Sinusoid:
    """The paper's references (section 4.2): q_1d = cos(π t), q_2d = sin(π t)."""
    return Sinusoid(amplitude=(1.0, 1.0), omega=(np.pi, np.pi), phase=(np.pi / 2, 0.0), offset=0)


class Step:
    """q_d = initial for t < at, final from then on; q̇_d = q̈_d = 0."""

    def __init__(self, initial, final, at: float) -> None:
        self.initial = np.asarray(initial, dtype=float)
        self.final = np.asarray(final, dtype=float)
        self.at = float(at)
        self._zero = np.zeros_like(self.final)

    def __call__(self, t: float) -> ReferenceSample:
        q = self.final if t >= self.at else self.initial
        return ReferenceSample(q.copy(), self._zero.copy(), self._zero.copy())


def make_reference(cfg: sc.ReferenceConfig) -> Sinusoid | Step:
    """The reference object for a scenario's ``reference:`` section."""
    match cfg:
        case sc.PaperSinusoid():
            return paper_sinusoid()
        case sc.StepReference():
            return Step(cfg.initial, cfg.final, cfg.at)
        case sc.SinusoidReference():
            return Sinusoid(cfg.amplitude, 2 * np.pi * np.asarray(cfg.frequency), cfg.phase,
                            cfg.offset)
        case sc.ConstantReference():
            return Step(cfg.value, cfg.value, 0.0)
    raise TypeError(f"unknown reference config {cfg!r}")
