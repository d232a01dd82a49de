"""Adaptive-gain sliding-mode control: the switching gain grows while the state is off
the surface and shrinks back on it (Plestan, Shtessel, Brégeault & Poznyak 2010)."""

from __future__ import annotations

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.references import ReferenceSample


class AdaptiveSMC(Controller):
    """Sliding-mode controller whose switching gain is adapted online.

    With :math:`e = q_d - q` and the surface :math:`s = \\dot e + \\lambda e`:

    .. math::

        a = \\ddot q_d + \\lambda \\dot e + \\hat k\\,\\mathrm{sat}(s/\\phi), \\qquad
        \\dot{\\hat k} = \\gamma\\,|s|\\,\\mathrm{sign}(|s| - \\varepsilon), \\qquad
        k_0 \\le \\hat k \\le k_{max}, \\qquad
        \\tau = M(q)\\,a + b(q, \\dot q) - f_p(q, \\dot q)

    with :math:`\\mathrm{sat}(x) = \\max(-1, \\min(1, x))` and
    :math:`\\hat k(0) = k_0`. This is the first adaptation law of F. Plestan,
    Y. Shtessel, V. Brégeault and A. Poznyak, "New methodologies for adaptive sliding
    mode control", Int. J. Control 83(9), 2010 (there with sign(s) and the floor μ,
    here :math:`k_0`): the gain grows while :math:`|s| > \\varepsilon` and decreases
    inside that band, so it settles near the smallest value that keeps
    :math:`|s| \\le \\varepsilon` against the actual perturbation, instead of a worst
    case chosen beforehand. :math:`\\varepsilon = 0` gives the plain
    :math:`\\dot{\\hat k} = \\gamma |s|`. The ceiling :math:`k_{max}` keeps the gain
    bounded when no gain can hold :math:`|s| \\le \\varepsilon` (an actuator that is lost).

    Fault-free and on the nominal model, :math:`\\dot s = -\\hat k\\,\\mathrm{sat}(s/\\phi)`:
    s enters the boundary layer :math:`|s| \\le \\phi` in a time at most
    :math:`|s(0)|/k_0` and then decays like :math:`e^{-\\hat k t/\\phi}`; once
    :math:`|s| < \\varepsilon` the gain only decreases, by at most
    :math:`\\gamma \\int |s|\\,dt`, which is finite, so it neither grows nor drifts away.

    Discretisation: the command of period j uses :math:`\\hat k_j`, and the gain is
    then integrated by forward Euler over the control period T and clipped,
    :math:`\\hat k_{j+1} = \\min(k_{max}, \\max(k_0, \\hat k_j + T\\gamma|s_j|
    \\mathrm{sign}(|s_j| - \\varepsilon)))`. The adapted gain is the controller's state
    (`gain`), back to :math:`k_0` on `reset`.

    Parameters
    ----------
    period : float
        Control period T, s (the step of the adaptation).
    lam, k0, k_max, gamma, epsilon, phi : array_like, shape (n,) or (batch, n)
        Surface slope λ, initial and least gain k₀, greatest gain, adaptation rate γ,
        the band ε of |s| the adaptation aims at, and the boundary layer φ, per joint
        (per row of a batch).
    model : DynamicsModel
        Nominal model.
    """

    batchable = True
    gains = ("lam", "k0", "k_max", "gamma", "epsilon", "phi")

    def __init__(self, period: float, lam=(20.0, 20.0), k0=(5.0, 5.0),
                 k_max=(500.0, 500.0), gamma=(200.0, 200.0), epsilon=(0.005, 0.005),
                 phi=(0.05, 0.05), model: DynamicsModel = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        self._set_gains(lam=lam, k0=k0, k_max=k_max, gamma=gamma, epsilon=epsilon, phi=phi)

    def _allocate(self) -> None:
        self.reset()

    def reset(self) -> None:
        #: The adapted gain k̂, one per joint (and row).
        self.gain = self.k0.copy()

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        s = edot + self.lam * e
        accel = ref.qddot + self.lam * edot + self.gain * np.clip(s / self.phi, -1.0, 1.0)
        size = np.abs(s)
        grown = self.gain + self.period * self.gamma * size * np.sign(size - self.epsilon)
        self.gain = np.clip(grown, self.k0, self.k_max)
        return Command(self.torque_for(q, qdot, accel), s)
