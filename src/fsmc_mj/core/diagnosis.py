"""Fault detection, isolation and estimation from a residual, one control period at a time.

A residual generator (an observer on the controller's nominal model) gives, per joint i,
a residual :math:`r_i` that tracks the joint torque the model does not explain, through
a first-order filter of time constant :math:`1/K_i`:

.. math::

    \\dot r = K\\,(\\tau_{un} - r), \\qquad \\tau_{un} = T_a - u + \\omega + \\Delta

with :math:`T_a` the applied torque, :math:`u` the command, :math:`\\omega` an external
torque and :math:`\\Delta` the model mismatch. The parts here read :math:`r` and
:math:`u` only:

- `Threshold`: an alarm on joint i while :math:`|r_i| > h_i(t)`, with :math:`h_i` fixed or
  growing with the filtered command (`Threshold.adaptive`);
- `Cusum`: an alarm while the cumulative sum of :math:`|r_i| - \\nu_i` (reset at zero)
  exceeds :math:`h_i`;
- `EffectivenessEstimator`: recursive least squares with forgetting on
  :math:`[\\bar u_i, 1]` for the actuator's :math:`\\rho_i` and :math:`T_{off,i}`.

Each residual is one joint's, so an alarm names the joint (isolation): the momentum
observer decouples the joints, since its residual is the unmodelled torque itself, not
an acceleration. Every array has the joints last and any leading run axes, so the same
objects serve one run and a batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


def _per_joint(name: str, value: ArrayLike, shape: tuple[int, ...]) -> np.ndarray:
    array = np.broadcast_to(np.asarray(value, dtype=float), shape).copy()
    if not np.isfinite(array).all() or (array < 0).any():
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return array


class Threshold:
    """A threshold detector on each joint's residual.

    .. math::

        a_i = |r_i| > h_i(t), \\qquad h_i(t) = h_{0,i} + c_i\\,|\\bar u_i(t)|

    :math:`c = 0` is the fixed threshold :math:`h_0`. With :math:`c > 0` the threshold
    grows with the command filtered as the residual is, :math:`\\bar u`
    (`EffectivenessEstimator.filtered`): a model error proportional to the torque (an
    inertia or gain error) then raises no alarm while a fault does.

    Parameters
    ----------
    shape : tuple of int
        The residual's shape, (n,) or (runs, n).
    level : array_like
        :math:`h_0` per joint, N·m.
    slope : array_like
        :math:`c` per joint (0: fixed).
    """

    def __init__(self, shape: tuple[int, ...], level: ArrayLike,
                 slope: ArrayLike = 0.0) -> None:
        self.level = _per_joint("level", level, shape)
        self.slope = _per_joint("slope", slope, shape)

    @property
    def adaptive(self) -> bool:
        """Whether the threshold grows with the command."""
        return bool(self.slope.any())

    def reset(self) -> None:
        """Nothing to forget: the decision reads this period only."""

    def __call__(self, residual: np.ndarray, filtered_command: np.ndarray) -> np.ndarray:
        """The alarms of this period (bool, the residual's shape)."""
        return np.abs(residual) > self.level + self.slope * np.abs(filtered_command)


class Cusum:
    """A cumulative-sum detector on each joint's residual (Page's CUSUM on :math:`|r|`).

    .. math::

        g_{i,k} = \\max\\left(0,\\ g_{i,k-1} + T\\,(|r_{i,k}| - \\nu_i)\\right), \\qquad
        a_{i,k} = g_{i,k} > h_i

    :math:`\\nu` is the residual a healthy run may keep (N·m), :math:`h` the accumulated
    excess that raises the alarm (N·m·s): a residual :math:`\\nu + \\delta` is detected
    after :math:`h / \\delta` seconds, however small :math:`\\delta`.

    Parameters
    ----------
    shape : tuple of int
        The residual's shape.
    drift : array_like
        :math:`\\nu` per joint, N·m.
    level : array_like
        :math:`h` per joint, N·m·s.
    period : float
        The control period T, s.
    """

    def __init__(self, shape: tuple[int, ...], drift: ArrayLike, level: ArrayLike,
                 period: float) -> None:
        self.drift = _per_joint("drift", drift, shape)
        self.level = _per_joint("level", level, shape)
        self.period = float(period)
        self.sum = np.zeros(shape)

    def reset(self) -> None:
        """Start the sums again at zero."""
        self.sum[:] = 0.0

    def __call__(self, residual: np.ndarray, filtered_command: np.ndarray) -> np.ndarray:
        """The alarms of this period (bool, the residual's shape)."""
        np.maximum(self.sum + self.period * (np.abs(residual) - self.drift), 0.0, out=self.sum)
        return self.sum > self.level


@dataclass(frozen=True)
class Estimate:
    """The actuator's state as `EffectivenessEstimator` sees it after a period.

    Attributes
    ----------
    rho, offset : ndarray
        :math:`\\hat\\rho` and :math:`\\hat T_{off}` per joint; NaN where the two cannot be
        told apart (`identifiable` False).
    rho_std, offset_std : ndarray
        Their standard deviations from the RLS covariance and the prediction error's
        variance; NaN where not identifiable.
    total : ndarray
        :math:`\\hat\\rho\\,\\bar u + \\hat T_{off}`, the filtered applied torque the
        estimate predicts: known even where its split into ρ and T_off is not.
    identifiable : ndarray of bool
        Whether the command varied enough within the forgetting window to separate ρ
        from T_off (`EffectivenessEstimator.excitation`).
    """

    rho: np.ndarray
    offset: np.ndarray
    rho_std: np.ndarray
    offset_std: np.ndarray
    total: np.ndarray
    identifiable: np.ndarray


class EffectivenessEstimator:
    """Actuator effectiveness :math:`\\rho` and offset :math:`T_{off}` per joint by recursive
    least squares with forgetting.

    With :math:`T_a = \\rho u + T_{off}` (the paper's fault model), the residual
    :math:`r` filters :math:`T_a - u`; the command filtered by the same first-order filter,

    .. math::

        \\bar u_{k+1} = \\bar u_k + T K (u_k - \\bar u_k),

    gives the filtered applied torque :math:`y = \\bar u + r = \\rho\\,\\bar u + T_{off}`
    (a constant passes the unit-gain filter unchanged): a linear regression on
    :math:`\\varphi = [\\bar u, 1]`, solved per joint by RLS with forgetting factor
    :math:`\\lambda` (a window of about :math:`1/(1-\\lambda)` periods):

    .. math::

        g = \\frac{P\\varphi}{\\lambda + \\varphi^T P \\varphi}, \\quad
        \\theta \\leftarrow \\theta + g\\,(y - \\varphi^T\\theta), \\quad
        P \\leftarrow (P - g\\,\\varphi^T P)/\\lambda

    from :math:`\\theta_0 = [1, 0]` (healthy) and :math:`P_0 = p_0 I`. While :math:`u`
    is constant, :math:`\\varphi` points one way and only :math:`\\rho\\bar u + T_{off}` is
    known: `Estimate.identifiable` is False where the forgetting-weighted variance of
    :math:`\\bar u` is below ``excitation`` (N·m)², and ρ, T_off are reported as NaN
    rather than as a number.

    Parameters
    ----------
    shape : tuple of int
        The residual's shape, (n,) or (runs, n).
    gain : array_like
        The residual filter's K per joint, 1/s (the observer's).
    period : float
        The control period T, s.
    forgetting : float
        λ in (0, 1].
    excitation : float
        The least weighted variance of :math:`\\bar u` that separates ρ from T_off, (N·m)².
    initial_covariance : float
        :math:`p_0`.
    """

    def __init__(self, shape: tuple[int, ...], gain: ArrayLike, period: float,
                 forgetting: float = 0.999, excitation: float = 1.0,
                 initial_covariance: float = 1e3) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting}")
        self.shape = shape
        self.rate = period * _per_joint("gain", gain, shape)
        self.forgetting, self.excitation = float(forgetting), float(excitation)
        self.initial_covariance = float(initial_covariance)
        self.reset()

    def reset(self) -> None:
        """Back to the healthy prior: θ = [1, 0], P = p0 I, no filtered command."""
        shape = self.shape
        #: The command through the residual's filter, :math:`\\bar u`.
        self.filtered = np.zeros(shape)
        self.theta = np.stack([np.ones(shape), np.zeros(shape)], axis=-1)
        self.covariance = np.broadcast_to(self.initial_covariance * np.eye(2),
                                          (*shape, 2, 2)).copy()
        # Forgetting-weighted count, mean and mean square of ū, and squared error.
        self._weight = np.zeros(shape)
        self._mean = np.zeros(shape)
        self._square = np.zeros(shape)
        self._error = np.zeros(shape)

    def update(self, residual: np.ndarray, command: np.ndarray) -> Estimate:
        """Fold in one period: the residual :math:`r_k` and the command :math:`u_k` of
        that period (the filter steps after, for the next period): `fold`, then
        `advance`."""
        estimate = self.fold(residual)
        self.advance(command)
        return estimate

    def advance(self, command: np.ndarray) -> None:
        """Step the command's filter with the command :math:`u_k` of this period, once
        its residual was folded in (a controller that compensates the estimate issues
        :math:`u_k` after `fold`)."""
        self.filtered = self.filtered + self.rate * (command - self.filtered)

    def fold(self, residual: np.ndarray) -> Estimate:
        """Fold in the residual :math:`r_k` of this period, against :math:`\\bar u_k`."""
        lam, u_bar = self.forgetting, self.filtered
        phi = np.stack([u_bar, np.ones(self.shape)], axis=-1)
        y = u_bar + residual
        p_phi = np.einsum("...ij,...j->...i", self.covariance, phi)
        gain = p_phi / (lam + np.einsum("...i,...i->...", phi, p_phi))[..., None]
        error = y - np.einsum("...i,...i->...", phi, self.theta)
        self.theta += gain * error[..., None]
        self.covariance = (self.covariance - gain[..., :, None] * p_phi[..., None, :]) / lam
        self._weight = lam * self._weight + 1.0
        for moment, value in ((self._mean, u_bar), (self._square, u_bar * u_bar),
                              (self._error, error * error)):
            moment *= lam
            moment += value
        return self._estimate(u_bar)

    def _estimate(self, u_bar: np.ndarray) -> Estimate:
        weight = self._weight
        mean = self._mean / weight
        variance = self._square / weight - mean * mean
        known = variance >= self.excitation
        sigma2 = self._error / weight
        std = np.sqrt(np.maximum(sigma2[..., None] * np.diagonal(self.covariance, 0, -2, -1),
                                 0.0))
        rho, offset = self.theta[..., 0], self.theta[..., 1]
        return Estimate(rho=np.where(known, rho, np.nan),
                        offset=np.where(known, offset, np.nan),
                        rho_std=np.where(known, std[..., 0], np.nan),
                        offset_std=np.where(known, std[..., 1], np.nan),
                        total=rho * u_bar + offset, identifiable=known)
