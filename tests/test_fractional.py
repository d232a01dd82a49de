"""Online Caputo operators against closed forms and a quadrature reference."""

from __future__ import annotations

import math
import warnings
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal, special

from fsmc_mj.core import fractional
from fsmc_mj.core.fractional import METHODS, Caputo, Oustaloup, SOECaputo, caputo_reference

ALPHAS = (0.3, 0.5, 0.7, 0.9)
ORDERS = ALPHAS + tuple(1.0 + a for a in ALPHAS)
GAMMA = math.gamma

# name -> (f, f', f'') as numpy callables.
SIGNALS = {
    "t": (lambda t: t, lambda t: np.ones_like(t), lambda t: np.zeros_like(t)),
    "t2": (lambda t: t**2, lambda t: 2 * t, lambda t: 2 + 0 * t),
    "t3": (lambda t: t**3, lambda t: 3 * t**2, lambda t: 6 * t),
    "sin": (np.sin, np.cos, lambda t: -np.sin(t)),
    "cos": (np.cos, lambda t: -np.sin(t), lambda t: -np.cos(t)),
    "exp": (lambda t: np.exp(-t), lambda t: -np.exp(-t), lambda t: np.exp(-t)),
}
NAMES = tuple(SIGNALS)
POWERS = {"t": 1, "t2": 2, "t3": 3}


def power_law(k: int, alpha: float, t: np.ndarray) -> np.ndarray:
    """Caputo D^α t^k = Γ(k+1)/Γ(k+1−α) t^(k−α); 0 when k < ⌈α⌉."""
    if k < math.ceil(alpha):
        return np.zeros_like(t)
    return GAMMA(k + 1) / GAMMA(k + 1 - alpha) * t ** (k - alpha)


@cache
def exact(name: str, alpha: float, times: tuple[float, ...]) -> np.ndarray:
    t = np.array(times)
    if name in POWERS:
        return power_law(POWERS[name], alpha, t)
    return caputo_reference(SIGNALS[name][math.ceil(alpha)], alpha, t)


