r"""Online Caputo fractional derivatives of sampled signals.

The fractional-order sliding surface needs :math:`D^\alpha e` and :math:`D^{1+\alpha} e`
of the tracking error, one new sample per control period. This module evaluates the
Caputo derivative (the paper's eq. 2)

.. math::

    D^\alpha x(t) = \frac{1}{\Gamma(m - \alpha)}
        \int_0^t \frac{x^{(m)}(\tau)}{(t - \tau)^{\alpha + 1 - m}}\, d\tau,
    \qquad m - 1 < \alpha < m,\ m \in \{1, 2\},

online: `Caputo.step` takes the newest sample and returns the derivative at that
sample's time. Sample 0 is at t = 0 and the step is constant. All methods share the
interface; ``method=`` picks the discretisation (see `METHODS` and docs/fractional.md):

- ``"l1"``: the L1 product-integration scheme with full memory (the reference);
- ``"soe"``: the same scheme with its history kernel replaced by a sum of
  exponentials (Jiang, Zhang, Zhang & Zhang, Commun. Comput. Phys. 21 (2017) 650):
  O(1) cost per step, the default;
- ``"gl"`` / ``"gl_short"``: Grünwald–Letnikov with full or windowed memory;
- ``"oustaloup"``: Oustaloup's recursive zero/pole approximation as a digital filter.

Every operator is vectorised over the channels of one sample (``channels=2`` for the
two joints, ``channels=(batch, 2)`` for batches).
"""

from __future__ import annotations

import inspect
import math
import numbers
import warnings
from collections.abc import Callable
from functools import lru_cache
from typing import Any, ClassVar, Literal, get_args

import numpy as np
from scipy import integrate, special

__all__ = [
    "DERIVATIVES",
    "METHODS",
    "Caputo",
    "Derivative",
    "GrunwaldLetnikov",
    "L1Caputo",
    "Method",
    "Oustaloup",
    "SOECaputo",
    "ShortMemoryGL",
    "caputo_reference",
]

#: A discretisation of the Caputo operator (docs/fractional.md); ``soe`` is the default.
Method = Literal["soe", "l1", "gl", "gl_short", "oustaloup"]
METHODS: tuple[str, ...] = get_args(Method)
"""The values accepted by ``Caputo(..., method=...)``."""
#: How an FSMC forms D^(1+α) e: a Caputo operator of order 1 + α, or the backward
#: difference of its D^α e.
Derivative = Literal["caputo", "difference"]
DERIVATIVES: tuple[str, ...] = get_args(Derivative)

# Options every method accepts; the rest are method-specific keyword arguments.
_COMMON = frozenset({"self", "alpha", "dt", "method", "channels"})


def _order(alpha: Any) -> float:
    """``alpha`` as a float in (0, 1) ∪ (1, 2), or a ValueError."""
    if isinstance(alpha, bool) or not isinstance(alpha, numbers.Real):
        raise ValueError(f"alpha must be a real number, got {alpha!r}")
    value = float(alpha)
    if not (math.isfinite(value) and 0.0 < value < 2.0 and value != 1.0):
        raise ValueError(f"alpha must lie in (0, 1) or (1, 2) (a non-integer order), got {alpha!r}")
    return value


def _positive(name: str, value: Any) -> float:
    """``value`` as a finite float > 0, or a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _count(name: str, value: Any) -> int:
    """``value`` as an int >= 1, or a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _sample_shape(channels: Any) -> tuple[int, ...]:
    """The shape of one sample: ``(channels,)`` for an int, the tuple itself otherwise."""
    dims = (channels,) if not isinstance(channels, tuple) else channels
    if not dims or not all(
        isinstance(c, numbers.Integral) and not isinstance(c, bool) and c >= 1 for c in dims
    ):
        raise ValueError(
            f"channels must be an integer >= 1 or a non-empty tuple of them, got {channels!r}"
        )
    return tuple(int(c) for c in dims)


