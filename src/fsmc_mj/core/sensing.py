"""The sensing layer: what the controller measures of the arm's true state.

Each control period, `Sensors.read` turns the true joint angles and rates q, q̇ of one
run into the measured :math:`\\hat q, \\hat{\\dot q}` that the controller and the
environment's observation read (`fsmc_mj.core.period.Lockstep.measure`). Without sensor
faults the reading is exact, :math:`\\hat q = q`, :math:`\\hat{\\dot q} = \\dot q`.

A sensor fault (a ``faults:`` entry with ``sensor: position`` or ``velocity``) corrupts
one joint's channel x (its angle or its rate) while it is active: the same window,
``when`` condition and ``latch`` as an actuator fault (`fsmc_mj.core.faults`). Several
entries on one channel apply in the order of the list, each to the reading the previous
ones left:

.. math::

    \\text{bias: } \\hat x = x + b \\qquad \\text{scale: } \\hat x = s\\,x \\qquad
    \\text{noise: } \\hat x = x + \\sigma\\,n_k \\\\
    \\text{drift: } \\hat x = x + \\mathrm{clip}(r\\,(t - t_s), -c, c) \\qquad
    \\text{stuck: } \\hat x_k = \\hat x_{k_{on} - 1} \\\\
    \\text{dropout: } \\hat x_k = \\hat x_{k-1} \\text{ if } u_k < p \\qquad
    \\text{quantization: } \\hat x = \\Delta\\,\\mathrm{round}(x / \\Delta),\\
    \\Delta = 2\\pi / N \\\\
    \\text{delay: } \\hat x(t) = x(t - d) \\qquad
    \\text{spikes: } \\hat x = x + m \\text{ if } u_k < p/2,\\ x - m \\text{ if }
    p/2 \\le u_k < p

with :math:`n_k \\sim \\mathcal N(0, 1)` and :math:`u_k \\sim \\mathcal U[0, 1)` drawn
once per period while active, :math:`k_{on}` the period of onset (at t = 0, the first
reading itself; the same for the previous reading of a dropout), round to the nearest
count (ties to even), and the delayed reading the latest taken at or before t − d (the
first one before that). An ``intermittent`` entry applies the sensor fault it wraps during
the on-phases of its schedule, as it does an actuator fault.

Without a rate sensor (``sensing.velocity: difference`` or ``filtered``,
`VelocityEstimate`), :math:`\\hat{\\dot q}` is estimated from the measured angles, after
their faults: the position faults act through the estimate, and velocity faults are
refused by the scenario.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from fsmc_mj.core import scenario as sc
from fsmc_mj.core.faults import DelayLine, Hook, Intermittent, drift, state_of

#: Separates a sensor fault's noise stream from the actuator faults' and the
#: disturbance's (same seed, same entry index).
_STREAM = 0x5E45

#: Row of each channel in a reading: (q̂, q̂̇).
_ROW = {"position": 0, "velocity": 1}


class _Reading(Hook):
    """The effect of one sensor fault on its channel's reading."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        """The reading of the period starting at ``t`` (the fault is active), from ``x``,
        what the true value and the entries before this one give.

        ``onset``: the fault was inactive in the previous period; ``last``: the
        channel's reading in the previous period (at t = 0, ``x``).
        """
        raise NotImplementedError


class _Bias(_Reading):
    """:math:`\\hat x = x + b`."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        return x + self.cfg.value


class _Scale(_Reading):
    """:math:`\\hat x = s\\,x`."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        return self.cfg.value * x


class _Random(_Reading):
    """A reading drawn from the entry's own random stream."""

    def __init__(self, cfg: sc.SensorFault, joints: int,
                 seed: np.random.SeedSequence) -> None:
        super().__init__(cfg, joints)
        self.rng = np.random.default_rng(seed)


class _Noise(_Random):
    """:math:`\\hat x = x + \\sigma\\,n_k`."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        return x + self.cfg.std * self.rng.standard_normal()


class _Dropout(_Random):
    """:math:`\\hat x_k = \\hat x_{k-1}` when sample k is lost (:math:`u_k < p`), else x."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        p = self.cfg.probability
        return last if p == 1.0 or self.rng.random() < p else x


class _Spikes(_Random):
    """:math:`\\hat x = x + m` when :math:`u_k < p/2`, :math:`x - m` when
    :math:`p/2 \\le u_k < p`, else x."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        u, p, m = self.rng.random(), self.cfg.probability, self.cfg.magnitude
        return x + m if u < p / 2 else x - m if u < p else x


class _Quantization(_Reading):
    """:math:`\\hat x = \\Delta\\,\\mathrm{round}(x / \\Delta)`,
    :math:`\\Delta = 2\\pi / N`."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        step = 2.0 * math.pi / self.cfg.counts
        return step * round(x / step)


class _Delay(DelayLine, _Reading):
    """:math:`\\hat x(t) = x(t - d)`: the latest reading taken at or before t − d (the first
    one before the run lasted d)."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        return self.delayed(t, self.history[0][1])


class _Drift(_Reading):
    """:math:`\\hat x = x + \\mathrm{clip}(r\\,(t - t_s), -c, c)`."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        return x + drift(self.cfg, t)


class _Stuck(_Reading):
    """:math:`\\hat x_k = \\hat x_{k_{on} - 1}`."""

    frozen = 0.0

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        if onset:
            self.frozen = last
        return self.frozen


class _Intermittent(Intermittent, _Reading):
    """The wrapped reading during the schedule's on-phases, x otherwise (an onset at each
    on-phase: a wrapped ``stuck`` freezes anew)."""

    def read(self, x: float, t: float, onset: bool, last: float) -> float:
        return self.inner.read(x, t, onset, last)


