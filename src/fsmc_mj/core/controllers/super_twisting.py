"""Super-twisting sliding-mode control: a second-order sliding mode with a continuous
command (Levant 1993; Lyapunov analysis: Moreno & Osorio 2012)."""

from __future__ import annotations

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.references import ReferenceSample


class SuperTwisting(Controller):
    """Super-twisting controller on the linear surface of the conventional SMC.

    With :math:`e = q_d - q`, the surface :math:`s = \\dot e + \\lambda e` and

    .. math::

        a = \\ddot q_d + \\lambda \\dot e + k_1 |s|^{1/2}\\,\\mathrm{sign}(s) + v,
        \\qquad \\dot v = k_2\\,\\mathrm{sign}(s), \\qquad
        \\tau = M(q)\\,a + b(q, \\dot q) - f_p(q, \\dot q)

    Fault-free and on the nominal model, :math:`\\ddot e = \\ddot q_d - a` gives the
    super-twisting algorithm :math:`\\dot s = -k_1 |s|^{1/2}\\mathrm{sign}(s) + z`,
    :math:`\\dot z = -k_2\\,\\mathrm{sign}(s)` with :math:`z = -v`: s and ṡ reach 0 in
    finite time for any :math:`k_1, k_2 > 0`, and a perturbation :math:`d` of ṡ with
    :math:`|\\dot d| \\le L` is rejected exactly (s = ṡ = 0 in finite time) when
    :math:`k_2 > L` and :math:`k_1^2 \\ge 4L(k_2 + L)/(k_2 - L)` (Levant's sufficient
    condition; J. A. Moreno and M. Osorio, "Strict Lyapunov functions for the
    super-twisting algorithm", IEEE Trans. Automatic Control 57(4), 2012, give the
    Lyapunov function and a bound of the convergence time). The sign
    acts only through the integral v, so the command is continuous in time, unlike
    the :math:`k\\,\\mathrm{sign}(s)` of `fsmc_mj.core.controllers.SMC`. The algorithm is
    A. Levant's, "Sliding order and sliding accuracy in sliding mode control",
    Int. J. Control 58(6), 1993.

    Discretisation: the command of period j uses :math:`v_j`, and :math:`v` is then
    integrated by forward Euler over the control period T,
    :math:`v_{j+1} = v_j + T\\,k_2\\,\\mathrm{sign}(s_j)`, :math:`v_0 = 0`. On the
    surface the sampled algorithm keeps :math:`|s|` of order :math:`k_2 T^2`, so the
    command moves by :math:`O(T)` from one period to the next.

    Parameters
    ----------
    period : float
        Control period T, s (the step of the integral v).
    lam, k1, k2 : array_like, shape (n,) or (batch, n)
        Surface slope λ, square-root gain k₁ and integral gain k₂ per joint (per row of
        a batch).
    model : DynamicsModel
        Nominal model.
    """

    batchable = True
    gains = ("lam", "k1", "k2")

    def __init__(self, period: float, lam=(20.0, 20.0), k1=(30.0, 30.0),
                 k2=(300.0, 300.0), model: DynamicsModel = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        self._set_gains(lam=lam, k1=k1, k2=k2)

    def _allocate(self) -> None:
        self.reset()

    def reset(self) -> None:
        #: The integral term v, one per joint (and row).
        self.v = np.zeros(self.shape)

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        s = edot + self.lam * e
        sign = np.sign(s)
        accel = ref.qddot + self.lam * edot + self.k1 * np.sqrt(np.abs(s)) * sign + self.v
        self.v = self.v + self.period * self.k2 * sign
        return Command(self.torque_for(q, qdot, accel), s)
