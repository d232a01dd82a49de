"""Observers of the joint torque a nominal model does not explain.

Both estimate, from the measured state, the torque commanded in the last control period
and a nominal model (`fsmc_mj.core.dynamics.DynamicsModel`), every joint torque the model
does not explain: actuator faults, external forces and model mismatch alike.
`DisturbanceObserver` (a nonlinear disturbance observer) is what a controller compensates
(`fsmc_mj.core.controllers.NdobSMC`); `MomentumObserver` (the generalised-momentum
observer) needs no acceleration and no inverse of M. Either is a residual for fault
diagnosis (`fsmc_mj.core.diagnosis`: zero while the arm is healthy and the model exact).
They are independent of any controller and of the simulator, for n joints, and
vectorised over a leading batch axis as the controllers are; both take one sample per
`step`.
"""

from __future__ import annotations

import numpy as np

from fsmc_mj.core.dynamics import DynamicsModel, matvec


def _joint_gains(model: DynamicsModel, period: float, gain) -> np.ndarray:
    """``gain`` as an array of one value per joint, (n,) or (batch, n), for a period > 0."""
    if not period > 0:
        raise ValueError(f"period must be > 0, got {period}")
    gain = np.asarray(gain, dtype=float)
    if gain.ndim not in (1, 2) or gain.shape[-1] != model.n:
        raise ValueError(f"gain must have shape ({model.n},) or (batch, {model.n}), "
                         f"got {gain.shape}")
    return gain