_KINDS: dict[type, type[_Reading]] = {
    sc.BiasSensorFault: _Bias, sc.ScaleSensorFault: _Scale, sc.NoiseSensorFault: _Noise,
    sc.DriftSensorFault: _Drift, sc.StuckSensorFault: _Stuck,
    sc.DropoutSensorFault: _Dropout, sc.QuantizationSensorFault: _Quantization,
    sc.DelaySensorFault: _Delay, sc.SpikesSensorFault: _Spikes,
}


def _reading(cfg: sc.SensorFault, joints: int, seed: np.random.SeedSequence) -> _Reading:
    """The hook of one sensor entry; ``seed`` seeds its random stream, if it has one."""
    if isinstance(cfg, sc.IntermittentSensorFault):
        return _Intermittent(cfg, joints, _reading(cfg.fault, joints, seed))
    kind = _KINDS[type(cfg)]
    return kind(cfg, joints, seed) if issubclass(kind, _Random) else kind(cfg, joints)


class VelocityEstimate:
    """The joint rates of a run without a rate sensor, from its measured angles.

    ``difference``: the backward difference over the control period T,

    .. math:: d_k = (\\hat q_k - \\hat q_{k-1}) / T;

    ``filtered``: d through a first-order low-pass of cutoff :math:`f_c`, its pole
    :math:`-2\\pi f_c` mapped exactly, :math:`z = e^{-2\\pi f_c T}` (unit gain at rest,
    no added period of lag):

    .. math:: \\hat{\\dot q}_k = a\\,\\hat{\\dot q}_{k-1} + (1 - a)\\,d_k, \\qquad
        a = e^{-2\\pi f_c T}.

    At the first sample (t = 0) there is no earlier angle: the estimate is the arm's true
    rate :math:`\\dot q_0` (an estimator started from the known initial state), and the
    filter starts there.

    Parameters
    ----------
    sensing : Sensing
        The scenario's ``sensing:`` (``velocity`` difference or filtered).
    period : float
        The control period T, s.
    """

    def __init__(self, sensing: sc.Sensing, period: float) -> None:
        self.period = period
        #: The filter's pole a; None for the bare difference.
        self.pole = (None if sensing.velocity == "difference"
                     else math.exp(-2.0 * math.pi * sensing.cutoff * period))
        self._q: np.ndarray | None = None
        self._rate: np.ndarray | None = None

    def __call__(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """The estimate (n,) of this period from the measured angles ``q``; ``qdot``,
        the true rates, is read at the first call only."""
        if self._q is None:
            rate = qdot.copy()
        else:
            rate = (q - self._q) / self.period
            if self.pole is not None:
                rate = self.pole * self._rate + (1.0 - self.pole) * rate
        self._q, self._rate = q.copy(), rate
        return rate


class Sensors:
    """The measurement of one run: its true state through its active sensor faults.

    Parameters
    ----------
    faults : sequence of fault configs
        The scenario's ``faults:`` list; its sensor entries act here, the others in
        `fsmc_mj.core.faults.ActuatorFaults`.
    joints : int
        The plant's joint count.
    seed : int
        The scenario's seed; the noise of entry ``i`` is drawn from
        ``default_rng(SeedSequence([seed, i, _STREAM]))``: a stream of its own, apart
        from every other entry's, the actuator noise and the disturbance.
    sensing : Sensing, optional
        The scenario's ``sensing:``: with ``velocity`` other than ``sensor`` the rates are
        a `VelocityEstimate` of the measured angles (default: a rate sensor).
    period : float
        The control period, s (what a `VelocityEstimate` differences over).
    """

    def __init__(self, faults: Sequence[sc.FaultConfig], joints: int, seed: int = 0,
                 sensing: sc.Sensing | None = None, period: float = 1.0) -> None:
        entries = [(i, f) for i, f in enumerate(faults) if isinstance(f, sc.SensorFault)]
        #: The ``faults:`` entries (their indices) that act here, in list order.
        self.columns = np.array([i for i, _ in entries], dtype=int)
        self._hooks = [
            (_ROW[f.sensor], f.joint_index,
             _reading(f, joints, np.random.SeedSequence([seed, i, _STREAM])))
            for i, f in entries]
        self._estimate = (None if sensing is None or sensing.velocity == "sensor"
                          else VelocityEstimate(sensing, period))
        self._needs_state = any(f.when is not None for _, f in entries)
        self._on = [False] * len(entries)
        #: Which of `columns` act in the period of the last `read`.
        self.active = np.zeros(len(entries), dtype=bool)
        self._last: np.ndarray | None = None

    def read(self, t: float, q: np.ndarray, qdot: np.ndarray, e: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """The measured (q̂, q̂̇), each (n,), of the period starting at ``t``.

        Parameters
        ----------
        t : float
            Start of the control period, s (one call per period, t increasing).
        q, qdot : ndarray, shape (n,)
            The true state.
        e : ndarray, shape (n,)
            The true tracking error q_d − q, which a ``when`` condition may read.
        """
        reading = np.stack([q, qdot])
        # A sensor fault's condition may not read tau, qm, qdotm (they come later).
        later = np.full(len(q), np.nan)
        state = state_of(t, q, qdot, e, later, later, later) if self._needs_state else {}
        for i, (row, joint, hook) in enumerate(self._hooks):
            x = reading[row, joint]
            hook.record(t, x)  # a delay keeps every period's reading, active or not
            on = hook.active(t, state)
            if on:
                last = x if self._last is None else self._last[row, joint]
                reading[row, joint] = hook.read(x, t, not self._on[i], last)
            self._on[i] = on
        if self._estimate is not None:
            reading[1] = self._estimate(reading[0], qdot)
        self.active = np.array(self._on, dtype=bool)
        self._last = reading
        return reading[0], reading[1]