class Caputo:
    r"""Online Caputo derivative :math:`D^\alpha` of a sampled signal.

    .. math::

        D^\alpha x(t) = \frac{1}{\Gamma(m - \alpha)}
            \int_0^t \frac{x^{(m)}(\tau)}{(t - \tau)^{\alpha + 1 - m}}\, d\tau,
        \qquad m = \lceil \alpha \rceil

    ``Caputo(alpha, dt, method)`` returns the subclass that implements ``method``
    (`L1Caputo`, `SOECaputo`, `GrunwaldLetnikov`, `ShortMemoryGL`, `Oustaloup`);
    each can also be built directly.

    Parameters
    ----------
    alpha : float
        Order, in (0, 1) or (1, 2). For 1 < α < 2 the operator is Caputo
        :math:`D^{\alpha-1}` of the first derivative (the FSMC's
        :math:`D^{1+\alpha} e` with ``derivative="caputo"``).
    dt : float
        Sampling step, s (> 0). Sample ``n`` is at ``t = n * dt``.
    method : str
        One of `METHODS`; default ``"soe"``.
    channels : int or tuple of int
        Shape of one sample: ``2`` means x has shape (2,), ``(batch, 2)`` means
        shape (batch, 2). Channels are independent.
    **options
        Method-specific keyword options, documented on each subclass:
        ``soe``: ``tol``, ``horizon``; ``gl``: ``subtract_initial``;
        ``gl_short``: ``subtract_initial``, ``memory``; ``oustaloup``:
        ``subtract_initial``, ``band``, ``order``.

    Raises
    ------
    ValueError
        For an integer or out-of-range ``alpha``, ``dt <= 0`` or non-finite, an
        unknown method or option, or invalid ``channels``.

    Examples
    --------
    >>> d = Caputo(0.5, 1e-3, channels=2)
    >>> for n in range(1001):
    ...     y = d.step([(n * 1e-3) ** 2, 0.0])
    >>> round(float(y[0]), 4)  # Γ(3)/Γ(2.5) t^1.5 at t = 1
    1.5045
    """

    #: Method name, set on each implementing subclass.
    name: ClassVar[str]
    #: True when memory and per-step cost grow with the number of samples.
    full_memory: ClassVar[bool] = False
    _registry: ClassVar[dict[str, type[Caputo]]] = {}
    # Samples that `advance` pushes one by one before a vectorised `_advance`.
    _warmup: ClassVar[int] = 3

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            Caputo._registry[cls.name] = cls

    def __new__(cls, alpha: Any = None, dt: Any = None, method: str = "soe", **options: Any):
        if cls is not Caputo:
            return super().__new__(cls)
        impl = Caputo._registry.get(method) if isinstance(method, str) else None
        if impl is None:
            raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
        allowed = set(inspect.signature(impl.__init__).parameters) - _COMMON
        unknown = sorted(set(options) - allowed - {"channels"})
        if unknown:
            raise ValueError(
                f"unknown option(s) {unknown} for method {method!r}; "
                f"it accepts {sorted(allowed) or 'none'}"
            )
        return super().__new__(impl)

    def __init__(
        self, alpha: float, dt: float, method: str | None = None, *, channels: int | tuple = 2
    ) -> None:
        if method is not None and method != self.name:
            raise ValueError(f"{type(self).__name__} implements {self.name!r}, not {method!r}")
        self.alpha = _order(alpha)
        self.dt = _positive("dt", dt)
        self.method = self.name
        self.shape = _sample_shape(channels)
        self._size = math.prod(self.shape)
        # m = ceil(alpha): the integer derivative inside the Caputo integral; the
        # kernel is tau^(-beta) with beta = alpha - (m - 1) in (0, 1).
        self._m = 1 if self.alpha < 1.0 else 2
        self._beta = self.alpha - (self._m - 1)
        self._n = 0

    @property
    def samples(self) -> int:
        """Number of samples pushed since construction or the last `reset`."""
        return self._n

    def step(self, x: Any) -> np.ndarray:
        """Push the newest sample and return :math:`D^\\alpha x` at its time.

        Parameters
        ----------
        x : array_like, shape ``self.shape``
            The sample at ``t = samples * dt``.

        Returns
        -------
        ndarray, shape ``self.shape``
            A new array (never a view of the operator's state).

        Raises
        ------
        ValueError
            When ``x`` has the wrong shape or is not finite; the operator's state is
            then unchanged.
        """
        x = np.asarray(x, dtype=float)
        if x.shape != self.shape:
            raise ValueError(f"x must have shape {self.shape}, got {x.shape}")
        # One cheap reduction; the exact check only runs if it overflowed or is nan/inf.
        if not math.isfinite(np.vdot(x, x)) and not np.isfinite(x).all():
            raise ValueError(f"x must be finite, got {x}")
        y = self._step(x)
        self._n += 1
        return y

    def advance(self, samples: Any) -> None:
        """Push many samples at once without returning the derivatives.

        Equivalent to calling `step` on each row, but vectorised for the memory-based
        methods (``l1``, ``gl``, ``gl_short``) and ``soe``: used to warm an operator up
        to a long history (e.g. by the benchmark).

        Parameters
        ----------
        samples : array_like, shape ``(k,) + self.shape``
            Consecutive samples, oldest first.
        """
        block = np.asarray(samples, dtype=float)
        if block.ndim != len(self.shape) + 1 or block.shape[1:] != self.shape:
            raise ValueError(f"samples must have shape (k,) + {self.shape}, got {block.shape}")
        if not np.isfinite(block).all():
            raise ValueError("samples must be finite")
        head = min(len(block), max(0, self._warmup - self._n))
        for row in block[:head]:
            self._step(row)
            self._n += 1
        if head < len(block):
            self._advance(block[head:])

    def reset(self) -> None:
        """Forget all samples: the next `step` is t = 0 again."""
        self._n = 0
        self._reset()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(alpha={self.alpha}, dt={self.dt}, "
            f"channels={self.shape}, samples={self._n})"
        )

    # Hooks for the implementations.
    def _step(self, x: np.ndarray) -> np.ndarray:
        """D^alpha at sample ``self._n`` given that sample ``x`` (valid, right shape)."""
        raise NotImplementedError

    def _advance(self, block: np.ndarray) -> None:
        """Push ``block`` (k, *shape), ``self._n >= _warmup``; updates ``self._n``."""
        for row in block:
            self._step(row)
            self._n += 1

    def _reset(self) -> None:
        raise NotImplementedError


# Decaying states (soe modes, oustaloup sections) fed a constant signal sink through the
# subnormal range, where float arithmetic is 10-100x slower. Every _FLUSH_EVERY steps,
# entries below _FLUSH_RATIO times the largest are set to zero (a change far below
# rounding error).
_FLUSH_EVERY = 1024
_FLUSH_RATIO = 1e-200


def _flush_subnormals(state: np.ndarray) -> None:
    magnitude = np.abs(state)
    state[magnitude < _FLUSH_RATIO * magnitude.max()] = 0.0


