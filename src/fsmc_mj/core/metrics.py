"""Numbers from a `RunResult` (never from a recorder). Defined in docs/metrics.md.

Per joint, keyed by the plant's joint names (`Scenario.joint_names`, e.g.
``metrics["joint1"]``):

- ``max_abs_error``: max |e| over the run.
- ``max_steady_error``: max |e| for t ≥ the steady-state start (Table 1's quantity).
- ``rmse``, ``iae``: root-mean-square and integral of |e| over the run (rectangle
  rule on the control-period samples).
- ``itae``: ∫ (t − t_f)|e| dt from the fault onset t_f (the earliest fault start; 0
  without faults).
- ``band_entry_time``, ``settling_time`` (step references only): time after the
  step at which |e| first enters, and last leaves, the band
  ``band · |final − initial|`` (Table 2's quantity is one of these: the paper's
  wording is ambiguous). ``nan`` for non-step references or a zero step;
  ``inf`` when the error never enters / never stays in the band.
- ``tv_per_s``: total variation of the commanded torque per second of run, N·m/s.
- ``hf_power_share``: share of the commanded torque's power (mean removed, over the
  steady-state window) above ``chatter_cutoff`` Hz. Both are chattering measures.
- ``control_energy``: ∫ τ_cmd² dt, N²·m²·s.
- ``peak_torque``: max |τ_cmd|, N·m.
- ``time_at_limit``: seconds the true q spends at or beyond the joint's range
  limits (q ≤ lower or q ≥ upper: where MuJoCo's joint-limit constraint, margin 0,
  pushes back), T per such sample; 0 for an unlimited joint.
- ``measured_max_abs_error``, ``measured_max_steady_error``, ``measured_rmse``: only
  in the metrics of a scenario with a sensor fault, the same definitions on the
  measured error ê = q_d − q̂ (the controller's view; every other metric is on the true
  error e = q_d − q).

For the run (``metrics["run"]``):

- ``lyapunov_violation_share``: share of the samples with max |s_j| above
  ``boundary_layer`` at which V = ½ sᵀs grows (V̇ > 0 by a forward difference):
  0 when the reaching condition holds everywhere outside the layer.
- ``complete``: False when the run diverged or was interrupted (the metrics then
  cover only its first ``samples`` samples).

For a scenario with ``diagnosis:`` (``metrics["diagnosis"]``, `Scores`; docs/metrics.md
and docs/diagnosis.md "Scores"): per actuator fault entry i, ``fault{i}`` with
``onset``, ``detected``, ``delay``, ``isolated`` (a joint number), ``observable``,
``missed``, ``rho_error`` and ``offset_error``; for the run, ``false_alarms`` and
``false_alarms_per_s``.

Every metric is computed online by an `Accumulator` fed the run's samples block by
block; `compute` is that accumulator fed a whole run.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.signal import lfilter

from fsmc_mj.core import scenario as sc
from fsmc_mj.core.diagnosed import make_detector, residual_rate
from fsmc_mj.core.diagnosis import Threshold
from fsmc_mj.core.dynamics import nominal_model
from fsmc_mj.core.faults import TIME_EPS, is_mechanical
from fsmc_mj.core.result import RunResult

#: Samples per internal block. The accumulator cuts the samples it is fed into blocks
#: of this size counted from the run's first sample, sums within a block with NumPy
#: (pairwise) and across blocks with a compensated sum, so its numbers do not depend
#: on how the caller cuts the run.
BLOCK = 4096


def hf_power_share(x: np.ndarray, dt: float, cutoff: float) -> float:
    """Share of the power of ``x`` (mean removed) at frequencies above ``cutoff`` Hz."""
    if len(x) < 4:
        return math.nan
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    freq = np.fft.rfftfreq(len(x), dt)
    total = power[1:].sum()
    if not math.isfinite(total):  # an overflowing or non-finite torque has no share
        return math.nan
    return float(power[freq > cutoff].sum() / total) if total > 0 else 0.0


#: The metrics' sections that are not a joint's.
SECTIONS = ("run", "diagnosis")


def joints_of(metrics: Mapping[str, Any]) -> list[str]:
    """The joints a metrics dict (`compute`) measures, in the plant's order: every key
    but `SECTIONS`."""
    return [key for key in metrics if key not in SECTIONS]


def flatten_metrics(tree: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested metrics as ``{"joint1.rmse": json}``: the columns of a sweep table and the
    metadata of a log (JSON text keeps every float digit, and nan and inf)."""
    flat: dict[str, str] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            flat.update(flatten_metrics(value, f"{prefix}{key}."))
        else:
            # tolist() turns NumPy scalars and arrays into plain JSON types.
            flat[f"{prefix}{key}"] = json.dumps(value, default=lambda v: v.tolist())
    return flat