def samples(dt: float, duration: float, names=NAMES) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) and the signals as channels (n, len(names))."""
    t = np.arange(round(duration / dt) + 1) * dt
    return t, np.stack([SIGNALS[name][0](t) for name in names], axis=1)


def run(op: Caputo, x: np.ndarray) -> np.ndarray:
    return np.array([op.step(row) for row in x])


def errors(y: np.ndarray, alpha: float, t: np.ndarray, index: np.ndarray, names=NAMES):
    """Max |error| per signal over the samples ``index``."""
    times = tuple(t[index].round(12))
    return np.array(
        [np.max(np.abs(y[index, j] - exact(name, alpha, times))) for j, name in enumerate(names)]
    )


def check_times(dt: float, duration: float, every: float) -> np.ndarray:
    """Sample indices on a grid of ``every`` seconds, plus the first 10 samples."""
    n = round(duration / dt)
    return np.unique(np.r_[np.arange(0, n + 1, round(every / dt)), np.arange(10), n])


# ------------------------------------------------------------------------- the oracle


@pytest.mark.parametrize("alpha", ORDERS)
def test_reference_quadrature_against_closed_forms(alpha):
    t = np.array([0.0, 1e-3, 0.1, 1.0, 3.7, 10.0])
    for k in (1, 2, 3):
        d = [None, lambda s, k=k: k * s ** (k - 1), lambda s, k=k: k * (k - 1) * s ** (k - 2)]
        np.testing.assert_allclose(
            caputo_reference(d[math.ceil(alpha)], alpha, t),
            power_law(k, alpha, t),
            rtol=1e-10,
            atol=1e-12,
        )
    # D^β e^{-t} = -e^{-t} t^{1-β} 1F1(1-β; 2-β; t) / Γ(2-β); one more derivative flips the sign.
    beta = alpha - math.floor(alpha)
    sign = -1.0 if alpha < 1 else 1.0
    closed = sign * np.exp(-t) * t ** (1 - beta) * special.hyp1f1(1 - beta, 2 - beta, t)
    np.testing.assert_allclose(
        caputo_reference(SIGNALS["exp"][math.ceil(alpha)], alpha, t),
        closed / GAMMA(2 - beta),
        rtol=1e-9,
        atol=1e-12,
    )


# ------------------------------------------------------------------------------- L1


def test_l1_acceptance_t_squared():
    """L1, α = 0.5, dt = 1e-3 over 10 s: max error on t² <= 2e-5 at every sample."""
    t, x = samples(1e-3, 10.0, ("t2",))
    y = run(Caputo(0.5, 1e-3, "l1", channels=1), x)[:, 0]
    error = np.max(np.abs(y - power_law(2, 0.5, t)))
    assert error <= 2e-5
    assert error > 1e-6  # the scheme is not exact for t²: the check would see a bug


@pytest.mark.parametrize("alpha", ORDERS)
def test_l1_exact_on_low_degree_polynomials(alpha):
    """Piecewise-linear (α < 1) or -quadratic (α > 1) data make L1 exact."""
    exact_names = ("t",) if alpha < 1 else ("t", "t2")
    t, x = samples(1e-3, 1.0, exact_names)
    y = run(Caputo(alpha, 1e-3, "l1", channels=len(exact_names)), x)
    start = 0 if alpha < 1 else 2  # alpha > 1: x''(0) is unknowable from x_0, x_1
    for j, name in enumerate(exact_names):
        truth = power_law(POWERS[name], alpha, t)
        np.testing.assert_allclose(y[start:, j], truth[start:], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("alpha", ORDERS)
def test_l1_converges_at_order_two_minus_beta(alpha):
    """Halving dt divides the error by 2^(2-β) (β = fractional part): O(dt^(2-β))."""
    beta = alpha - math.floor(alpha)
    names = ("t3", "sin", "cos", "exp") if alpha > 1 else ("t2", "t3", "sin", "cos", "exp")
    found = []
    for dt in (2e-3, 1e-3):
        t, x = samples(dt, 2.0, names)
        y = run(Caputo(alpha, dt, "l1", channels=len(names)), x)
        # Common times, from t = 0.02 s (past the first-sample transient).
        index = np.arange(round(0.02 / dt), len(t), round(0.04 / dt))
        found.append(errors(y, alpha, t, index, names))
    ratio = found[0] / found[1]
    np.testing.assert_allclose(ratio, 2 ** (2 - beta), rtol=0.1)
    assert np.all(found[1] < 3e-3)


@pytest.mark.parametrize("alpha", [0.5, 1.5])
def test_first_samples_are_zero_until_a_difference_exists(alpha):
    op = Caputo(alpha, 1e-3, "l1", channels=1)
    outputs = [op.step([v])[0] for v in (1.0, 2.0, 5.0)]
    assert outputs[0] == 0.0
    assert (outputs[1] == 0.0) == (alpha > 1)
    assert outputs[2] != 0.0


# ------------------------------------------------------------------------------ SOE


@pytest.mark.parametrize("alpha", ORDERS)
def test_soe_matches_l1_within_1e8(alpha):
    """On every test signal over 10 s: max |soe − l1| <= 1e-8 max |l1|."""
    _, x = samples(1e-3, 10.0)
    l1 = run(Caputo(alpha, 1e-3, "l1", channels=len(NAMES)), x)
    soe = run(Caputo(alpha, 1e-3, "soe", channels=len(NAMES)), x)
    scale = np.max(np.abs(l1), axis=0)
    scale[scale == 0] = 1.0  # D^(1+α) t = 0: absolute there
    assert np.all(np.max(np.abs(soe - l1), axis=0) <= 1e-8 * scale)


def test_soe_loose_tolerance_is_visible():
    """A coarse tol must show up as a larger deviation from l1 (the check can fail)."""
    _, x = samples(1e-3, 2.0, ("sin",))
    l1 = run(Caputo(0.5, 1e-3, "l1", channels=1), x)
    coarse = run(Caputo(0.5, 1e-3, "soe", channels=1, tol=1e-3), x)
    assert 1e-8 < np.max(np.abs(coarse - l1)) / np.max(np.abs(l1)) < 1e-2


@pytest.mark.parametrize("alpha", [0.3, 0.9, 1.5])
def test_soe_kernel_accuracy_and_mode_count(alpha):
    beta = alpha - math.floor(alpha)
    counts = []
    for tol in (1e-6, 1e-10):
        op = SOECaputo(alpha, 1e-3, tol=tol, horizon=100.0)
        assert op.kernel_error <= tol
        tau = np.geomspace(1e-3, 100.0, 777)  # off the construction grid
        approx = np.exp(-np.outer(tau, op.nodes)) @ op.weights
        assert np.max(np.abs(approx * tau**beta - 1)) <= tol
        counts.append(op.modes)
    assert counts[0] < counts[1] < 120


def test_soe_warns_once_past_its_horizon():
    op = Caputo(0.5, 1e-2, "soe", channels=1, horizon=0.1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for k in range(30):
            op.step([k * 0.01])
    assert [w.category for w in caught] == [RuntimeWarning]
    assert "horizon" in str(caught[0].message)


# ------------------------------------------------------------------------------- GL


@pytest.mark.parametrize("alpha", ORDERS)
def test_gl_is_first_order(alpha):
    """Halving dt halves the GL error (on t >= 0.5 s, away from the start)."""
    found = []
    for dt in (2e-3, 1e-3):
        t, x = samples(dt, 2.0)
        y = run(Caputo(alpha, dt, "gl", channels=len(NAMES)), x)
        index = np.arange(round(0.5 / dt), len(t), round(0.1 / dt))
        found.append(errors(y, alpha, t, index))
    ratio = np.array([a / b for a, b in zip(*found, strict=True) if a > 1e-12])
    assert len(ratio) >= 5
    np.testing.assert_allclose(ratio, 2.0, rtol=0.05)


@pytest.mark.parametrize("alpha", [0.5, 1.5])
def test_gl_without_subtraction_is_riemann_liouville(alpha):
    """f = cos t + sin t: RL adds f(0) t^-α/Γ(1-α) (+ f'(0) t^(1-α)/Γ(2-α) for α > 1)."""
    dt, m = 1e-3, math.ceil(alpha)
    t = np.arange(2001) * dt
    x = (np.cos(t) + np.sin(t))[:, None]
    index = np.arange(500, 2001, 100)
    times = t[index]
    caputo = exact("cos", alpha, tuple(times.round(12))) + exact("sin", alpha, tuple(times))
    rl = caputo + times**-alpha / GAMMA(1 - alpha)
    if m == 2:
        rl += times ** (1 - alpha) / GAMMA(2 - alpha)
    raw = run(Caputo(alpha, dt, "gl", channels=1, subtract_initial=False), x)[index, 0]
    fixed = run(Caputo(alpha, dt, "gl", channels=1), x)[index, 0]
    np.testing.assert_allclose(raw, rl, atol=5e-3)
    np.testing.assert_allclose(fixed, caputo, atol=5e-3)
    assert np.max(np.abs(raw - caputo)) > 0.1  # the two really differ


@pytest.mark.parametrize("alpha", [0.3, 0.7])
def test_gl_short_memory(alpha):
    dt, memory = 1e-3, 200
    t = np.arange(1001) * dt
    x = (1.0 + t)[:, None]  # raw GL (x(0) != 0), so the oldest sample always counts
    full = run(Caputo(alpha, dt, "gl", channels=1, subtract_initial=False), x)[:, 0]
    short = run(
        Caputo(alpha, dt, "gl_short", channels=1, subtract_initial=False, memory=memory), x
    )[:, 0]
    np.testing.assert_allclose(short[: memory + 1], full[: memory + 1], rtol=1e-13)
    assert short[memory + 1] != pytest.approx(full[memory + 1], rel=1e-6)
    # Short-memory principle: |error| <= M L^-α / Γ(1-α), M = max |x|, L = memory*dt.
    bound = np.max(x) * (memory * dt) ** -alpha / GAMMA(1 - alpha)
    gap = np.max(np.abs(short - full))
    assert 0.1 * bound < gap <= bound


# ------------------------------------------------------------------------ Oustaloup


@pytest.mark.parametrize("alpha", ORDERS)
def test_oustaloup_frequency_response_inside_band(alpha):
    """Documented: within [10 w_b, w_h/10], |gain error| <= 0.05 dB and phase error
    <= 6β degrees, plus the backward difference's ω dt/2 for α > 1."""
    op = Caputo(alpha, 1e-3, "oustaloup")
    w = np.geomspace(1e-2, 1e2, 400)
    ratio = op.frequency_response(w) / (1j * w) ** alpha
    beta = alpha - math.floor(alpha)
    phase_bound = 6 * beta + (math.degrees(1e2 * 1e-3 / 2) if alpha > 1 else 0.0)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) <= 0.05
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) <= 1.05 * phase_bound
    # Outside the band it is no longer s^α.
    far = op.frequency_response(np.array([1e-5])) / (1j * 1e-5) ** alpha
    assert abs(far[0]) > 2


