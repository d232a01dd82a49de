"""The controller interface shared by SMC, FSMC, PD and user controllers."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from fsmc_mj.model import PAPER, ModelParams, computed_torque
from fsmc_mj.references import ReferenceSample


class Command(NamedTuple):
    """What a controller returns each control period.

    ``tau``: commanded joint torques, shape (2,). ``s``: the sliding variable
    (zeros for controllers without one), shape (2,).
    """

    tau: np.ndarray
    s: np.ndarray


class Controller(ABC):
    """A joint-torque controller, called once per control period.

    Subclasses implement `compute`; state that must persist between periods
    (fractional memory) lives in the object and is cleared by `reset`. A
    controller sees only the measured state, the reference and its own nominal
    model `params` (the paper's eq. 8 with its own coefficients), never the
    simulator's internals.

    Parameters
    ----------
    period : float
        Control period, s.
    params : ModelParams
        The controller's nominal model.
    """

    def __init__(self, period: float, params: ModelParams = PAPER) -> None:
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self.period = float(period)
        self.params = params

    @abstractmethod
    def compute(
        self, t: float, q: np.ndarray, qdot: np.ndarray, ref: ReferenceSample
    ) -> Command:
        """Torque for the control period starting at time ``t``."""

    def reset(self) -> None:  # noqa: B027 - stateless controllers need no reset
        """Forget all memory (start of a new run)."""

    def torque_for(self, q: np.ndarray, qdot: np.ndarray, accel: np.ndarray) -> np.ndarray:
        """τ = M(q) a + B(q, q̇) q̇ + G(q) from the nominal model (eq. 7)."""
        return computed_torque(q, qdot, accel, self.params)