def format_value(value: Any) -> str:
    """A metric as the CLI and the viewer print it: a float to 4 significant digits
    (``inf``, ``-inf`` as such), ``—`` for NaN or a missing value, ``yes``/``no``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


class _Sum:
    """A running sum per joint, compensated across blocks (Neumaier's variant of
    Kahan summation): its error does not grow with the number of blocks."""

    def __init__(self, n: int) -> None:
        self.total = np.zeros(n)
        self.compensation = np.zeros(n)

    def add(self, x: np.ndarray) -> None:
        total = self.total + x
        self.compensation = self.compensation + np.where(
            np.abs(self.total) >= np.abs(x), (self.total - total) + x, (x - total) + self.total)
        self.total = total

    def value(self) -> np.ndarray:
        # Once a sum overflows (or meets a NaN) its compensation is NaN: the sum is the
        # answer, inf or nan.
        return np.where(np.isfinite(self.total), self.total + self.compensation, self.total)


class _Totals:
    """What the metrics keep of the samples folded so far: counts, maxima, sums, the
    band's entry and last exit, the last sample (for the differences).

    Arrays are per joint, shape (n,). Times of the band are ``nan`` until known.
    """

    def __init__(self, n: int) -> None:
        self.samples = 0
        self.steady_samples = 0
        self.max_abs_error = np.full(n, -np.inf)
        self.max_steady_error = np.full(n, -np.inf)
        # The same three on the measured error (kept, and reported, with sensor faults).
        self.measured_max_abs_error = np.full(n, -np.inf)
        self.measured_max_steady_error = np.full(n, -np.inf)
        self.measured_squared_error = _Sum(n)
        self.peak_torque = np.full(n, -np.inf)
        self.at_limit = np.zeros(n, dtype=np.int64)
        self.squared_error, self.abs_error, self.itae = _Sum(n), _Sum(n), _Sum(n)
        self.variation, self.energy = _Sum(n), _Sum(n)
        self.last_torque: np.ndarray | None = None
        # Band: any sample after the step; first time inside; first time inside after
        # the last sample outside (nan while the last sample is outside); any outside.
        self.after_step = False
        self.entry = np.full(n, np.nan)
        self.settled_from = np.full(n, np.nan)
        self.left_band = np.zeros(n, dtype=bool)
        # Lyapunov monitor: V and "outside the layer" of the last sample, and counts of
        # the samples outside the layer that have a successor, and of those where V grew.
        self.last_v: float | None = None
        self.last_outside = False
        self.outside = 0
        self.violations = 0
        #: The diagnosis scores of a ``diagnosis:`` run (`Scores`), else None.
        self.diagnosis: Scores | None = None

#: Time constants of the residual's filter after t = 0 (the observer's start-up) and
#: after each fault's end (its decay) in which a rising alarm is no false alarm:
#: five leave e⁻⁵ < 1 % of a step.
QUIET_TIME_CONSTANTS = 5.0


def _real(x: float) -> float:
    """``x`` as a float, ``math.nan`` itself for a NaN (metrics compare equal with ``==``,
    as `compute` gives them elsewhere)."""
    return math.nan if math.isnan(x) else float(x)


#: The signals of a diagnosis run `Scores` reads, and the other per-joint arrays.
_SIGNALS = ("alarm", "rho_hat", "offset_hat")
_SCORED = (*_SIGNALS, "tau_applied", "fault_gain", "fault_offset")


class Scores:
    """The diagnosis scores of one run, folded block by block (a ``diagnosis:`` run's
    ``alarm``, ``rho_hat`` and ``offset_hat`` signals against the injected truth).

    For actuator fault entry i on joint j, with onset :math:`t_i` its first active
    sample and the detection window :math:`[t_i, t_i + W)` (``diagnosis.window``):

    - ``detected``, ``delay``: the first sample of the window at which joint j's alarm
      is on (its rising edge, unless it was on at the onset), and its time after
      :math:`t_i`;
    - ``isolated``: the joint of the first alarm in the window on joint j or on a joint
      no other actuator fault acts on at that sample (an alarm another active fault
      explains does not count against this one), as its number 1..n in the plant's
      order (NaN if none: every score is a number, for sweep tables);
    - ``observable``: the detector, applied to the true unexplained torque
      :math:`d = T_a - u` (``tau_applied − tau_cmd``) through the residual's filter,

      .. math::

          \\bar d_{k+1} = \\bar d_k + K T\\,(d_k - \\bar d_k), \\qquad \\bar d_0 = 0,

      (K from `fsmc_mj.core.diagnosed.residual_rate`), alarms on joint j in the window:
      a fault that is not observable is not ``missed`` (``missed``: observable and not
      detected). A mechanical fault (``lock``, ``friction``, also wrapped in
      ``intermittent``) acts through constraint and passive forces that the record's
      torques do not hold: it counts as observable;
    - ``rho_error``, ``offset_error``: the mean of :math:`|\\hat\\rho - g|` and
      :math:`|\\hat T_{off} - b|` over the samples where the fault is active, at least
      ``diagnosis.settle`` after :math:`t_i`, and the estimate identifiable, with g, b the
      gain and bias the fault layer wrote (``fault_gain``, ``fault_offset``: ρ and
      T_off for the paper's kinds); NaN without such samples.

    False alarms: rising edges (alarm on, off at the sample before; per joint) at
    samples where no fault entry (actuator or sensor) is active, at least
    `QUIET_TIME_CONSTANTS` / min K after t = 0 and after the end of the last active
    window; ``false_alarms_per_s`` divides their count by the time of those samples
    (NaN when there is none).

    Parameters
    ----------
    scenario : Scenario
        A scenario with ``diagnosis:``.
    """

    def __init__(self, scenario: sc.Scenario) -> None:
        cfg = scenario.diagnosis
        if cfg is None:
            raise ValueError("the scenario has no diagnosis: section")
        n = len(scenario.joint_names)
        self.dt = scenario.period
        model = None if cfg.observer == "momentum" else nominal_model(
            scenario.controller.model, scenario.nominal_mjcf)
        rate = residual_rate(cfg.observer, np.asarray(cfg.gain), model)
        self.rate = rate * self.dt
        self.detector = make_detector(cfg, (n,), self.dt)
        self.window, self.settle = cfg.window, cfg.settle
        self.quiet = QUIET_TIME_CONSTANTS / float(rate.min())
        #: (column in ``fault_active``, joint index) of each actuator fault entry.
        self.entries = [(i, f.joint_index) for i, f in enumerate(scenario.faults)
                        if not isinstance(f, sc.SensorFault)]
        size = len(self.entries)
        mechanical = [is_mechanical(scenario.faults[i]) for i, _ in self.entries]
        self.truth = np.zeros(n)  # d̄_k
        self.command = np.zeros(n)  # ū_k
        self.last_alarm = np.zeros(n, dtype=bool)
        self.last_active = False
        self.last_end = -np.inf
        self.onset = np.full(size, np.nan)
        self.first_own = np.full(size, np.nan)
        self.first_any = np.full(size, np.nan)
        self.isolated = [-1] * size
        self.observable = np.array(mechanical, dtype=bool)
        self.errors = np.zeros((size, 2))
        self.counts = np.zeros(size, dtype=np.int64)
        self.false_alarms = 0
        self.quiet_samples = 0

    def _filtered(self, x: np.ndarray, state: np.ndarray) -> np.ndarray:
        """x (m, n) through the residual's filter: the values before each sample (the
        first is ``state``); ``state`` becomes the value after the last."""
        out = np.empty_like(x)
        for j, a in enumerate(self.rate):
            after, _ = lfilter([a], [1.0, a - 1.0], x[:, j], zi=[(1.0 - a) * state[j]])
            out[0, j], out[1:, j] = state[j], after[:-1]
            state[j] = after[-1]
        return out

    def fold(self, t: np.ndarray, alarm: np.ndarray, rho: np.ndarray, offset: np.ndarray,
             applied: np.ndarray, command: np.ndarray, active: np.ndarray,
             gain: np.ndarray, bias: np.ndarray) -> None:
        """Fold consecutive samples: times (m,), the alarm, estimates, applied and
        commanded torques, fault gain and bias (m, n), the active entries (m, F)."""
        if len(t) == 0:
            return
        truth = self._filtered(applied - command, self.truth)
        filtered_command = self._filtered(command, self.command)
        if isinstance(self.detector, Threshold):  # vectorised; a CUSUM sums sample by sample
            ideal = self.detector(truth, filtered_command)
        else:
            ideal = np.array([self.detector(d, u) for d, u in
                              zip(truth, filtered_command, strict=True)])
        faulted = np.zeros_like(alarm)  # per sample and joint: an actuator fault acts
        for column, j in self.entries:
            faulted[:, j] |= active[:, column]
        for e, (column, j) in enumerate(self.entries):
            on = active[:, column]
            if np.isnan(self.onset[e]) and on.any():
                self.onset[e] = t[np.argmax(on)]
            onset = self.onset[e]
            if np.isnan(onset):
                continue
            inside = (t + TIME_EPS >= onset) & (t + TIME_EPS < onset + self.window)
            own = inside & alarm[:, j]
            if np.isnan(self.first_own[e]) and own.any():
                self.first_own[e] = t[np.argmax(own)]
            explained = faulted.copy()
            explained[:, j] = False
            unexplained = alarm & ~explained
            anyone = inside & unexplained.any(axis=1)
            if np.isnan(self.first_any[e]) and anyone.any():
                k = int(np.argmax(anyone))
                self.first_any[e], self.isolated[e] = t[k], int(np.argmax(unexplained[k]))
            self.observable[e] |= bool((inside & ideal[:, j]).any())
            scored = on & (t + TIME_EPS >= onset + self.settle) & np.isfinite(rho[:, j])
            if scored.any():
                self.errors[e] += (np.abs(rho[scored, j] - gain[scored, j]).sum(),
                                   np.abs(offset[scored, j] - bias[scored, j]).sum())
                self.counts[e] += int(scored.sum())
        rising = alarm & ~np.vstack([self.last_alarm, alarm[:-1]])
        self.last_alarm = alarm[-1].copy()
        any_active = active.any(axis=1)
        before = np.concatenate([[self.last_active], any_active[:-1]])
        ends = np.where(before & ~any_active, t, -np.inf)
        since = np.maximum.accumulate(np.concatenate([[self.last_end], ends]))[1:]
        self.last_end, self.last_active = float(since[-1]), bool(any_active[-1])
        quiet = (~any_active & (t + TIME_EPS >= self.quiet)
                 & (t + TIME_EPS >= since + self.quiet))
        self.false_alarms += int(rising[quiet].sum())
        self.quiet_samples += int(quiet.sum())

    def metrics(self) -> dict[str, Any]:
        """The scores of the samples folded so far."""
        out: dict[str, Any] = {}
        for e, (column, _) in enumerate(self.entries):
            detected = not np.isnan(self.first_own[e])
            errors = (self.errors[e] / self.counts[e] if self.counts[e]
                      else np.full(2, np.nan))
            out[f"fault{column}"] = {
                "onset": _real(self.onset[e]),
                "observable": bool(self.observable[e]),
                "detected": detected,
                "missed": bool(self.observable[e]) and not detected,
                "delay": _real(self.first_own[e] - self.onset[e]),
                "isolated": self.isolated[e] + 1 if self.isolated[e] >= 0 else math.nan,
                "rho_error": _real(errors[0]),
                "offset_error": _real(errors[1]),
            }
        time = self.quiet_samples * self.dt
        out["false_alarms"] = self.false_alarms
        out["false_alarms_per_s"] = self.false_alarms / time if time > 0 else math.nan
        return out


class Accumulator:
    """The metrics of one run, computed online from its consecutive sample blocks.

    Memory does not grow with the run's length except for the commanded torque of the
    steady-state window, which `hf_power_share`'s FFT needs: 8·n bytes per sample of
    that window. Samples are re-cut into blocks of `BLOCK` from the run's start, so the
    numbers are the same bit for bit however the caller cuts the run.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario: its joints and their ranges, control period, steady-state
        start, fault onset, reference and ``metrics:`` settings.

    Feed it with `add`, block after block, and ask `metrics` for the numbers.
    """

    def __init__(self, scenario: sc.Scenario) -> None:
        self.names = scenario.joint_names
        n = len(self.names)
        # An unlimited joint is never at a limit, even at q = ±inf (a diverged run).
        ranges = scenario.joint_ranges
        self.lower = np.array([-np.inf if r is None else r[0] for r in ranges])[:, None]
        self.upper = np.array([np.inf if r is None else r[1] for r in ranges])[:, None]
        self.limited = np.array([r is not None for r in ranges])
        cfg = scenario.metrics
        self.dt = scenario.period
        self.steady_from = scenario.steady_state_from
        self.onset = min((f.start for f in scenario.faults), default=0.0)
        ref = scenario.reference
        self.step: tuple[float, np.ndarray] | None = None
        if isinstance(ref, sc.StepReference):
            size = np.abs(np.subtract(ref.final, ref.initial, dtype=float))
            if size.shape != (n,):
                raise ValueError(f"a step reference of {size.size} joints for {n} joints")
            self.step = (ref.at, size)
        self.band = cfg.band
        self.cutoff = cfg.chatter_cutoff
        self.layer = cfg.boundary_layer
        #: Whether the measured error is reported beside the true one
        #: (`Scenario.measured_apart`; else it is the true error, and the metrics keep
        #: their keys).
        self.measured = scenario.measured_apart
        self._t = np.empty(BLOCK)
        # Per joint rows, so that each joint's sum is NumPy's pairwise sum over a row;
        # ``_em`` is the measured error q_d − q̂.
        self._e, self._tau, self._s, self._q, self._em = (
            np.empty((n, BLOCK)) for _ in range(5))
        self._fill = 0
        self._totals = _Totals(n)
        self._steady: list[np.ndarray] = []
        # A diagnosis run's scores read these too (`Scores.fold`), per sample rows.
        self._scored = scenario.diagnosis is not None
        if self._scored:
            self._totals.diagnosis = Scores(scenario)
            faults = len(scenario.faults)
            self._diag = {name: np.empty((BLOCK, n)) for name in _SCORED}
            self._diag["fault_active"] = np.empty((BLOCK, faults), dtype=bool)

    def add(self, block: RunResult) -> None:
        """Fold the next consecutive samples of the run (any number, 0 included)."""
        if block.joints != len(self.names):
            raise ValueError(f"a block of {block.joints} joints for {len(self.names)} joints")
        start = 0
        while start < len(block):
            k = min(BLOCK - self._fill, len(block) - start)
            rows, cols = slice(start, start + k), slice(self._fill, self._fill + k)
            self._t[cols] = block.t[rows]
            self._e[:, cols] = block.e[rows].T
            self._tau[:, cols] = block.tau_cmd[rows].T
            self._s[:, cols] = block.s[rows].T
            self._q[:, cols] = block.q[rows].T
            if self.measured:
                self._em[:, cols] = (block.q_ref[rows] - block.q_measured[rows]).T
            if self._scored:
                for name, buffer in self._diag.items():
                    source = block.signals.get(name) if name in _SIGNALS else None
                    buffer[cols] = (source if source is not None
                                    else getattr(block, name))[rows]
            self._fill += k
            start += k
            if self._fill == BLOCK:
                self._fold(self._totals, self._steady)
                self._fill = 0

    def metrics(self, status: str = "ok") -> dict[str, Any]:
        """The metrics of the samples added so far (see the module docstring), for a run
        that ended with ``status``; the accumulator is left as it was."""
        totals, steady = copy.deepcopy(self._totals), list(self._steady)
        self._fold(totals, steady)
        with np.errstate(over="ignore", invalid="ignore"):
            return self._metrics(totals, steady, status)

    def _metrics(self, totals: _Totals, steady: list[np.ndarray], status: str
                 ) -> dict[str, Any]:
        n, dt = totals.samples, self.dt
        rms = np.sqrt(totals.squared_error.value() / max(n, 1))
        measured_rms = np.sqrt(totals.measured_squared_error.value() / max(n, 1))
        iae, itae = totals.abs_error.value() * dt, totals.itae.value() * dt
        tv = totals.variation.value() / max(n * dt, dt)
        energy = totals.energy.value() * dt
        at_limit = totals.at_limit * dt
        out: dict[str, Any] = {}
        for j, name in enumerate(self.names):
            entry, settle = self._band_times(totals, j)
            torque = np.concatenate([c[j] for c in steady]) if steady else np.zeros(0)
            out[name] = {
                "max_abs_error": float(totals.max_abs_error[j]) if n else math.nan,
                "max_steady_error": (float(totals.max_steady_error[j])
                                     if totals.steady_samples else math.nan),
                "rmse": float(rms[j]) if n else math.nan,
                "iae": float(iae[j]),
                "itae": float(itae[j]),
                "tv_per_s": float(tv[j]),
                "hf_power_share": hf_power_share(torque, dt, self.cutoff),
                "control_energy": float(energy[j]),
                "peak_torque": float(totals.peak_torque[j]) if n else math.nan,
                "band_entry_time": entry,
                "settling_time": settle,
                "time_at_limit": float(at_limit[j]),
            }
            if self.measured:
                out[name].update({
                    "measured_max_abs_error": (float(totals.measured_max_abs_error[j])
                                               if n else math.nan),
                    "measured_max_steady_error": (float(totals.measured_max_steady_error[j])
                                                  if totals.steady_samples else math.nan),
                    "measured_rmse": float(measured_rms[j]) if n else math.nan,
                })
        if n < 2:
            lyapunov = math.nan
        else:
            lyapunov = totals.violations / totals.outside if totals.outside else 0.0
        out["run"] = {
            "lyapunov_violation_share": lyapunov,
            # A diverged or interrupted run is measured over a prefix: say so beside the numbers.
            "complete": status == "ok",
            "samples": n,
        }
        if totals.diagnosis is not None:
            out["diagnosis"] = totals.diagnosis.metrics()
        return out

    def _band_times(self, totals: _Totals, j: int) -> tuple[float, float]:
        """Band entry and settling time of joint ``j``, relative to the step."""
        if self.step is None:
            return math.nan, math.nan
        at, size = self.step
        if size[j] == 0 or not totals.after_step:
            return math.nan, math.nan
        if math.isnan(totals.entry[j]):
            return math.inf, math.inf
        entry = float(totals.entry[j] - at)
        if math.isnan(totals.settled_from[j]):
            return entry, math.inf
        # Settled from the sample after the last one outside the band (or from the step).
        return entry, float(totals.settled_from[j] - at) if totals.left_band[j] else 0.0

    def _fold(self, totals: _Totals, steady: list[np.ndarray]) -> None:
        """Fold the buffered samples into ``totals`` and ``steady``."""
        m = self._fill
        if m == 0:
            return
        t, err, tau, s = self._t[:m], np.abs(self._e[:, :m]), self._tau[:, :m], self._s[:, :m]
        with np.errstate(over="ignore", invalid="ignore"):
            totals.samples += m
            totals.max_abs_error = np.maximum(totals.max_abs_error, err.max(axis=1))
            totals.peak_torque = np.maximum(totals.peak_torque, np.abs(tau).max(axis=1))
            totals.squared_error.add((err**2).sum(axis=1))
            totals.abs_error.add(err.sum(axis=1))
            totals.energy.add((tau**2).sum(axis=1))
            after_fault = t >= self.onset
            totals.itae.add(((t[after_fault] - self.onset) * err[:, after_fault]).sum(axis=1))
            since = tau if totals.last_torque is None else np.concatenate(
                [totals.last_torque[:, None], tau], axis=1)
            totals.variation.add(np.abs(np.diff(since, axis=1)).sum(axis=1))
            totals.last_torque = tau[:, -1].copy()
            q = self._q[:, :m]
            at_limit = ((q <= self.lower) | (q >= self.upper)) & self.limited[:, None]
            totals.at_limit += at_limit.sum(axis=1)
            in_steady = t >= self.steady_from
            if in_steady.any():
                totals.steady_samples += int(in_steady.sum())
                totals.max_steady_error = np.maximum(
                    totals.max_steady_error, err[:, in_steady].max(axis=1))
                steady.append(tau[:, in_steady].copy())
            if self.measured:
                self._fold_measured(totals, np.abs(self._em[:, :m]), in_steady)
            if self.step is not None:
                self._fold_band(totals, t, err, *self.step)
            self._fold_lyapunov(totals, s)
            if totals.diagnosis is not None:
                d = {name: buffer[:m] for name, buffer in self._diag.items()}
                totals.diagnosis.fold(t, d["alarm"] > 0.5, d["rho_hat"], d["offset_hat"],
                                      d["tau_applied"], self._tau[:, :m].T, d["fault_active"],
                                      d["fault_gain"], d["fault_offset"])

    @staticmethod
    def _fold_measured(totals: _Totals, err: np.ndarray, in_steady: np.ndarray) -> None:
        """Fold |q_d − q̂| of the buffered samples: as the true error's are."""
        totals.measured_max_abs_error = np.maximum(totals.measured_max_abs_error,
                                                   err.max(axis=1))
        totals.measured_squared_error.add((err**2).sum(axis=1))
        if in_steady.any():
            totals.measured_max_steady_error = np.maximum(
                totals.measured_max_steady_error, err[:, in_steady].max(axis=1))

    def _fold_band(self, totals: _Totals, t: np.ndarray, err: np.ndarray, at: float,
                   size: np.ndarray) -> None:
        after = t >= at
        if not after.any():
            return
        totals.after_step = True
        tt = t[after]
        inside = err[:, after] <= self.band * size[:, None]
        first = np.isnan(totals.entry) & inside.any(axis=1)
        totals.entry[first] = tt[np.argmax(inside[first], axis=1)]
        outside = ~inside
        left = outside.any(axis=1)
        last_out = outside.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=1)
        # Inside from the sample after the last one outside, nan when that is the block's end.
        later = np.append(tt, np.nan)[last_out + 1]
        totals.settled_from = np.where(
            left, later, np.where(np.isnan(totals.settled_from), tt[0], totals.settled_from))
        totals.left_band |= left

    def _fold_lyapunov(self, totals: _Totals, s: np.ndarray) -> None:
        v = 0.5 * np.sum(s**2, axis=0)
        outside = np.abs(s).max(axis=0) > self.layer
        if totals.last_v is not None:
            v = np.concatenate([[totals.last_v], v])
            outside = np.concatenate([[totals.last_outside], outside])
        counted = outside[:-1]
        totals.outside += int(counted.sum())
        totals.violations += int((counted & (np.diff(v) > 0)).sum())
        totals.last_v, totals.last_outside = float(v[-1]), bool(outside[-1])


def compute(result: RunResult, scenario: sc.Scenario) -> dict[str, Any]:
    """Metrics of one run: ``{joint name: {...} for each joint, "run": {...}}``, an
    `Accumulator` fed the whole run.

    A diverged or interrupted run is measured over the samples it has; where its
    values overflow (a torque of 1e200 squared), a metric is ``inf`` or ``nan``.
    """
    acc = Accumulator(scenario)
    acc.add(result)
    return acc.metrics(result.status)