# --------------------------------------------------------------------------- L1 family


def _l1_weights(beta: float, n: int) -> np.ndarray:
    """:math:`b_k = (k+1)^{1-\\beta} - k^{1-\\beta}`, k < n, without cancellation."""
    k = np.arange(1, n, dtype=float)
    b = np.empty(n)
    b[0] = 1.0
    b[1:] = k ** (1.0 - beta) * np.expm1((1.0 - beta) * np.log1p(1.0 / k))
    return b


class _History:
    """All pushed rows, newest first and contiguous, in a buffer that grows by doubling.

    ``dot()`` is then one BLAS call: ``weights[:n] @ rows``.
    """

    _INITIAL = 1024

    def __init__(self, width: int, weights: Callable[[int], np.ndarray]) -> None:
        self._width = width
        self._weights_for = weights
        self._buf = np.zeros((self._INITIAL, width))
        self._w = weights(self._INITIAL)
        self._start = self._INITIAL

    def __len__(self) -> int:
        return len(self._buf) - self._start

    def _reserve(self, extra: int) -> None:
        need = len(self) + extra
        if need <= len(self._buf):
            return
        # Leave room for more single pushes after a large extend (amortised doubling).
        cap = max(2 * len(self._buf), need + self._INITIAL)
        buf = np.zeros((cap, self._width))
        buf[cap - len(self) :] = self._buf[self._start :]
        self._start = cap - len(self)
        self._buf = buf
        self._w = self._weights_for(cap)

    def push(self, row: np.ndarray) -> None:
        if self._start == 0:
            self._reserve(1)
        self._start -= 1
        self._buf[self._start] = row

    def extend(self, rows: np.ndarray) -> None:
        """Push ``rows`` (k, width), oldest first."""
        self._reserve(len(rows))
        self._buf[self._start - len(rows) : self._start] = rows[::-1]
        self._start -= len(rows)

    @property
    def newest(self) -> np.ndarray:
        """View of the newest row (writable)."""
        return self._buf[self._start]

    def dot(self) -> np.ndarray:
        return self._w[: len(self)] @ self._buf[self._start :]

    def clear(self) -> None:
        self._start = len(self._buf)


class _DifferenceScheme(Caputo):
    r"""The L1 family: the m-th backward differences :math:`\delta_n` of the samples.

    For 0 < α < 1, :math:`\delta_n = x_n - x_{n-1}`; for 1 < α < 2,
    :math:`\delta_n = x_n - 2x_{n-1} + x_{n-2}`. Both `L1Caputo` and `SOECaputo`
    consume this stream.
    """

    def __init__(
        self, alpha: float, dt: float, method: str | None = None, *, channels: int | tuple = 2
    ) -> None:
        super().__init__(alpha, dt, method, channels=channels)
        self._last = np.zeros(self.shape)
        self._dx = np.zeros(self.shape)
        self._dx_new = np.zeros(self.shape)
        self._delta = np.zeros(self.shape)
        # L1 weight scale: dt^(-alpha) / Gamma(2 - beta), i.e. Gamma(2-alpha) or Gamma(3-alpha).
        self._scale = self.dt ** (-self.alpha) / math.gamma(2.0 - self._beta)

    def _difference(self, x: np.ndarray) -> bool:
        """Write δ_n into ``self._delta``; False while it is not defined (n < m)."""
        if self._m == 1:
            np.subtract(x, self._last, out=self._delta)
        else:
            np.subtract(x, self._last, out=self._dx_new)
            np.subtract(self._dx_new, self._dx, out=self._delta)
            self._dx, self._dx_new = self._dx_new, self._dx
        np.copyto(self._last, x)
        return self._n >= self._m

    def _differences(self, block: np.ndarray) -> np.ndarray:
        """δ for every row of ``block`` (vectorised `_difference`, needs n >= m)."""
        previous = [self._last - self._dx, self._last] if self._m == 2 else [self._last]
        rows = np.concatenate([np.stack(previous), block])
        np.subtract(rows[-1], rows[-2], out=self._dx)
        np.copyto(self._last, rows[-1])
        return np.diff(rows, n=self._m, axis=0)

    def _reset(self) -> None:
        for buf in (self._last, self._dx, self._dx_new, self._delta):
            buf.fill(0.0)


