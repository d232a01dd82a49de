"""Numbers from a `RunResult` (never from a recorder). Defined in docs/metrics.md.

Per joint (``metrics["joint1"]``, ``metrics["joint2"]``):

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

For the run (``metrics["run"]``):

- ``lyapunov_violation_share``: share of the samples with max |s_j| above
  ``boundary_layer`` at which V = ½ sᵀs grows (V̇ > 0 by a forward difference):
  0 when the reaching condition holds everywhere outside the layer.
- ``complete``: False when the run diverged or was interrupted (the metrics then
  cover only its first ``samples`` samples).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fsmc_mj import scenario as sc
from fsmc_mj.plant import JOINT_NAMES
from fsmc_mj.result import RunResult


def band_times(t: np.ndarray, e: np.ndarray, at: float, size: float, band: float
               ) -> tuple[float, float]:
    """First entry into and last exit from ``|e| ≤ band·size`` after ``at``, relative to it.

    Parameters
    ----------
    t : ndarray, shape (N,)
    e : ndarray, shape (N,)
        Error of one joint.
    at, size, band : float
        Step time, step size |final − initial|, band fraction.

    Returns
    -------
    entry, settling : float
        ``nan`` when ``size`` is 0 or no sample follows the step; ``inf`` when the
        error is never inside the band (entry) or still outside at the end (settling).
    """
    after = t >= at
    if size == 0 or not after.any():
        return math.nan, math.nan
    tt, inside = t[after], np.abs(e[after]) <= band * size
    if not inside.any():
        return math.inf, math.inf
    entry = float(tt[np.argmax(inside)] - at)
    if not inside[-1]:
        return entry, math.inf
    outside = np.flatnonzero(~inside)
    # Settled from the sample after the last one outside the band (or from the step).
    settling = float(tt[outside[-1] + 1] - at) if outside.size else 0.0
    return entry, settling


def hf_power_share(x: np.ndarray, dt: float, cutoff: float) -> float:
    """Share of the power of ``x`` (mean removed) at frequencies above ``cutoff`` Hz."""
    if len(x) < 4:
        return math.nan
    power = np.abs(np.fft.rfft(x - x.mean())) ** 2
    freq = np.fft.rfftfreq(len(x), dt)
    total = power[1:].sum()
    return float(power[freq > cutoff].sum() / total) if total > 0 else 0.0


def lyapunov_violation_share(s: np.ndarray, layer: float) -> float:
    """Share of samples outside the boundary layer at which V = ½ sᵀs increases."""
    if len(s) < 2:
        return math.nan
    v = 0.5 * np.sum(s**2, axis=1)
    outside = np.abs(s[:-1]).max(axis=1) > layer
    if not outside.any():
        return 0.0
    return float(np.mean(np.diff(v)[outside] > 0))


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


def compute(result: RunResult, scenario: sc.Scenario) -> dict[str, Any]:
    """Metrics of one run: ``{"joint1": {...}, "joint2": {...}, "run": {...}}``.

    A diverged or interrupted run is measured over the samples it has; where its
    values overflow (a torque of 1e200 squared), a metric is ``inf`` or ``nan``.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _compute(result, scenario)


def _compute(result: RunResult, scenario: sc.Scenario) -> dict[str, Any]:
    t, e, tau = result.t, result.e, result.tau_cmd
    cfg = scenario.metrics
    dt = scenario.period
    span = max(len(t) * dt, dt)
    steady = t >= scenario.steady_state_from
    onset = min((f.start for f in scenario.faults), default=0.0)
    after_fault = t >= onset
    ref = scenario.reference
    out: dict[str, Any] = {}
    for j, name in enumerate(JOINT_NAMES):
        ej, tj = np.abs(e[:, j]), tau[:, j]
        has = len(ej) > 0
        row: dict[str, float] = {
            "max_abs_error": float(ej.max()) if has else math.nan,
            "max_steady_error": float(ej[steady].max()) if steady.any() else math.nan,
            "rmse": float(np.sqrt(np.mean(ej**2))) if has else math.nan,
            "iae": float(ej.sum() * dt),
            "itae": float(((t[after_fault] - onset) * ej[after_fault]).sum() * dt),
            "tv_per_s": float(np.abs(np.diff(tj)).sum() / span),
            "hf_power_share": hf_power_share(tj[steady], dt, cfg.chatter_cutoff),
            "control_energy": float((tj**2).sum() * dt),
            "peak_torque": float(np.abs(tj).max()) if has else math.nan,
        }
        if isinstance(ref, sc.StepReference):
            size = abs(ref.final[j] - ref.initial[j])
            entry, settle = band_times(t, e[:, j], ref.at, size, cfg.band)
        else:
            entry, settle = math.nan, math.nan
        row["band_entry_time"] = entry
        row["settling_time"] = settle
        out[name] = row
    out["run"] = {
        "lyapunov_violation_share": lyapunov_violation_share(result.s, cfg.boundary_layer),
        # A diverged or interrupted run is measured over a prefix: say so beside the numbers.
        "complete": result.status == "ok",
        "samples": len(result),
    }
    return out
