"""External disturbance ω of eq. (7): a generalized force added to the joints.

``make_disturbance(cfg)(t) -> ndarray (2,)``, applied through MuJoCo's
``qfrc_applied`` and held over each control period like the torque.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fsmc_mj import scenario as sc
from fsmc_mj.references import Sinusoid


def make_disturbance(cfg: sc.Disturbance) -> Callable[[float], np.ndarray]:
    """ω(t) for a scenario's ``disturbance:`` section."""
    match cfg:
        case sc.NoDisturbance():
            zero = np.zeros(2)
            return lambda t: zero
        case sc.ConstantDisturbance():
            value = np.asarray(cfg.value, dtype=float)
            return lambda t: value
        case sc.SinusoidDisturbance():
            wave = Sinusoid(cfg.amplitude, 2 * np.pi * np.asarray(cfg.frequency), cfg.phase,
                            cfg.offset)
            return lambda t: wave(t).q
    raise TypeError(f"unknown disturbance config {cfg!r}")
