"""The textbook template's bound-based sliding-mode laws (the `template` reading).

The paper's plant (eq. 8), references and C = 20 are those of the two-link example
"SMC based on the model's upper bound" of J. Liu's *Sliding Mode Control Design and
MATLAB Simulation*; that example also decodes the garbled eq. (13): its "B(…)" term
is B0(q̇_d + C e), its "−ω" the nominal gravity vector and its "Γ(e)" a switching
gain computed from a bound of the model error, not the gamma function
(docs/paper-origin.md, docs/reproduction.md "The template profile").

Both laws use the controller's own nominal model only — ``nominal_scale`` times
the eq. (8) model ``model`` (the template: 0.8) — and, for the gain Γ, the model
the error bound is taken against, ``true_model`` (default: eq. 8 with the paper's
values): an explicit option, never read from the simulator. Both are
`fsmc_mj.core.dynamics.PaperDynamics`: the term :math:`B_0 v_r` needs the Coriolis matrix
itself, not only :math:`B\\dot q`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fsmc_mj.core.controllers.base import Command, Controller
from fsmc_mj.core.controllers.fsmc import FractionalTerms
from fsmc_mj.core.dynamics import PAPER_DYNAMICS, PaperDynamics
from fsmc_mj.core.fractional import Derivative
from fsmc_mj.core.references import ReferenceSample


def _abs_matvec(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Element-wise bound :math:`|m|\\,|x|` of :math:`m x`."""
    return np.abs(m) @ np.abs(x)