@pytest.mark.parametrize("alpha", [0.5, 1.5])
def test_oustaloup_steps_like_the_tustin_cascade(alpha):
    """The state-space cascade equals scipy's bilinear transform of the same zpk."""
    dt, order, (w_b, w_h) = 1e-3, 5, (1e-3, 1e3)
    beta = alpha - math.floor(alpha)
    k = np.arange(-order, order + 1)
    span = w_h / w_b
    zeros = -w_b * span ** ((k + order + (1 - beta) / 2) / (2 * order + 1))
    poles = -w_b * span ** ((k + order + (1 + beta) / 2) / (2 * order + 1))
    sos = signal.zpk2sos(*signal.bilinear_zpk(zeros, poles, w_h**beta, fs=1 / dt))
    t = np.arange(3000) * dt
    x = np.sin(3 * t) + 0.5 * t**2 + 0.2
    u = x - x[0]
    if alpha > 1:
        u = u - t * (x[1] - x[0]) / dt
        u = np.diff(u, prepend=0.0) / dt
    expected = signal.sosfilt(sos, u)
    got = run(Caputo(alpha, dt, "oustaloup", channels=1), x[:, None])[:, 0]
    np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-8 * np.max(np.abs(expected)))


def test_oustaloup_time_domain_accuracy():
    """Documented (α = 0.5, dt = 1e-3, 10 s): max error t² 0.09, sin 0.01, cos 0.002."""
    names = ("t2", "sin", "cos")
    t, x = samples(1e-3, 10.0, names)
    y = run(Caputo(0.5, 1e-3, "oustaloup", channels=3), x)
    found = errors(y, 0.5, t, check_times(1e-3, 10.0, 0.05), names)
    assert np.all(found <= [0.09, 0.01, 0.002])
    assert np.all(found > [0.01, 1e-3, 1e-4])  # far from l1: the band limits it


