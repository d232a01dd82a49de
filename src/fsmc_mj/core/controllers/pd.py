"""Computed-torque PD: the baseline a practitioner would pick instead of SMC."""

from __future__ import annotations

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.references import ReferenceSample


class PD(Controller):
    """Computed-torque PD on the nominal model (not in the paper).

    .. math::

        T = M(q)\\left[\\ddot q_d + K_d \\dot e + K_p e\\right] + B(q, \\dot q)\\dot q + G(q)

    Fault-free and on the nominal model the error obeys
    :math:`\\ddot e + K_d \\dot e + K_p e = 0`. Its sliding variable is reported
    as zero.

    Parameters
    ----------
    period : float
        Control period, s.
    kp, kd : array_like, shape (n,) or (batch, n)
        Gains per joint (per row of a batch).
    model : DynamicsModel
        Nominal model.
    """

    batchable = True
    gains = ("kp", "kd")

    def __init__(self, period: float, kp=(400.0, 400.0), kd=(40.0, 40.0),
                 model: DynamicsModel = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        self._set_gains(kp=kp, kd=kd)

    def _allocate(self) -> None:
        self._zero = np.zeros(self.shape)

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        accel = ref.qddot + self.kd * edot + self.kp * e
        return Command(self.torque_for(q, qdot, accel), self._zero)