class TemplateSMC(Controller):
    """The template's SMC based on the model's upper bound.

    With :math:`e = q_d - q`, surface :math:`s = \\dot e + C e`, reference
    acceleration :math:`a_r = \\ddot q_d + C\\dot e` and reference velocity
    :math:`v_r = \\dot q_d + C e`:

    .. math::

        \\tau = M_0 a_r + B_0 v_r + G_0 + \\Gamma\\,\\mathrm{sign}(s), \\qquad
        \\Gamma = |\\Delta M|\\,|a_r| + |\\Delta B|\\,|v_r| + |\\Delta G| + \\eta

    where :math:`M_0 = \\sigma M(q; p_0)`, :math:`B_0`, :math:`G_0` likewise
    (:math:`\\sigma` = ``nominal_scale``, 0.8 in the template), :math:`\\Delta M =
    M_0 - M(q; p)` etc. against the bound's model :math:`p` (``true_model``),
    and :math:`|\\cdot|` is element-wise. :math:`G_0` is the nominal torque that
    holds the arm (`fsmc_mj.core.dynamics.PaperDynamics.gravity`): in the template's gravity
    convention
    it is the template's :math:`-w_0`. This is the paper's eq. (13) decoded
    (docs/reproduction.md) without its fractional terms, and the law its
    conventional SMC (eq. 10) stands for in the `template` profile.

    On the plant :math:`M\\ddot q + B\\dot q + G = \\tau` it gives
    :math:`M\\dot s = -B s - \\Gamma\\,\\mathrm{sign}(s) + \\delta` with
    :math:`|\\delta_i| \\le \\Gamma_i - \\eta_i`, so :math:`V = \\tfrac12 s^T M s`
    (:math:`\\dot M - 2B` skew) obeys :math:`\\dot V \\le -\\eta^T |s|`.

    Parameters
    ----------
    period : float
        Control period, s.
    C, eta : array_like, shape (2,)
        Surface gain and the margin η of Γ per joint.
    nominal_scale : float
        Factor σ on the nominal model (template: 0.8).
    model : PaperDynamics
        The nominal model before σ.
    true_model : PaperDynamics
        The model the error bound Γ is computed against.
    """

    model: PaperDynamics

    def __init__(self, period: float, C=(20.0, 20.0), eta=(0.1, 0.1),
                 nominal_scale: float = 0.8, model: PaperDynamics = PAPER_DYNAMICS,
                 true_model: PaperDynamics = PAPER_DYNAMICS) -> None:
        super().__init__(period, model)
        if not nominal_scale > 0:
            raise ValueError(f"nominal_scale must be > 0, got {nominal_scale}")
        self.C = np.asarray(C, dtype=float).reshape(2)
        self.eta = np.asarray(eta, dtype=float).reshape(2)
        self.nominal_scale = float(nominal_scale)
        self.true_model = true_model

    def _fractional(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(D^α e, D^(1+α) e) added to the surface; zero for the integer-order law."""
        return np.zeros(2), np.zeros(2)

    def _switch(self, s: np.ndarray) -> np.ndarray:
        """The switching function Γ multiplies: sign(s)."""
        return np.sign(s)

    def _reach(self, s: np.ndarray) -> np.ndarray:
        """Reaching torque beyond Γ·switch (none in the template)."""
        return np.zeros(2)

    def nominal(self, q: np.ndarray, qdot: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The nominal model :math:`(M_0, B_0, G_0)` at (q, q̇): σ times ``model``'s."""
        sigma, m0 = self.nominal_scale, self.model
        return (sigma * m0.mass_matrix(q), sigma * m0.coriolis_matrix(q, qdot),
                sigma * m0.gravity(q))

    def bound(self, q: np.ndarray, qdot: np.ndarray, a_r: np.ndarray,
              v_r: np.ndarray) -> np.ndarray:
        """The switching gain Γ: the element-wise bound of the model error's torque,
        :math:`|\\Delta M|\\,|a_r| + |\\Delta B|\\,|v_r| + |\\Delta G| + \\eta`."""
        m0, b0, g0 = self.nominal(q, qdot)
        p = self.true_model
        return (_abs_matvec(m0 - p.mass_matrix(q), a_r)
                + _abs_matvec(b0 - p.coriolis_matrix(q, qdot), v_r)
                + np.abs(g0 - p.gravity(q)) + self.eta)

    def compute(self, t, q, qdot, ref: ReferenceSample) -> Command:
        e = ref.q - q
        edot = ref.qdot - qdot
        d_alpha, d_one_alpha = self._fractional(e)
        s = edot + self.C * e + d_alpha
        a_r = ref.qddot + self.C * edot + d_one_alpha
        v_r = ref.qdot + self.C * e + d_alpha
        m0, b0, g0 = self.nominal(q, qdot)
        gamma = self.bound(q, qdot, a_r, v_r)
        tau = m0 @ a_r + b0 @ v_r + g0 + self._reach(s) + gamma * self._switch(s)
        return Command(tau, s)


class TemplateFSMC(TemplateSMC):
    """The template's law with the paper's fractional surface, K and tanh (eq. 11, 13).

    Surface (eq. 11) :math:`s = \\dot e + C e + D^\\alpha e`; the reference terms
    gain the fractional parts, :math:`a_r = \\ddot q_d + C\\dot e + D^{1+\\alpha} e`,
    :math:`v_r = \\dot q_d + C e + D^\\alpha e` (eq. 13's
    ":math:`B(q_d^{(\\alpha)} + C e + \\dot q_d)`"), and

    .. math::

        \\tau = M_0 a_r + B_0 v_r + G_0 + K s + \\Gamma \\tanh(s/\\phi)

    with Γ of `TemplateSMC` evaluated at these :math:`a_r, v_r`. :math:`K s` is our
    reading of eq. (13)'s :math:`K(\\cdot)` term (the paper's K = 5 with the linear
    reaching law of eq. 16); :math:`\\tanh` replaces sign as in eq. (13).
    :math:`D^{1+\\alpha} e` is formed as in `fsmc_mj.core.controllers.FSMC`
    (``derivative``: ``caputo`` or ``difference``).

    Parameters
    ----------
    period : float
        Control period, s.
    alpha : float
        Fractional order, 0 < α < 1.
    C, K, eta, phi : array_like, shape (2,)
        Surface gain, linear reaching gain, margin of Γ and tanh width per joint.
    method : str
        Fractional operator (`fsmc_mj.core.fractional.Caputo`).
    derivative : {"caputo", "difference"}
        How D^(1+α) e is formed.
    options : dict
        Options of the fractional operator.
    nominal_scale, model, true_model
        As for `TemplateSMC`.
    """

    def __init__(self, period: float, alpha: float = 0.5, C=(20.0, 20.0), K=(5.0, 5.0),
                 eta=(0.1, 0.1), phi=(1.0, 1.0), method: str = "soe",
                 derivative: Derivative = "caputo",
                 options: dict[str, Any] | None = None, nominal_scale: float = 0.8,
                 model: PaperDynamics = PAPER_DYNAMICS,
                 true_model: PaperDynamics = PAPER_DYNAMICS) -> None:
        super().__init__(period, C=C, eta=eta, nominal_scale=nominal_scale, model=model,
                         true_model=true_model)
        self.alpha = float(alpha)
        self.K = np.asarray(K, dtype=float).reshape(2)
        self.phi = np.asarray(phi, dtype=float).reshape(2)
        self._terms = FractionalTerms(alpha, period, (2,), method, derivative, options)

    def reset(self) -> None:
        self._terms.reset()

    def _fractional(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._terms.step(e)

    def _switch(self, s: np.ndarray) -> np.ndarray:
        return np.tanh(s / self.phi)

    def _reach(self, s: np.ndarray) -> np.ndarray:
        return self.K * s