class DisturbanceObserver:
    """The nonlinear disturbance observer of Chen, Ballance, Gawthrop & O'Reilly (2000)
    in the n-joint form of Mohammadi, Tavakoli, Marquez & Hashemzadeh (2013).

    The arm obeys :math:`M(q)\\ddot q + b(q, \\dot q) - f_p(q, \\dot q) = \\tau + d`
    (the model's terms, `DynamicsModel`), with d the lumped disturbance. With a positive
    gain :math:`c_i` per joint, :math:`\\Lambda = \\mathrm{diag}(c)`, the observer is

    .. math::

        \\dot z = -L(q)\\,z - L(q)\\left(p(\\dot q) + \\tau - b(q, \\dot q)
                  + f_p(q, \\dot q)\\right), \\qquad \\hat d = z + p(\\dot q),

        L(q) = \\Lambda M(q)^{-1}, \\qquad p(\\dot q) = \\Lambda \\dot q

    (Mohammadi et al.'s :math:`L = X^{-1} M^{-1}`, :math:`p = X^{-1}\\dot q` with
    :math:`X = \\Lambda^{-1}`), so that :math:`\\dot{\\hat d} = L(q)(d - \\hat d)`: the
    error :math:`e_d = d - \\hat d` of a constant d decays as
    :math:`\\dot e_d = -\\Lambda M(q)^{-1} e_d`, with time constants the inverse
    eigenvalues of :math:`\\Lambda M^{-1}` (:math:`M_{ii}/c_i` for a joint that the
    others do not couple to); they are positive, since :math:`\\Lambda M^{-1}` is similar
    to the symmetric positive definite :math:`\\Lambda^{1/2} M^{-1} \\Lambda^{1/2}`.

    Discretisation, per control period T: backward Euler of the z equation with
    :math:`L`, :math:`b`, :math:`f_p` and :math:`p` at the new sample k and τ the torque
    held over the period, written in :math:`\\hat d`:

    .. math::

        \\left(M_k \\Lambda^{-1} + T I\\right)\\hat d_k
            = M_k \\Lambda^{-1} \\hat d_{k-1} + T \\tilde d_k, \\qquad
        \\tilde d_k = M_k \\frac{\\dot q_k - \\dot q_{k-1}}{T} + b_k - f_{p,k}
                     - \\tau_{k-1}

    a first-order low-pass, stable for any T, of the inverse-dynamics residual
    :math:`\\tilde d`; for a constant d at rest the error shrinks by
    :math:`(I + T\\Lambda M^{-1})^{-1}` per period, :math:`e^{-\\Lambda M^{-1} t}` as
    T → 0. :math:`\\hat d_0 = 0` (:math:`z_0 = -p(\\dot q_0)`).

    Parameters
    ----------
    model : DynamicsModel
        The nominal model.
    period : float
        The step T between samples, s (a controller's control period).
    gain : array_like, shape (n,) or (batch, n)
        :math:`c_i > 0` per joint (per row of a batch), N·m·s/rad: the time constant of
        joint i is about :math:`M_{ii}/c_i`.

    Raises
    ------
    ValueError
        For a period or a gain that is not > 0, or a gain of another shape.
    """

    def __init__(self, model: DynamicsModel, period: float, gain) -> None:
        gain = _joint_gains(model, period, gain)
        if not (gain > 0).all():
            raise ValueError(f"gain must be > 0 for each joint, got {gain.tolist()}")
        self.model, self.period, self.gain = model, float(period), gain
        #: Shape of the state, the torque and the estimate.
        self.shape = gain.shape
        self._identity = period * np.eye(model.n)
        self.reset()

    def reset(self) -> None:
        """Forget the last sample: the next `step` is t = 0, with :math:`\\hat d_0 = 0`."""
        self._qdot: np.ndarray | None = None
        self.estimate = np.zeros(self.shape)

    def step(self, q: np.ndarray, qdot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """:math:`\\hat d_k` from the sample k and the torque of the period before it.

        Parameters
        ----------
        q, qdot : ndarray, shape `shape`
            The measured state at sample k.
        tau : ndarray, shape `shape`
            The torque commanded over the period that ended at sample k (the
            controller's own last output; ignored at the first sample after `reset`).

        Returns
        -------
        ndarray, shape `shape`
            The estimate :math:`\\hat d_k` (also `estimate`), a new array.
        """
        q, qdot = np.asarray(q, dtype=float), np.asarray(qdot, dtype=float)
        if self._qdot is not None:
            residual = self.model.computed_torque(
                q, qdot, (qdot - self._qdot) / self.period) - tau
            scaled = self.model.mass_matrix(q) / self.gain[..., None, :]  # M Λ⁻¹
            rhs = matvec(scaled, self.estimate) + self.period * residual
            self.estimate = np.linalg.solve(scaled + self._identity, rhs[..., None])[..., 0]
        self._qdot = qdot.copy()
        return self.estimate.copy()


class MomentumObserver:
    """The generalised-momentum observer of De Luca and Mattone (A. De Luca and
    R. Mattone, "Actuator failure detection and isolation using generalized momenta",
    IEEE ICRA 2003; "Sensorless robot collision detection and hybrid force/motion
    control", ICRA 2005).

    The arm's generalised momentum :math:`p = M(q)\\dot q` obeys
    :math:`\\dot p = \\tau + \\tau_{un} - \\beta(q, \\dot q)` with
    :math:`\\beta = G - f_p - C^T \\dot q` (`DynamicsModel.coriolis_transposed`; for
    viscous damping :math:`f_p = -D\\dot q`, the :math:`G + D\\dot q - C^T\\dot q` of the
    literature) and :math:`\\tau_{un}` every torque the model does not explain. The
    residual

    .. math::

        r(t) = K\\left[p(t) - p(0) - \\int_0^t \\left(\\tau - \\beta + r\\right)ds\\right],
        \\qquad K = \\mathrm{diag}(k)

    then obeys :math:`\\dot r = K(\\tau_{un} - r)`: each joint's :math:`r_i` is its own
    :math:`\\tau_{un,i}` through a unit-gain first-order filter of time constant
    :math:`1/k_i`, whatever the pose, so a fault on joint i shows on :math:`r_i` alone
    (isolation), with no acceleration and no :math:`M^{-1}`.

    Discretisation, per control period T: the torque held over the period, β by the
    trapezoid rule over its two ends, r at its start (on the paper's arm and sinusoid
    at T = 1 ms the healthy residual stays below 4e-4 N·m, tests/test_observers.py; the
    rectangle rule of β leaves 0.25 N·m):

    .. math::

        S_k = S_{k-1} + T\\left(\\tau_{k-1} - \\tfrac12(\\beta_{k-1} + \\beta_k)
              + r_{k-1}\\right), \\qquad
        r_k = K\\left(p_k - p_0 - S_k\\right), \\qquad S_0 = r_0 = 0

    so that :math:`r_k = (1 - k T)\\,r_{k-1} + k T\\,\\tau_{un}` for a constant
    :math:`\\tau_{un}` (stable for :math:`k T < 2`, without overshoot for
    :math:`k T \\le 1`).

    Parameters
    ----------
    model : DynamicsModel
        The nominal model.
    period : float
        The step T between samples, s.
    gain : array_like, shape (n,) or (batch, n)
        :math:`k_i` per joint (per row of a batch), 1/s, with :math:`0 < k_i T < 2`.

    Raises
    ------
    ValueError
        For a period or a gain out of range, or a gain of another shape.
    """

    def __init__(self, model: DynamicsModel, period: float, gain) -> None:
        gain = _joint_gains(model, period, gain)
        if not ((gain > 0) & (gain * period < 2.0)).all():
            raise ValueError(f"gain must be in (0, 2/T) = (0, {2.0 / period:g}) 1/s for each "
                             f"joint, got {gain.tolist()}")
        self.model, self.period, self.gain = model, float(period), gain
        #: Shape of the state, the torque and the residual.
        self.shape = gain.shape
        self.reset()

    def reset(self) -> None:
        """Forget every sample: the next `step` is t = 0, with :math:`r_0 = 0`."""
        self._start: np.ndarray | None = None
        self._sum = np.zeros(self.shape)
        self._beta = np.zeros(self.shape)
        #: The residual of the last sample, :math:`r_k`.
        self.estimate = np.zeros(self.shape)

    def step(self, q: np.ndarray, qdot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """:math:`r_k` from the sample k and the torque of the period before it.

        Parameters
        ----------
        q, qdot : ndarray, shape `shape`
            The measured state at sample k.
        tau : ndarray, shape `shape`
            The torque commanded over the period that ended at sample k (ignored at the
            first sample after `reset`).

        Returns
        -------
        ndarray, shape `shape`
            The residual :math:`r_k` (also `estimate`), a new array.
        """
        q, qdot = np.asarray(q, dtype=float), np.asarray(qdot, dtype=float)
        model = self.model
        momentum = matvec(model.mass_matrix(q), qdot)
        beta = (model.bias(q, np.zeros_like(qdot)) - model.passive(q, qdot)
                - model.coriolis_transposed(q, qdot))
        if self._start is None:
            self._start = momentum
        else:
            mean_beta = 0.5 * (self._beta + beta)
            self._sum = self._sum + self.period * (tau - mean_beta + self.estimate)
            self.estimate = self.gain * (momentum - self._start - self._sum)
        self._beta = beta
        return self.estimate.copy()
