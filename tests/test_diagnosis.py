"""Fault detection and estimation from a residual: each part against its equation, on
residuals built by the observer's own first-order filter."""

from __future__ import annotations

import numpy as np
import pytest

from fsmc_mj.core.diagnosis import Cusum, EffectivenessEstimator, Threshold

T, K = 1e-3, 50.0


def filtered(x: np.ndarray) -> np.ndarray:
    """x (samples, n) through the residual's filter r_{k+1} = r_k + T K (x_k − r_k)."""
    out = np.zeros_like(x)
    for k in range(1, len(x)):
        out[k] = out[k - 1] + T * K * (x[k - 1] - out[k - 1])
    return out


def test_a_fixed_threshold_alarms_exactly_above_its_level() -> None:
    detector = Threshold((2,), level=[1.0, 2.0])
    r = np.array([[0.5, 2.5], [-1.5, -1.9], [1.0, 2.0]])
    alarms = np.array([detector(x, np.zeros(2)) for x in r])
    np.testing.assert_array_equal(alarms, [[False, True], [True, False], [False, False]])
    assert not detector.adaptive


def test_an_adaptive_threshold_ignores_a_torque_proportional_error_not_an_offset() -> None:
    t = np.arange(0, 2.0, T)
    u = np.stack([200.0 * np.sin(2 * np.pi * t), 50.0 * np.cos(3 * t)], axis=1)
    u_bar = filtered(u)
    mismatch = filtered(0.1 * u)  # a 10 % gain error of the model: not a fault
    fault = filtered(np.where(t[:, None] >= 1.0, [8.0, 0.0], 0.0))
    fixed = Threshold((2,), level=2.0)
    adaptive = Threshold((2,), level=2.0, slope=0.15)
    assert adaptive.adaptive
    healthy = np.array([adaptive(r, ub) for r, ub in zip(mismatch, u_bar, strict=True)])
    assert not healthy.any()
    assert np.array([fixed(r, ub) for r, ub in zip(mismatch, u_bar, strict=True)]).any()
    faulty = np.array([adaptive(r, ub) for r, ub in zip(mismatch + fault, u_bar, strict=True)])
    assert faulty[t >= 1.2, 0].any() and not faulty[:, 1].any() and not faulty[t < 1.0].any()


def test_cusum_alarms_after_h_over_delta_seconds_and_never_below_its_drift() -> None:
    nu, h, delta = 0.5, 0.2, 0.1
    cusum = Cusum((2,), drift=nu, level=h, period=T)
    r = np.array([nu + delta, nu - 0.01])
    first = next(k for k in range(10_000) if cusum(r, np.zeros(2))[0])
    # g_k = (k + 1) T δ > h first at k + 1 = h / (T δ) + 1 samples (one period of rounding)
    assert abs((first + 1) * T - h / delta) <= 1.5 * T
    assert cusum.sum[1] == 0.0
    cusum.reset()
    assert not cusum.sum.any() and not cusum(r, np.zeros(2)).any()


def excited(samples: int) -> np.ndarray:
    t = np.arange(samples) * T
    return np.stack([100.0 * np.sin(2 * np.pi * 0.5 * t) + 30.0 * np.sin(7 * t),
                     40.0 * np.cos(2 * np.pi * 0.3 * t)], axis=1)


@pytest.mark.parametrize(("rho", "offset"), [((0.6, 1.0), (5.0, 0.0)), ((1.0, 0.3), (0.0, -4.0))])
def test_rls_finds_rho_and_the_offset_of_an_excited_actuator(rho, offset) -> None:
    u = excited(12_000)  # 12 forgetting windows: the filters' start-up is forgotten
    applied = np.asarray(rho) * u + np.asarray(offset)
    residual = filtered(applied - u)
    estimator = EffectivenessEstimator((2,), gain=K, period=T, forgetting=0.999)
    for r, command in zip(residual, u, strict=True):
        estimate = estimator.update(r, command)
    assert estimate.identifiable.all()
    np.testing.assert_allclose(estimate.rho, rho, atol=1e-6)
    np.testing.assert_allclose(estimate.offset, offset, atol=1e-5)
    assert (estimate.rho_std < 1e-5).all() and (estimate.offset_std < 1e-3).all()


def test_rls_refuses_to_split_rho_from_the_offset_under_a_constant_command() -> None:
    u = np.full((4000, 2), [20.0, -10.0])
    applied = 0.5 * u + 3.0  # ρ u + T_off = 13 on joint 1: ρ and T_off are not separable
    residual = filtered(applied - u)
    estimator = EffectivenessEstimator((2,), gain=K, period=T)
    for r, command in zip(residual, u, strict=True):
        estimate = estimator.update(r, command)
    assert not estimate.identifiable.any()
    assert np.isnan(estimate.rho).all() and np.isnan(estimate.offset_std).all()
    np.testing.assert_allclose(estimate.total, applied[-1], rtol=1e-6)  # the sum is known


def test_a_batch_of_runs_is_estimated_as_each_run_alone() -> None:
    u = excited(1500)
    rows = [0.7 * u + 2.0, 1.1 * u - 1.0]
    together = EffectivenessEstimator((2, 2), gain=K, period=T)
    alone = [EffectivenessEstimator((2,), gain=K, period=T) for _ in rows]
    residuals = [filtered(applied - u) for applied in rows]
    for k in range(len(u)):
        both = together.update(np.stack([r[k] for r in residuals]), np.stack([u[k], u[k]]))
        each = [e.update(r[k], u[k]) for e, r in zip(alone, residuals, strict=True)]
    for b, single in enumerate(each):
        np.testing.assert_allclose(both.rho[b], single.rho, rtol=1e-12)
        np.testing.assert_allclose(both.total[b], single.total, rtol=1e-12)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="level must be finite and >= 0"):
        Threshold((2,), level=-1.0)
    with pytest.raises(ValueError, match="forgetting must be in"):
        EffectivenessEstimator((2,), gain=K, period=T, forgetting=1.5)