class L1Caputo(_DifferenceScheme):
    r"""Caputo L1 scheme with full memory (the reference).

    On each interval :math:`[t_{j-1}, t_j]` the m-th derivative is replaced by a
    constant :math:`d_j / \Delta t^m` and the kernel is integrated exactly:

    .. math::

        D^\alpha x(t_n) \approx \frac{\Delta t^{-\alpha}}{\Gamma(2-\beta)}
            \sum_{j=1}^{n} b_{n-j}\, d_j,\qquad
        b_k = (k+1)^{1-\beta} - k^{1-\beta},\quad \beta = \alpha - m + 1.

    0 < α < 1: :math:`d_j = x_j - x_{j-1}` (the classic L1 scheme, error
    :math:`O(\Delta t^{2-\alpha})`).

    1 < α < 2: :math:`d_j` estimates :math:`\Delta t^2 x''(t_{j-1/2})` by the mean
    of the two neighbouring second differences
    :math:`\delta_j = x_j - 2x_{j-1} + x_{j-2}` (which sit at :math:`t_{j-1}`):
    :math:`d_j = (\delta_j + \delta_{j+1})/2`. Online, :math:`\delta_{n+1}` is not
    known yet, so the newest interval uses :math:`d_n = \delta_n` and is revised one
    step later; the first interval, where x'(0) is unknown, uses
    :math:`d_1 = \delta_2`. This is exact for quadratics and
    :math:`O(\Delta t^{3-\alpha})` for smooth x, unlike the textbook second-difference
    L1 formula (:math:`d_j = \delta_j`, a half-step lag, O(Δt)). The output is 0 at
    sample 0 (and sample 1 for α > 1), where no difference exists yet.

    Cost per step O(n) (one ``dot``) and memory O(n) (a doubling buffer).
    """

    name = "l1"
    full_memory = True

    def __init__(
        self, alpha: float, dt: float, method: str | None = None, *, channels: int | tuple = 2
    ) -> None:
        super().__init__(alpha, dt, method, channels=channels)
        beta, scale = self._beta, self._scale
        self._history = _History(self._size, lambda n: scale * _l1_weights(beta, n))
        self._flat_delta = self._delta.reshape(-1)

    def _step(self, x: np.ndarray) -> np.ndarray:
        if not self._difference(x):
            return np.zeros(self.shape)
        if self._m == 2:
            if self._n == 2:
                self._history.push(self._flat_delta)  # d_1 = δ_2
            else:
                newest = self._history.newest  # d_{n-1}: δ_{n-1} -> (δ_{n-1} + δ_n) / 2
                newest += self._flat_delta
                newest *= 0.5
        self._history.push(self._flat_delta)
        return self._history.dot().reshape(self.shape)

    def _advance(self, block: np.ndarray) -> None:
        d = self._differences(block).reshape(len(block), -1)
        if self._m == 2:
            newest = self._history.newest
            newest += d[0]
            newest *= 0.5
            d = np.concatenate([0.5 * (d[:-1] + d[1:]), d[-1:]])
        self._history.extend(d)
        self._n += len(block)

    def _reset(self) -> None:
        super()._reset()
        self._history.clear()


@lru_cache(maxsize=64)
def _soe_nodes(beta: float, delta: float, horizon: float, tol: float):
    r"""Exponents s and weights w with :math:`|\sum_l w_l e^{-s_l t} t^\beta - 1| \le tol`.

    From :math:`t^{-\beta} = \Gamma(\beta)^{-1} \int_0^\infty s^{\beta-1} e^{-st} ds`
    on :math:`t \in [\delta, T]`: the tail beyond
    :math:`s_{max} = Q^{-1}(\beta, tol/4)/\delta` is dropped (its relative size is
    :math:`Q(\beta, s_{max} t) \le tol/4`), :math:`[0, 1/T]` gets a Gauss–Jacobi rule
    with weight :math:`s^{\beta-1}` and :math:`[1/T, s_{max}]` a composite
    Gauss–Legendre rule in :math:`\ln s` (panels of 8 e-folds). Each rule's node
    count is raised until its error, checked on 4000 log-spaced t, is at most tol/4.

    Returns
    -------
    s, w : ndarray
        Exponents (1/s) and weights.
    error : float
        The checked maximum relative error of the sum on [δ, T].
    """
    t = np.geomspace(delta, horizon, 4000)
    t_beta = t**beta
    gamma_beta = math.gamma(beta)
    s_max = float(special.gammainccinv(beta, tol / 4)) / delta
    s_0 = 1.0 / horizon

    def relative(s: np.ndarray, w: np.ndarray) -> np.ndarray:
        return np.exp(-np.outer(t, s)) @ w * t_beta

    head_exact = special.gammainc(beta, s_0 * t)
    for count in range(2, 65):
        x, wx = special.roots_jacobi(count, 0.0, beta - 1.0)
        s_head = s_0 * (x + 1.0) / 2.0
        w_head = wx * (s_0 / 2.0) ** beta / gamma_beta
        if np.max(np.abs(relative(s_head, w_head) - head_exact)) <= tol / 4:
            break
    else:
        raise ValueError(f"tol={tol:g} is not reachable in floating point")

    body_exact = special.gammainc(beta, s_max * t) - head_exact
    edges = np.linspace(math.log(s_0), math.log(s_max), math.ceil(math.log(s_max / s_0) / 8) + 1)
    half, mid = np.diff(edges)[:, None] / 2.0, (edges[:-1] + edges[1:])[:, None] / 2.0
    for count in range(2, 201):
        x, wx = special.roots_legendre(count)
        u = (mid + half * x).ravel()
        s_body = np.exp(u)
        w_body = (half * wx).ravel() * np.exp(beta * u) / gamma_beta
        if np.max(np.abs(relative(s_body, w_body) - body_exact)) <= tol / 4:
            break
    else:
        raise ValueError(f"tol={tol:g} is not reachable in floating point")

    s = np.concatenate([s_head, s_body])
    w = np.concatenate([w_head, w_body])
    error = float(np.max(np.abs(relative(s, w) - 1.0)))
    for a in (s, w):
        a.flags.writeable = False
    return s, w, error