def test_oustaloup_refuses_band_above_nyquist():
    with pytest.raises(ValueError, match=r"w_h = 4000 rad/s.*pi/dt = 3141\.59"):
        Caputo(0.5, 1e-3, "oustaloup", band=(1e-3, 4000.0))
    Caputo(0.5, 1e-3, "oustaloup", band=(1e-3, math.pi / 1e-3))  # at Nyquist: allowed


# ----------------------------------------------------------------- shared behaviour


def options(method: str) -> dict:
    return {"memory": 50} if method == "gl_short" else {}


@pytest.mark.parametrize("alpha", [0.5, 1.5])
@pytest.mark.parametrize("method", METHODS)
def test_batch_equals_separate_operators(method, alpha):
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(size=(300, 3, 2)), axis=0) * 1e-2
    batch = run(Caputo(alpha, 1e-3, method, channels=(3, 2), **options(method)), x)
    assert batch.shape == (300, 3, 2)
    for i in range(3):
        alone = run(Caputo(alpha, 1e-3, method, channels=2, **options(method)), x[:, i])
        # Only the summation order of the dot products may differ.
        np.testing.assert_allclose(batch[:, i], alone, rtol=0, atol=1e-13 * np.max(np.abs(alone)))


@pytest.mark.parametrize("method", METHODS)
def test_reset_forgets_everything(method):
    t = np.arange(400) * 1e-3
    a = np.stack([np.cos(5 * t), t], axis=1)
    b = np.stack([np.sin(t) + 1, t**2 - 2], axis=1)
    op = Caputo(1.5, 1e-3, method, **options(method))
    run(op, a)
    op.reset()
    assert op.samples == 0
    np.testing.assert_array_equal(run(op, b), run(Caputo(1.5, 1e-3, method, **options(method)), b))


