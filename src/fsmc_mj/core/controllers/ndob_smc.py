"""Sliding-mode control with a nonlinear disturbance observer (Chen et al. 2000,
Mohammadi et al. 2013)."""

from __future__ import annotations

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.observers import DisturbanceObserver
from fsmc_mj.core.references import ReferenceSample


class NdobSMC(Controller):
    """SMC that cancels the lumped disturbance its observer estimates.

    .. math::

        s = \\dot e + C e, \\qquad
        \\tau = M(q)\\left[\\ddot q_d + C\\dot e + K s + \\varepsilon \\tanh(s/\\phi)\\right]
                + b(q, \\dot q) - f_p(q, \\dot q) - \\hat d

    with :math:`e = q_d - q` and :math:`\\hat d` the estimate of
    `fsmc_mj.core.observers.DisturbanceObserver` (gain ``observer``), fed the measured
    state and this controller's own torque of the previous period. With
    :math:`\\hat d = d` the reaching law :math:`\\dot s = -K s - \\varepsilon\\tanh(s/\\phi)`
    holds whatever the fault (the FSMC's, without its fractional term); the switching
    term then only covers the observer's error, so it is a boundary layer, not a sign
    (a chattering torque would enter the observer's residual). The estimate is reported
    as the signal ``d_hat`` (`signals`).

    Parameters
    ----------
    period : float
        Control period, s (the observer's step).
    C, K, epsilon, phi : array_like, shape (n,) or (batch, n)
        Surface gain, linear reaching gain, tanh gain and tanh width per joint.
    observer : array_like, shape (n,) or (batch, n)
        The observer's gain :math:`c_i` per joint, N·m·s/rad.
    model : DynamicsModel
        Nominal model (the controller's and the observer's).
    """

    batchable = True
    gains = ("C", "K", "epsilon", "phi", "observer")
    signals = ("d_hat",)

    def __init__(self, period: float, C=(20.0, 20.0), K=(5.0, 5.0), epsilon=(1.0, 1.0),
                 phi=(1.0, 1.0), observer=(1000.0, 1000.0),
                 model: DynamicsModel = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        self._set_gains(C=C, K=K, epsilon=epsilon, phi=phi, observer=observer)

    def _allocate(self) -> None:
        """The observer, one row per row of the gains, and the last torque."""
        self._observer = DisturbanceObserver(self.model, self.period, self.observer)
        self._tau = np.zeros(self.shape)
        self._d_hat = np.zeros(self.shape)

    def reset(self) -> None:
        self._observer.reset()
        self._tau = np.zeros(self.shape)
        self._d_hat = np.zeros(self.shape)

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        self._d_hat = self._observer.step(q, qdot, self._tau)
        e = ref.q - q
        edot = ref.qdot - qdot
        s = edot + self.C * e
        reach = self.K * s + self.epsilon * np.tanh(s / self.phi)
        accel = ref.qddot + self.C * edot + reach
        tau = self.torque_for(q, qdot, accel) - self._d_hat
        self._tau = tau.copy()
        return Command(tau, s)

    def report(self) -> tuple[np.ndarray, ...]:
        return (self._d_hat,)