class SOECaputo(_DifferenceScheme):
    r"""Fast L1 scheme: the L1 history kernel as a sum of exponentials (the default).

    Same discretisation as `L1Caputo`, but for lags :math:`k \ge 1` the kernel
    :math:`\tau^{-\beta}` on :math:`\tau \in [\Delta t, T]` is replaced by

    .. math::

        \tau^{-\beta} \approx \sum_{l=1}^{L} \omega_l e^{-s_l \tau},
        \qquad \text{relative error} \le \mathrm{tol},

    (Jiang, Zhang, Zhang & Zhang, Commun. Comput. Phys. 21 (2017) 650,
    arXiv:1511.03453). Integrated exactly over each interval, lag k gets weight
    :math:`\sum_l \gamma_l e^{-s_l k \Delta t}`, so the history is L modes
    :math:`H_l`, each updated by the exact recursion
    :math:`H_l \leftarrow e^{-s_l \Delta t} H_l + \delta_n`; the newest interval is
    exact L1. Cost per step O(L) = O(log(T/Δt) log(1/tol)), independent of n;
    memory L + 1 numbers per channel. With the defaults (α = 0.5, Δt = 1e-3) L = 86.

    Nodes and weights: Gauss–Jacobi on [0, 1/T] and composite Gauss–Legendre in
    log s up to :math:`s_{max} \approx \ln(1/tol)/\Delta t` of the integral
    :math:`\tau^{-\beta} = \Gamma(\beta)^{-1}\int_0^\infty s^{\beta-1}e^{-s\tau}ds`,
    node counts raised until the relative error, checked on 4000 log-spaced
    τ in [Δt, T], is at most tol (`kernel_error`).

    Parameters
    ----------
    tol : float
        Relative accuracy of the kernel, in [1e-14, 0.1]. The output then differs from
        `L1Caputo` by at most ``tol`` times the sum of the absolute L1 terms. The
        default 1e-10 keeps it within 1e-8 (relative) of ``l1`` on smooth signals.
    horizon : float
        Longest run covered, s (default 1e4). Past ``horizon`` the kernel error is no
        longer bounded; a `RuntimeWarning` is issued once.

    Notes
    -----
    For 1 < α < 2 the interval averaging of `L1Caputo` is folded into the weights:
    lag-k weight :math:`(K_k + K_{k+1})/2`, mode weight
    :math:`\gamma_l = \kappa_l (1 + e^{-s_l\Delta t})/2`.
    """

    name = "soe"

    def __init__(
        self,
        alpha: float,
        dt: float,
        method: str | None = None,
        *,
        channels: int | tuple = 2,
        tol: float = 1e-10,
        horizon: float = 1e4,
    ) -> None:
        super().__init__(alpha, dt, method, channels=channels)
        tol = _positive("tol", tol)
        if not 1e-14 <= tol <= 0.1:
            raise ValueError(f"tol must be in [1e-14, 0.1], got {tol!r}")
        horizon = _positive("horizon", horizon)
        if horizon <= 2 * self.dt:
            raise ValueError(f"horizon must exceed 2*dt = {2 * self.dt:g} s, got {horizon!r}")
        self.tol, self.horizon = tol, horizon
        s, w, self.kernel_error = _soe_nodes(self._beta, self.dt, horizon, tol)
        self.nodes, self.weights = s, w
        decay = np.exp(-s * self.dt)
        # kappa_l: weight of mode l for one interval, from the exact integral of e^(-s tau).
        kappa = w * -np.expm1(-s * self.dt) / s / (math.gamma(1.0 - self._beta) * self.dt**self._m)
        b_1 = _l1_weights(self._beta, 2)[1]
        if self._m == 1:
            gamma, w_0 = kappa, self._scale
        else:
            gamma, w_0 = kappa * (1.0 + decay) / 2.0, self._scale * (1.0 + b_1 / 2.0)
        # One extra, non-decaying column holds the newest δ, so that a single dot gives
        # local + history: y = coef @ state, with state_L = δ_n.
        self._decay = np.append(decay, 0.0)
        self._coef = np.append(gamma, w_0 - gamma.sum())
        # α > 1: δ_1 (set to δ_2) carries only K_{n-1}/2, i.e. 1/(1 + e^(-s dt)) per mode.
        self._first = np.append(1.0 / (1.0 + decay), 0.0)
        self._state = np.zeros((*self.shape, len(self._decay)))
        self._delta_column = self._delta[..., None]
        self._horizon_steps = horizon / self.dt
        self._warn_after = self._horizon_steps

    @property
    def modes(self) -> int:
        """Number of exponential modes L."""
        return len(self.nodes)

    def _check_horizon(self, last: int) -> None:
        if last > self._warn_after:
            self._warn_after = math.inf
            warnings.warn(
                f"soe operator ran past its horizon of {self.horizon:g} s; the kernel "
                "error is no longer bounded by tol: pass a larger horizon",
                RuntimeWarning,
                stacklevel=4,
            )

    def _step(self, x: np.ndarray) -> np.ndarray:
        if not self._difference(x):
            return np.zeros(self.shape)
        if self._n > self._warn_after:
            self._check_horizon(self._n)
        state = self._state
        if self._n % _FLUSH_EVERY == 0:
            # Block by block over the leading channel axes (a view each), so that row b
            # of channels (batch, 2) is flushed as an operator of channels 2 alone.
            for block in state.reshape(-1, *state.shape[-2:]):
                _flush_subnormals(block)
        if self._m == 2 and self._n == 2:
            np.multiply(self._delta_column, self._first, out=state)
        np.multiply(state, self._decay, out=state)
        np.add(state, self._delta_column, out=state)
        # matmul over the leading rows is one gemv per (channels[-1], L) block, so row b
        # of channels (batch, 2) is bit-identical to an operator of channels 2 alone.
        return np.matmul(state, self._coef)

    def _advance(self, block: np.ndarray, chunk: int = 512) -> None:
        self._check_horizon(self._n + len(block) - 1)
        d = self._differences(block)
        for start in range(0, len(d), chunk):
            part = d[start : start + chunk]
            # state <- decay^k state + sum_j decay^(k-1-j) δ_j  (oldest j = 0).
            powers = self._decay[None, :] ** np.arange(len(part) - 1, -1, -1.0)[:, None]
            powers[powers < 1e-300] = 0.0  # keep subnormals out of the BLAS call
            self._state *= self._decay ** len(part)
            self._state += np.tensordot(part, powers, axes=(0, 0))
        self._n += len(block)

    def _reset(self) -> None:
        super()._reset()
        self._state.fill(0.0)
        self._warn_after = self._horizon_steps