@pytest.mark.parametrize("method", METHODS)
def test_step_returns_a_fresh_array(method):
    op = Caputo(0.5, 1e-3, method, **options(method))
    first = [op.step([k * 1e-3, 1.0]) for k in range(5)]
    kept = [y.copy() for y in first]
    op.step([9.0, 9.0])
    for y, z in zip(first, kept, strict=True):
        np.testing.assert_array_equal(y, z)


@pytest.mark.parametrize("alpha", [0.5, 1.5])
@pytest.mark.parametrize("method", METHODS)
def test_advance_equals_stepping(method, alpha):
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.normal(size=(1500, 2)), axis=0) * 1e-2
    stepped = Caputo(alpha, 1e-3, method, **options(method))
    run(stepped, x[:1200])
    jumped = Caputo(alpha, 1e-3, method, **options(method))
    jumped.advance(x[:1])
    jumped.advance(x[1:700])
    jumped.advance(x[700:1200])
    assert jumped.samples == 1200
    np.testing.assert_allclose(run(jumped, x[1200:]), run(stepped, x[1200:]), rtol=1e-11)


@given(
    a=st.floats(-3, 3),
    b=st.floats(-3, 3),
    seed=st.integers(0, 2**16),
    alpha=st.sampled_from([0.25, 0.8, 1.2, 1.75]),
)
@settings(max_examples=15, deadline=None)
def test_every_method_is_linear(a, b, seed, alpha):
    rng = np.random.default_rng(seed)
    u, v = rng.normal(size=(2, 40, 1))
    for method in METHODS:
        op = Caputo(alpha, 1e-3, method, channels=3, **options(method))
        y = run(op, np.concatenate([u, v, a * u + b * v], axis=1))
        scale = 1.0 + np.max(np.abs(y))
        np.testing.assert_allclose(y[:, 2], a * y[:, 0] + b * y[:, 1], atol=1e-9 * scale)


def test_d_one_plus_alpha_versus_difference_of_d_alpha():
    """d/dt D^α e = D^(1+α) e + ė(0) t^-α / Γ(1-α) (docs/fractional.md, FSMC section)."""
    alpha, dt = 0.5, 1e-3
    t = np.arange(3001) * dt
    e = np.stack([np.sin(t), np.cos(t)], axis=1)  # ė(0) = 1 and 0
    d_alpha = run(Caputo(alpha, dt, "soe"), e)
    d_one_alpha = run(Caputo(1 + alpha, dt, "soe"), e)
    # The backward difference sits at the half step: compare there.
    difference = np.diff(d_alpha, axis=0) / dt
    middle = (d_one_alpha[1:] + d_one_alpha[:-1]) / 2
    half = t[1:] - dt / 2
    later = half >= 0.05
    tail = half[later] ** -alpha / GAMMA(1 - alpha)
    np.testing.assert_allclose(difference[later, 0], middle[later, 0] + tail, atol=1e-4)
    np.testing.assert_allclose(difference[later, 1], middle[later, 1], atol=1e-4)
    assert np.max(np.abs(difference[later, 0] - middle[later, 0])) > 1.0  # the tail is real


