"""Nonsingular fast terminal sliding-mode control (Yang & Yang 2011): the error reaches
zero in finite time on the surface, with no negative power of the error rate."""

from __future__ import annotations

from collections.abc import Hashable

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.references import ReferenceSample


def signed_power(x: np.ndarray, p: float) -> np.ndarray:
    """:math:`|x|^p\\,\\mathrm{sign}(x)`, element-wise (0 at 0 for p > 0)."""
    return np.abs(x) ** p * np.sign(x)


class TerminalSMC(Controller):
    """Nonsingular fast terminal sliding-mode controller.

    Surface (L. Yang and J. Yang, "Nonsingular fast terminal sliding-mode control for
    nonlinear dynamical systems", Int. J. Robust and Nonlinear Control 21(16), 2011),
    with :math:`e = q_d - q`:

    .. math::

        s = e + k_1 |e|^{\\gamma_1}\\mathrm{sign}(e) + k_2 |\\dot e|^{\\gamma_2}
            \\mathrm{sign}(\\dot e), \\qquad 1 < \\gamma_2 < 2, \\quad
            \\gamma_1 > \\gamma_2

    Its time derivative is :math:`\\dot s = \\dot e\\,(1 + k_1\\gamma_1|e|^{\\gamma_1-1})
    + k_2\\gamma_2|\\dot e|^{\\gamma_2-1}\\,\\ddot e`. The equivalent control cancels
    the first term through :math:`\\ddot e` without dividing by
    :math:`|\\dot e|^{\\gamma_2-1}` (since :math:`|\\dot e|^{\\gamma_2-1}
    |\\dot e|^{2-\\gamma_2}\\mathrm{sign}(\\dot e) = \\dot e`), and the reaching law
    :math:`\\kappa s + \\eta\\,\\mathrm{sign}(s)` is added to the acceleration:

    .. math::

        a = \\ddot q_d + \\frac{1}{k_2\\gamma_2}|\\dot e|^{2-\\gamma_2}
            \\mathrm{sign}(\\dot e)\\left(1 + k_1\\gamma_1|e|^{\\gamma_1-1}\\right)
            + \\kappa s + \\eta\\,\\mathrm{sign}(s), \\qquad
        \\tau = M(q)\\,a + b(q, \\dot q) - f_p(q, \\dot q)

    Fault-free and on the nominal model (:math:`\\ddot e = \\ddot q_d - a`) this gives
    :math:`\\dot s = -k_2\\gamma_2|\\dot e|^{\\gamma_2-1}(\\kappa s +
    \\eta\\,\\mathrm{sign}(s))`, so :math:`V = s^2/2` never increases; where
    :math:`\\dot e = 0` off the surface, :math:`\\ddot e = -(\\kappa s +
    \\eta\\,\\mathrm{sign}(s)) \\ne 0` moves the state on, so the surface is reached
    (the argument of Feng, Yu & Man 2002, "Non-singular terminal sliding mode control
    of rigid manipulators", Automatica 38(12)). On :math:`s = 0`,
    :math:`\\dot e = -\\mathrm{sign}(e)\\,((|e| + k_1|e|^{\\gamma_1})/k_2)^{1/\\gamma_2}`:
    e reaches 0 in the finite time
    :math:`\\int_0^{|e_0|} (k_2/(x + k_1 x^{\\gamma_1}))^{1/\\gamma_2}\\,dx`, fast far
    from 0 through :math:`k_1 x^{\\gamma_1}`.

    The law has no singularity: its only powers, :math:`2 - \\gamma_2 \\in (0, 1)` and
    :math:`\\gamma_1 - 1 > 0`, are positive, so each power is finite, and 0 where
    its base is (:math:`\\dot e = 0`, :math:`e = 0`), and nothing is divided by the vanishing
    factor :math:`|\\dot e|^{\\gamma_2-1}` of ṡ. In discrete time the state therefore
    passes through :math:`\\dot e = 0` (a sample exactly at 0 gives
    :math:`0^{2-\\gamma_2}\\cdot 0 = 0`), and the sign term, sampled once per control
    period T, keeps s within about :math:`k_2\\gamma_2|\\dot e|^{\\gamma_2-1}\\eta T` of
    the surface.

    Parameters
    ----------
    period : float
        Control period, s.
    gamma1, gamma2 : float
        Exponents, 1 < γ₂ < 2 and γ₁ > γ₂.
    k1, k2, kappa, eta : array_like, shape (n,) or (batch, n)
        Surface gains k₁ ≥ 0 and k₂ > 0, linear and switching reaching gains κ, η ≥ 0,
        per joint (per row of a batch).
    model : DynamicsModel
        Nominal model.
    """

    batchable = True
    gains = ("k1", "k2", "kappa", "eta")

    def __init__(self, period: float, gamma1: float = 1.5, gamma2: float = 1.2,
                 k1=(1.0, 1.0), k2=(0.05, 0.05), kappa=(300.0, 300.0), eta=(0.1, 0.1),
                 model: DynamicsModel = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        if not 1.0 < gamma2 < 2.0:
            raise ValueError(f"gamma2 must be in (1, 2), got {gamma2}")
        if not gamma1 > gamma2:
            raise ValueError(f"gamma1 must be greater than gamma2 ({gamma2}), got {gamma1}")
        self.gamma1, self.gamma2 = float(gamma1), float(gamma2)
        self._set_gains(k1=k1, k2=k2, kappa=kappa, eta=eta)

    def _structure(self) -> tuple[Hashable, ...]:
        return (self.gamma1, self.gamma2)

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        g1, g2 = self.gamma1, self.gamma2
        s = e + self.k1 * signed_power(e, g1) + self.k2 * signed_power(edot, g2)
        equivalent = (signed_power(edot, 2.0 - g2) * (1.0 + self.k1 * g1 * np.abs(e) ** (g1 - 1.0))
                      / (self.k2 * g2))
        accel = ref.qddot + equivalent + self.kappa * s + self.eta * np.sign(s)
        return Command(self.torque_for(q, qdot, accel), s)
