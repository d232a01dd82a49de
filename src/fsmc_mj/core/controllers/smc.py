"""Conventional sliding-mode control, the paper's eq. (9)–(10)."""

from __future__ import annotations

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.references import ReferenceSample


class SMC(Controller):
    """Sliding-mode controller of eq. (10).

    .. math::

        s = \\dot e + \\lambda e, \\qquad
        T_1 = M(q)\\left[\\ddot q_d + \\lambda \\dot e + k\\,\\mathrm{sign}(s)\\right]
              + B(q, \\dot q)\\dot q + G(q)

    with :math:`e = q_d - q`. Fault-free and on the nominal model this gives
    :math:`\\dot s = -k\\,\\mathrm{sign}(s)`. The paper prints λ = 1 and k = 1
    (":math:`S_1 = \\dot e + e`" and ":math:`\\mathrm{sign}(S_1)`").

    Parameters
    ----------
    period : float
        Control period, s.
    lam, k : array_like, shape (n,) or (batch, n)
        Surface slope λ and switching gain k per joint (per row of a batch).
    model : DynamicsModel
        Nominal model.
    """

    batchable = True
    gains = ("lam", "k")

    def __init__(self, period: float, lam=(1.0, 1.0), k=(1.0, 1.0),
                 model: DynamicsModel = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        self._set_gains(lam=lam, k=k)

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        s = edot + self.lam * e
        accel = ref.qddot + self.lam * edot + self.k * np.sign(s)
        return Command(self.torque_for(q, qdot, accel), s)
