"""Fractional-order sliding-mode control, the paper's eq. (11)–(16), derived consistently."""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, DynamicsModel
from fsmc_mj.core.fractional import DERIVATIVES, Caputo, Derivative
from fsmc_mj.core.references import ReferenceSample


class FractionalTerms:
    """The fractional parts of eq. (11)–(13): :math:`D^\alpha e` and
    :math:`D^{1+\alpha} e`, one online operator per channel.

    ``derivative`` says how :math:`D^{1+\alpha} e` is formed (`FSMC` explains the two
    ways): ``"caputo"``, a Caputo operator of order 1 + α, or ``"difference"``, the
    backward difference of :math:`D^\alpha e` over one step.

    Parameters
    ----------
    alpha : float
        Fractional order, 0 < α < 1.
    period : float
        Step of the operators (the control period), s.
    shape : tuple of int
        Shape of e: (n,), or (batch, n).
    method : str
        Operator of `fsmc_mj.core.fractional.Caputo`.
    derivative : {"caputo", "difference"}
    options : dict, optional
        Options of the operator.
    """

    def __init__(self, alpha: float, period: float, shape: tuple[int, ...], method: str,
                 derivative: str, options: dict[str, Any] | None = None) -> None:
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        if derivative not in DERIVATIVES:
            raise ValueError(f"derivative must be one of {DERIVATIVES}, got {derivative!r}")
        options = dict(options or {})
        self.period, self.shape = period, shape
        self._d_alpha = Caputo(alpha, period, method=method, channels=shape, **options)
        self._d_one_alpha = (
            Caputo(1.0 + alpha, period, method=method, channels=shape, **options)
            if derivative == "caputo"
            else None
        )
        self._previous = np.zeros(shape)

    def reset(self) -> None:
        """Forget the history (start of a new run)."""
        self._d_alpha.reset()
        if self._d_one_alpha is not None:
            self._d_one_alpha.reset()
        self._previous = np.zeros(self.shape)

    def step(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:math:`(D^\alpha e, D^{1+\alpha} e)` at this step, e of shape `shape`."""
        d_alpha = self._d_alpha.step(e)
        if self._d_one_alpha is not None:
            return d_alpha, self._d_one_alpha.step(e)
        # The Caputo D^α e is 0 at t = 0, so starting from zero history is exact.
        d_one_alpha = (d_alpha - self._previous) / self.period
        self._previous = d_alpha.copy()
        return d_alpha, d_one_alpha


class FSMC(Controller):
    """Fractional-order sliding-mode controller.

    Surface, eq. (11), with :math:`e = q_d - q`:

    .. math::

        s = \\dot e + C e + D^\\alpha e

    Imposing the reaching law of the paper's Lyapunov argument (eq. 14–16),
    :math:`\\dot s = -K s - \\varepsilon \\tanh(s/\\phi)`, on the plant of eq. (7)
    gives the control law

    .. math::

        T_2 = M(q)\\left[\\ddot q_d + C\\dot e + D^{1+\\alpha} e + K s
              + \\varepsilon \\tanh(s/\\phi)\\right] + B(q, \\dot q)\\dot q + G(q)

    The printed eq. (13) cannot be implemented as it stands (it multiplies by
    Γ(e), the gamma function of the error, and mixes fractional derivatives of
    q and q_d); this is the law its eq. (16) argues for. See docs/reproduction.md.

    :math:`D^\\alpha` is a Caputo operator (`fsmc_mj.core.fractional`). How
    :math:`D^{1+\\alpha} e = \\frac{d}{dt} D^\\alpha e` is formed is the option
    ``derivative``:

    - ``"caputo"``: the Caputo derivative of order 1 + α of e (= Caputo
      :math:`D^\\alpha \\dot e`); it differs from :math:`\\frac{d}{dt}D^\\alpha e`
      by :math:`\\dot e(0)\\,t^{-\\alpha}/\\Gamma(1-\\alpha)`, zero when ė(0) = 0.
    - ``"difference"``: the backward difference of the :math:`D^\\alpha e` output
      over one control period, which makes the discrete ṡ follow the reaching
      law exactly but spikes at t = 0 when ė(0) ≠ 0.

    Parameters
    ----------
    period : float
        Control period, s (the fractional operators' step).
    alpha : float
        Fractional order, 0 < α < 1.
    C, K, epsilon, phi : array_like, shape (n,) or (batch, n)
        Surface gain, linear reaching gain, tanh gain and tanh width per joint (per
        row of a batch: the fractional operators then have one channel per row and
        joint).
    method : str
        Fractional operator (``soe``, ``l1``, ``gl``, ``gl_short``, ``oustaloup``).
    derivative : {"caputo", "difference"}
        How D^(1+α) e is formed.
    options : dict
        Options of the fractional operator.
    model : DynamicsModel
        Nominal model.
    """

    gains = ("C", "K", "epsilon", "phi")

    @property
    def batchable(self) -> bool:  # type: ignore[override]
        """Only ``soe`` computes each row of a stack exactly as alone: the other
        methods' history sums are BLAS products whose rounding depends on the width."""
        return self.method == "soe"

    def __init__(
        self,
        period: float,
        alpha: float = 0.5,
        C=(20.0, 20.0),
        K=(5.0, 5.0),
        epsilon=(1.0, 1.0),
        phi=(1.0, 1.0),
        method: str = "soe",
        derivative: Derivative = "caputo",
        options: dict[str, Any] | None = None,
        model: DynamicsModel = PAPER_DYNAMICS,
    ) -> None:
        super().__init__(period, model)
        self.alpha = float(alpha)
        self.derivative = derivative
        self.method = method
        self.options = dict(options or {})
        self._set_gains(C=C, K=K, epsilon=epsilon, phi=phi)

    def _allocate(self) -> None:
        """The fractional operators, one channel per joint and row (``self.shape``)."""
        self._fractional = FractionalTerms(self.alpha, self.period, self.shape, self.method,
                                           self.derivative, self.options)

    def _structure(self) -> tuple[Hashable, ...]:
        return (self.alpha, self.derivative, self.method, repr(sorted(self.options.items())))

    def reset(self) -> None:
        self._fractional.reset()

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        d_alpha, d_one_alpha = self._fractional.step(e)
        s = edot + self.C * e + d_alpha
        reach = self.K * s + self.epsilon * np.tanh(s / self.phi)
        accel = ref.qddot + self.C * edot + d_one_alpha + reach
        return Command(self.torque_for(q, qdot, accel), s)