# ------------------------------------------------------------- zero-initial-state family


class _ZeroStateScheme(Caputo):
    r"""Methods that approximate a Riemann–Liouville-type operator from rest.

    With ``subtract_initial`` (default) they act on
    :math:`z = x - x(0)` (0 < α < 1) or :math:`z = x - x(0) - t\,x'(0)` (1 < α < 2,
    :math:`x'(0) \approx (x_1 - x_0)/\Delta t`), whose Riemann–Liouville derivative
    equals the Caputo derivative of x. Without it they act on x itself.
    """

    def __init__(
        self,
        alpha: float,
        dt: float,
        method: str | None = None,
        *,
        channels: int | tuple = 2,
        subtract_initial: bool = True,
    ) -> None:
        super().__init__(alpha, dt, method, channels=channels)
        self.subtract_initial = _flag("subtract_initial", subtract_initial)
        self._x0 = np.zeros(self.shape)
        self._slope = np.zeros(self.shape)  # x_1 - x_0, only for alpha > 1

    def _detrend(self, x: np.ndarray, out: np.ndarray) -> None:
        """Write z_n into ``out``."""
        if not self.subtract_initial:
            np.copyto(out, x)
            return
        if self._n == 0:
            np.copyto(self._x0, x)
        elif self._n == 1 and self._m == 2:
            np.subtract(x, self._x0, out=self._slope)
        np.subtract(x, self._x0, out=out)
        if self._m == 2:
            out -= self._n * self._slope

    def _detrended(self, block: np.ndarray) -> np.ndarray:
        """z for every row of ``block`` (vectorised `_detrend`, needs n >= 2)."""
        if not self.subtract_initial:
            return block
        z = block - self._x0
        if self._m == 2:
            steps = np.arange(self._n, self._n + len(block), dtype=float)
            z -= steps.reshape((-1,) + (1,) * len(self.shape)) * self._slope
        return z

    def _reset(self) -> None:
        self._x0.fill(0.0)
        self._slope.fill(0.0)


def _gl_weights(alpha: float, n: int) -> np.ndarray:
    """Grünwald–Letnikov weights :math:`g_k = (-1)^k \\binom{\\alpha}{k}`, k < n."""
    g = np.ones(n)
    g[1:] = np.cumprod(1.0 - (alpha + 1.0) / np.arange(1, n))
    return g


class _Window:
    """The last ``len(weights)`` rows, newest first, in a doubled ring buffer.

    Each row is written twice (at p and p + W) so the window is always contiguous and
    ``dot()`` is one BLAS call. Rows before the first push are zero.
    """

    def __init__(self, width: int, weights: np.ndarray) -> None:
        self._w = weights
        self._buf = np.zeros((2 * len(weights), width))
        self._pos = 0

    def push(self, row: np.ndarray) -> None:
        size = len(self._w)
        self._pos = (self._pos - 1) % size
        self._buf[self._pos] = row
        self._buf[self._pos + size] = row

    def extend(self, rows: np.ndarray) -> None:
        for row in rows[-len(self._w) :]:
            self.push(row)

    def dot(self) -> np.ndarray:
        return self._w @ self._buf[self._pos : self._pos + len(self._w)]

    def clear(self) -> None:
        self._buf.fill(0.0)
        self._pos = 0


class GrunwaldLetnikov(_ZeroStateScheme):
    r"""Grünwald–Letnikov sum with full memory.

    .. math::

        D^\alpha z(t_n) \approx \Delta t^{-\alpha} \sum_{k=0}^{n} g_k\, z_{n-k},
        \qquad g_k = (-1)^k \binom{\alpha}{k},

    first-order accurate, O(Δt). It approximates the **Riemann–Liouville**
    derivative, which for x(0) ≠ 0 adds :math:`x(0)\,t^{-\alpha}/\Gamma(1-\alpha)`
    (infinite at t = 0: a torque spike) to the Caputo value, and for 1 < α < 2 also
    :math:`x'(0)\,t^{1-\alpha}/\Gamma(2-\alpha)`. With ``subtract_initial=True``
    (default) it is applied to z = x − x(0) [− t x'(0)], which makes it a
    Caputo approximation (x'(0) from the first difference costs an extra
    :math:`O(\Delta t\, t^{1-\alpha})` for α > 1).

    Cost per step O(n) (one ``dot``), memory O(n).

    Parameters
    ----------
    subtract_initial : bool
        Subtract the initial Taylor polynomial (default True); False gives the
        Riemann–Liouville/GL value of x itself.
    """

    name = "gl"
    full_memory = True

    def __init__(
        self,
        alpha: float,
        dt: float,
        method: str | None = None,
        *,
        channels: int | tuple = 2,
        subtract_initial: bool = True,
    ) -> None:
        super().__init__(alpha, dt, method, channels=channels, subtract_initial=subtract_initial)
        self._z = np.zeros(self.shape)
        self._flat_z = self._z.reshape(-1)
        self._store = self._make_store()

    def _weights(self, n: int) -> np.ndarray:
        return self.dt ** (-self.alpha) * _gl_weights(self.alpha, n)

    def _make_store(self) -> _History | _Window:
        return _History(self._size, self._weights)

    def _step(self, x: np.ndarray) -> np.ndarray:
        self._detrend(x, self._z)
        self._store.push(self._flat_z)
        return self._store.dot().reshape(self.shape)

    def _advance(self, block: np.ndarray) -> None:
        self._store.extend(self._detrended(block).reshape(len(block), -1))
        self._n += len(block)

    def _reset(self) -> None:
        super()._reset()
        self._store.clear()


