"""Fractional-order PID, PI^λD^μ (Podlubny 1999), in computed-torque form."""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.fractional import Caputo
from fsmc_mj.core.references import ReferenceSample


def _order(name: str, value: float) -> float:
    value = float(value)
    if not 0.0 < value <= 1.0:
        raise ValueError(f"{name} must be in (0, 1], got {value}")
    return value


class FractionalPIDTerms:
    """The fractional integral :math:`I^\\lambda e = D^{-\\lambda} e` and derivative
    :math:`D^\\mu e` of PI^λD^μ, one online operator per channel.

    The project's operators are Caputo derivatives (`fsmc_mj.core.fractional`); the
    integral is one of them applied to the integral of e: with
    :math:`y(t) = \\int_0^t e`, :math:`y(0) = 0`,

    .. math::

        D^{1-\\lambda} y(t) = \\frac{1}{\\Gamma(\\lambda)}
            \\int_0^t \\frac{e(\\tau)}{(t - \\tau)^{1-\\lambda}}\\,d\\tau = I^\\lambda e(t)

    (Caputo of order 1 − λ), y by the trapezoidal rule. λ = 1 is y itself (the integer
    integral), μ = 1 the measured rate ė itself (the integer derivative).

    Parameters
    ----------
    lam, mu : float
        Orders in (0, 1].
    period : float
        Step of the operators (the control period), s.
    shape : tuple of int
        Shape of e: (n,), or (batch, n).
    method : str
        Operator of `fsmc_mj.core.fractional.Caputo`.
    options : dict, optional
        Options of the operator.
    """

    def __init__(self, lam: float, mu: float, period: float, shape: tuple[int, ...],
                 method: str, options: dict[str, Any] | None = None) -> None:
        lam, mu = _order("lambda", lam), _order("mu", mu)
        options = dict(options or {})
        self.period, self.shape = period, shape
        self._integral = (None if lam == 1.0 else
                          Caputo(1.0 - lam, period, method=method, channels=shape, **options))
        self._derivative = (None if mu == 1.0 else
                            Caputo(mu, period, method=method, channels=shape, **options))
        self.reset()

    @property
    def fractional(self) -> bool:
        """Whether either order is below 1 (an operator with memory is used)."""
        return self._integral is not None or self._derivative is not None

    def reset(self) -> None:
        """Forget the history (start of a new run)."""
        for operator in (self._integral, self._derivative):
            if operator is not None:
                operator.reset()
        self._y: np.ndarray | None = None
        self._e = np.zeros(self.shape)

    def step(self, e: np.ndarray, edot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:math:`(I^\\lambda e, D^\\mu e)` at this step, e and ė of shape `shape`."""
        # Trapezoidal y_k = y_{k-1} + T (e_k + e_{k-1}) / 2, y_0 = 0.
        y = np.zeros(self.shape) if self._y is None else (
            self._y + 0.5 * self.period * (e + self._e))
        self._y, self._e = y, e.copy()
        integral = y if self._integral is None else self._integral.step(y)
        derivative = edot if self._derivative is None else self._derivative.step(e)
        return integral, derivative


class FractionalPID(Controller):
    """Fractional-order PID (Podlubny 1999, PI^λD^μ) on the nominal model.

    .. math::

        \\tau = M(q)\\left[\\ddot q_d + K_p e + K_i D^{-\\lambda} e + K_d D^\\mu e\\right]
                + b(q, \\dot q) - f_p(q, \\dot q)

    with :math:`e = q_d - q`, 0 < λ, μ ≤ 1 (`FractionalPIDTerms`; λ = μ = 1 is the
    integer computed-torque PID). Fault-free on the nominal model the error obeys the
    linear fractional-order equation
    :math:`\\ddot e + K_d D^\\mu e + K_p e + K_i D^{-\\lambda} e = 0`, whose
    characteristic function :math:`s^2 + K_d s^\\mu + K_p + K_i s^{-\\lambda}` is
    Podlubny's; the computed-torque form is the one of the project's other laws (SMC,
    FSMC, PD), so a comparison differs in the law alone. Its sliding variable is
    reported as zero.

    Parameters
    ----------
    period : float
        Control period, s (the fractional operators' step).
    lam, mu : float
        Integral order λ and derivative order μ, in (0, 1].
    kp, ki, kd : array_like, shape (n,) or (batch, n)
        Gains per joint (per row of a batch).
    method : str
        Fractional operator (``soe``, ``l1``, ``gl``, ``gl_short``, ``oustaloup``).
    options : dict
        Options of the fractional operator.
    model : DynamicsModel
        Nominal model.
    """

    gains = ("kp", "ki", "kd")

    @property
    def batchable(self) -> bool:  # type: ignore[override]
        """Integer orders, or ``soe``: the other methods' history sums are BLAS products
        whose rounding depends on the width of a stack."""
        return self.method == "soe" or not self._terms.fractional

    def __init__(self, period: float, lam: float = 0.9, mu: float = 0.9,
                 kp=(400.0, 400.0), ki=(400.0, 400.0), kd=(40.0, 40.0),
                 method: str = "soe", options: dict[str, Any] | None = None,
                 model: DynamicsModel = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        self.lam, self.mu = _order("lambda", lam), _order("mu", mu)
        self.method = method
        self.options = dict(options or {})
        self._set_gains(kp=kp, ki=ki, kd=kd)

    def _allocate(self) -> None:
        """The fractional operators, one channel per joint and row (``self.shape``)."""
        self._terms = FractionalPIDTerms(self.lam, self.mu, self.period, self.shape,
                                         self.method, self.options)
        self._zero = np.zeros(self.shape)

    def _structure(self) -> tuple[Hashable, ...]:
        return (self.lam, self.mu, self.method, repr(sorted(self.options.items())))

    def reset(self) -> None:
        self._terms.reset()

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        integral, derivative = self._terms.step(e, edot)
        accel = ref.qddot + self.kp * e + self.ki * integral + self.kd * derivative
        return Command(self.torque_for(q, qdot, accel), self._zero)

