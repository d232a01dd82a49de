"""External disturbance ω of eq. (7): a generalized force added to the joints.

``make_disturbance(cfg, seed, period)(t) -> ndarray (n,)``, one value per joint of the
plant the section was validated for (`fsmc_mj.core.scenario.PerJoint`), applied through MuJoCo's
``qfrc_applied`` and held over each control period like the torque. It is called
once per control period, in order: a noise disturbance draws one sample per call.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fsmc_mj.core import scenario as sc
from fsmc_mj.core.references import Sinusoid

#: Separates the disturbance's random stream from the fault layer's (same seed).
_STREAM = 0xD157


def make_disturbance(cfg: sc.DisturbanceConfig, seed: int = 0, period: float = 1e-3
                     ) -> Callable[[float], np.ndarray]:
    """ω(t) for a scenario's ``disturbance:`` section (a fresh generator each call).

    Parameters
    ----------
    cfg : Disturbance
        The scenario's ``disturbance:`` section.
    seed : int
        The scenario's seed (noise).
    period : float
        Control period, s (the default width of an impulse).
    """
    match cfg:
        case sc.NoDisturbance():
            zero = np.zeros(cfg.joints)
            return lambda t: zero
        case sc.ConstantDisturbance():
            value = np.asarray(cfg.value, dtype=float)
            return lambda t: value
        case sc.SinusoidDisturbance():
            wave = Sinusoid(cfg.amplitude, 2 * np.pi * np.asarray(cfg.frequency), cfg.phase,
                            cfg.offset)
            return lambda t: wave(t).q
        case sc.StepDisturbance():
            value, at = np.asarray(cfg.value, dtype=float), cfg.at
            zero = np.zeros_like(value)
            # The same rounding allowance as fault windows: t is k·T.
            return lambda t: value if t + 1e-9 >= at else zero
        case sc.ImpulseDisturbance():
            value, start = np.asarray(cfg.value, dtype=float), cfg.at
            end = start + (cfg.duration if cfg.duration is not None else period)
            zero = np.zeros_like(value)
            return lambda t: value if start <= t + 1e-9 < end else zero
        case sc.NoiseDisturbance():
            rng = np.random.default_rng([seed, _STREAM])
            mean, std = np.asarray(cfg.mean, dtype=float), np.asarray(cfg.std, dtype=float)
            return lambda t: mean + std * rng.standard_normal(len(std))
    raise TypeError(f"unknown disturbance config {cfg!r}")