class ShortMemoryGL(GrunwaldLetnikov):
    r"""Grünwald–Letnikov sum over the last ``memory`` steps only.

    .. math::

        D^\alpha z(t_n) \approx \Delta t^{-\alpha}
            \sum_{k=0}^{\min(n, N)} g_k\, z_{n-k},\qquad N = \text{memory}.

    Cost and memory O(N). Identical to ``gl`` for n ≤ N; afterwards, for
    0 < α < 1 and :math:`|z| \le M`, the truncation adds at most
    :math:`M L^{-\alpha}/\Gamma(1-\alpha)` with :math:`L = N\Delta t` in seconds
    (short-memory principle): large unless L is long, so impractical for accuracy.
    Also Riemann–Liouville, see `GrunwaldLetnikov`.

    Parameters
    ----------
    subtract_initial : bool
        As for `GrunwaldLetnikov`.
    memory : int
        Window length N in steps (default 1000).
    """

    name = "gl_short"
    full_memory = False

    def __init__(
        self,
        alpha: float,
        dt: float,
        method: str | None = None,
        *,
        channels: int | tuple = 2,
        subtract_initial: bool = True,
        memory: int = 1000,
    ) -> None:
        self.memory = _count("memory", memory)
        super().__init__(alpha, dt, method, channels=channels, subtract_initial=subtract_initial)

    def _make_store(self) -> _Window:
        return _Window(self._size, self._weights(self.memory + 1))


def _oustaloup_sections(beta: float, band: tuple[float, float], order: int):
    """Zeros, poles (rad/s) and gain of Oustaloup's approximation of s^beta."""
    w_b, w_h = band
    k = np.arange(-order, order + 1)
    ratio, count = w_h / w_b, 2 * order + 1
    zeros = w_b * ratio ** ((k + order + (1.0 - beta) / 2.0) / count)
    poles = w_b * ratio ** ((k + order + (1.0 + beta) / 2.0) / count)
    return zeros, poles, w_h**beta