def test_subnormals_are_flushed(monkeypatch):
    state = np.array([1.0, -0.5, 1e-250, -1e-310, 5e-324, 0.0])
    fractional._flush_subnormals(state)
    np.testing.assert_array_equal(state, [1.0, -0.5, 0.0, 0.0, 0.0, 0.0])
    calls = []
    monkeypatch.setattr(fractional, "_flush_subnormals", lambda a: calls.append(a.shape))
    for method in ("soe", "oustaloup"):
        calls.clear()
        op = Caputo(0.5, 1e-3, method)
        for _ in range(3000):
            op.step([1.0, 2.0])
        assert len(calls) in (2, 3), method  # every 1024 samples


# -------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha": 1.0}, "non-integer"),
        ({"alpha": 0.0}, "non-integer"),
        ({"alpha": 2.0}, "non-integer"),
        ({"alpha": -0.5}, "non-integer"),
        ({"alpha": 2.5}, "non-integer"),
        ({"alpha": math.nan}, "non-integer"),
        ({"alpha": "0.5"}, "real number"),
        ({"alpha": True}, "real number"),
        ({"dt": 0.0}, "dt must be"),
        ({"dt": -1e-3}, "dt must be"),
        ({"dt": math.inf}, "dt must be"),
        ({"dt": math.nan}, "dt must be"),
        ({"method": "fft"}, "unknown method"),
        ({"method": "soe", "memory": 10}, "unknown option"),
        ({"method": "l1", "tol": 1e-9}, "unknown option"),
        ({"channels": 0}, "channels"),
        ({"channels": 2.0}, "channels"),
        ({"channels": (3, 0)}, "channels"),
        ({"channels": ()}, "channels"),
        ({"method": "soe", "tol": 0.0}, "tol"),
        ({"method": "soe", "tol": 0.5}, "tol"),
        ({"method": "soe", "horizon": 1e-3}, "horizon"),
        ({"method": "gl_short", "memory": 0}, "memory"),
        ({"method": "gl_short", "memory": 10.5}, "memory"),
        ({"method": "gl", "subtract_initial": "yes"}, "subtract_initial"),
        ({"method": "oustaloup", "band": (1e3, 1e-3)}, "w_b < w_h"),
        ({"method": "oustaloup", "band": (0.0, 1e3)}, "w_b"),
        ({"method": "oustaloup", "band": 1e3}, "pair"),
        ({"method": "oustaloup", "order": 0}, "order"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    args = {"alpha": 0.5, "dt": 1e-3, **kwargs}
    with pytest.raises(ValueError, match=match):
        Caputo(**args)


def test_subclass_refuses_another_method():
    with pytest.raises(ValueError, match="implements 'oustaloup'"):
        Oustaloup(0.5, 1e-3, "soe")


@pytest.mark.parametrize("method", METHODS)
def test_bad_samples_raise_and_leave_state_alone(method):
    op = Caputo(1.5, 1e-3, method, **options(method))
    reference = Caputo(1.5, 1e-3, method, **options(method))
    for k in range(5):
        op.step([k * 1e-3, 1.0])
        reference.step([k * 1e-3, 1.0])
    for bad, match in (
        ([1.0, 2.0, 3.0], "shape"),
        ([[1.0, 2.0]], "shape"),
        (1.0, "shape"),
        ([math.nan, 0.0], "finite"),
        ([0.0, math.inf], "finite"),
    ):
        with pytest.raises(ValueError, match=match):
            op.step(bad)
    with pytest.raises(ValueError, match="shape"):
        op.advance(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        op.advance(np.full((3, 2), math.nan))
    assert op.samples == 5
    np.testing.assert_array_equal(op.step([1.0, 1.0]), reference.step([1.0, 1.0]))
    # Huge but finite values are not mistaken for non-finite ones.
    op.step([1e200, -1e200])