class Oustaloup(_ZeroStateScheme):
    r"""Oustaloup's recursive approximation of :math:`s^\beta`, as a digital filter.

    .. math::

        s^\beta \approx \omega_h^\beta \prod_{k=-N}^{N} \frac{s + \omega'_k}{s + \omega_k},
        \quad
        \omega'_k = \omega_b \left(\frac{\omega_h}{\omega_b}\right)^{\frac{k+N+(1-\beta)/2}{2N+1}},
        \ \omega_k = \omega_b \left(\frac{\omega_h}{\omega_b}\right)^{\frac{k+N+(1+\beta)/2}{2N+1}}

    (FOMCON's ``oustapp``), built as a cascade of 2N + 1 first-order sections, each
    discretised with Tustin, :math:`s = \frac{2}{\Delta t}\frac{1 - z^{-1}}{1 + z^{-1}}`
    (never multiplied out into one ill-conditioned high-order polynomial). The
    cascade runs as one (2N+2)² state-space matrix product per step, state from
    zero, and is applied to z = x − x(0) by default (see `GrunwaldLetnikov` for what
    happens without). For 1 < α < 2 it is :math:`s^{\alpha-1}` applied to the
    backward difference :math:`(z_n - z_{n-1})/\Delta t` (with :math:`z_{-1} = 0`),
    i.e. :math:`s \cdot s^{\alpha-1}` with the integer part discretised causally.

    It matches :math:`(j\omega)^\beta` only inside the band: for N = 5 over the
    default 6 decades, within 0.007 dB / 0.25° on the inner 2 decades, 0.024 dB /
    2.8° (α < 1) on the inner 4, 1.4 dB / 24° at the edges. Outside, its gain levels
    off (:math:`\omega_b^\beta` at DC), so long memory (t ≳ 1/ω_b) and the first
    milliseconds (t ≲ 1/ω_h) are not those of the Caputo derivative. Cost O(N²) per
    step, memory 2N + 1 states per channel.

    Parameters
    ----------
    subtract_initial : bool
        Apply to x − x(0) (− t x'(0) for α > 1), default True.
    band : (float, float)
        :math:`(\omega_b, \omega_h)` in rad/s, default (1e-3, 1e3) (FOMCON's);
        :math:`\omega_h` must not exceed the Nyquist frequency π/Δt.
    order : int
        N >= 1 (default 5): 2N + 1 zero/pole pairs.
    """

    name = "oustaloup"

    def __init__(
        self,
        alpha: float,
        dt: float,
        method: str | None = None,
        *,
        channels: int | tuple = 2,
        subtract_initial: bool = True,
        band: tuple[float, float] = (1e-3, 1e3),
        order: int = 5,
    ) -> None:
        super().__init__(alpha, dt, method, channels=channels, subtract_initial=subtract_initial)
        if not (isinstance(band, tuple | list) and len(band) == 2):
            raise ValueError(f"band must be a pair (w_b, w_h) in rad/s, got {band!r}")
        w_b, w_h = _positive("band[0] (w_b)", band[0]), _positive("band[1] (w_h)", band[1])
        if w_b >= w_h:
            raise ValueError(f"band must have w_b < w_h, got {band!r}")
        nyquist = math.pi / self.dt
        if w_h > nyquist:
            raise ValueError(
                f"band upper edge w_h = {w_h:g} rad/s is above the Nyquist frequency "
                f"pi/dt = {nyquist:g} rad/s; lower w_h or dt"
            )
        self.band, self.order = (w_b, w_h), _count("order", order)
        zeros, poles, gain = _oustaloup_sections(self._beta, self.band, self.order)
        c = 2.0 / self.dt
        # Tustin per section: (s + z)/(s + p) -> (b0 + b1 q)/(1 + a1 q), q = 1/z.
        self._b0 = (c + zeros) / (c + poles)
        self._b1 = (zeros - c) / (c + poles)
        self._a1 = (poles - c) / (c + poles)
        self._gain = gain
        self._matrix = self._cascade_matrix()
        if self._m == 2:
            self._matrix[:, -1] /= self.dt  # the input is a first difference
            self._z_last = np.zeros(self.shape)
            self._z = np.zeros(self.shape)
        size = len(self._matrix)
        self._buffers = [np.zeros((size, self._size)) for _ in range(2)]
        self._inputs = [b[-1].reshape(self.shape) for b in self._buffers]

    def _cascade_matrix(self) -> np.ndarray:
        """[[A, B], [C, D]] of the cascade in transposed direct form II.

        Section i: y = b0 u + s_i, s_i' = (b1 - a1 b0) u - a1 s_i. Signals are rows
        over the basis (s_1, ..., s_K, u).
        """
        sections = len(self._b0)
        matrix = np.zeros((sections + 1, sections + 1))
        signal = np.zeros(sections + 1)
        signal[-1] = 1.0
        for i, (b0, b1, a1) in enumerate(zip(self._b0, self._b1, self._a1, strict=True)):
            matrix[i] = (b1 - a1 * b0) * signal
            matrix[i, i] -= a1
            signal = b0 * signal
            signal[i] += 1.0
        matrix[-1] = self._gain * signal
        return matrix

    def frequency_response(self, omega: Any) -> np.ndarray:
        """The digital filter's response at ``omega`` rad/s (compare :math:`(j\\omega)^\\alpha`)."""
        q = np.exp(-1j * np.asarray(omega, dtype=float) * self.dt)
        response = np.full(q.shape, self._gain, dtype=complex)
        for b0, b1, a1 in zip(self._b0, self._b1, self._a1, strict=True):
            response *= (b0 + b1 * q) / (1.0 + a1 * q)
        if self._m == 2:
            response *= (1.0 - q) / self.dt
        return response

    def _step(self, x: np.ndarray) -> np.ndarray:
        current, following = self._buffers
        if self._m == 1:
            self._detrend(x, self._inputs[0])
        else:
            self._detrend(x, self._z)
            np.subtract(self._z, self._z_last, out=self._inputs[0])
            np.copyto(self._z_last, self._z)
        if self._n % _FLUSH_EVERY == 0:
            _flush_subnormals(current)
        np.dot(self._matrix, current, out=following)
        self._buffers.reverse()
        self._inputs.reverse()
        return following[-1].reshape(self.shape).copy()  # the buffer is reused next step

    def _reset(self) -> None:
        super()._reset()
        for b in self._buffers:
            b.fill(0.0)
        if self._m == 2:
            self._z_last.fill(0.0)


def caputo_reference(derivative: Callable[[float], float], alpha: float, t: Any) -> np.ndarray:
    r"""Caputo derivative of a function by adaptive quadrature (a test oracle).

    .. math::

        D^\alpha f(t) = \frac{1}{\Gamma(m-\alpha)}
            \int_0^t f^{(m)}(\tau)\,(t-\tau)^{m-1-\alpha}\, d\tau

    evaluated with QUADPACK's algebraic-weight rule (``scipy.integrate.quad`` with
    ``weight='alg'``), which integrates the weak singularity exactly.

    Parameters
    ----------
    derivative : callable
        :math:`f^{(m)}`, the m-th derivative of f, m = ⌈α⌉ (f' for 0 < α < 1,
        f'' for 1 < α < 2).
    alpha : float
        Order in (0, 1) or (1, 2).
    t : float or array_like
        Times ≥ 0.

    Returns
    -------
    ndarray
        :math:`D^\alpha f(t)`, same shape as ``t`` (0 at t = 0).
    """
    alpha = _order(alpha)
    m = math.ceil(alpha)
    times = np.asarray(t, dtype=float)
    if np.any(times < 0) or not np.isfinite(times).all():
        raise ValueError("t must be finite and >= 0")
    values = [
        integrate.quad(
            derivative,
            0.0,
            ti,
            weight="alg",
            wvar=(0.0, m - 1.0 - alpha),
            epsabs=1e-13,
            epsrel=1e-11,
            limit=500,
        )[0]
        if ti > 0
        else 0.0
        for ti in times.ravel()
    ]
    return np.reshape(values, times.shape) / math.gamma(m - alpha)
