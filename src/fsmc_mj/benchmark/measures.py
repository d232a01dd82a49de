"""The benchmark's metrics beyond `fsmc_mj.core.metrics`: added columns, never changed ones.

Computed after a run from its samples (the true error e = q_d − q, the commanded
torque) and, for the end-effector error, from the plant's own kinematics at the true
and the reference angles: a recorder-side reading of the true state, which no
controller sees. Defined in docs/benchmark.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from fsmc_mj.core.faults import TIME_EPS
from fsmc_mj.core.metrics import hf_power_share
from fsmc_mj.core.plant import build_model
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import Scenario, SensorFault
from fsmc_mj.sweep import Point


def integrals(t: np.ndarray, x: np.ndarray, dt: float, onset: float) -> dict[str, float]:
    r"""IAE, ISE and ITAE of a non-negative error signal ``x`` (rectangle rule, as
    `fsmc_mj.core.metrics`).

    .. math::
        \mathrm{IAE} = \sum_k x_k\,T,\quad \mathrm{ISE} = \sum_k x_k^2\,T,\quad
        \mathrm{ITAE} = \sum_{t_k \ge t_f} (t_k - t_f)\,x_k\,T
    """
    after = t >= onset
    with np.errstate(over="ignore", invalid="ignore"):
        return {"iae": float(x.sum() * dt), "ise": float((x**2).sum() * dt),
                "itae": float(((t[after] - onset) * x[after]).sum() * dt)}


def recovery(t: np.ndarray, x: np.ndarray, onsets: list[float], band: float, dwell: float,
             window: float) -> dict[str, float]:
    r"""Worst recovery time and peak error over the fault onsets ``onsets``.

    For an onset :math:`t_f`, the peak is :math:`\max x` over
    :math:`t_f \le t < t_f + W` and the recovery time is :math:`t_r - t_f`, with
    :math:`t_r` the first sample time :math:`\ge t_f` from which :math:`x \le` band
    for ``dwell`` seconds of samples (``inf`` if the run shows no such stretch).
    Without an onset inside the run both are ``nan`` (nothing to recover from).
    """
    inside = x <= band
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    m = max(1, math.ceil(dwell / dt - 1e-9))
    # Samples outside the band in [k, k + m): a cumulative count, for every k at once.
    outside = np.concatenate([[0], np.cumsum(~inside)])
    k = np.arange(len(t) - m + 1)
    stays = outside[k + m] - outside[k] == 0
    times, peaks = [], []
    for onset in onsets:
        start = int(np.searchsorted(t, onset))
        if start >= len(t):
            continue
        span = (t >= onset) & (t < onset + window)
        peaks.append(float(x[span].max()))
        hits = np.flatnonzero(stays[start:]) if start < len(stays) else np.zeros(0, int)
        times.append(float(t[start + hits[0]] - onset) if len(hits) else math.inf)
    if not times:
        return {"recovery_time": math.nan, "peak_error": math.nan}
    return {"recovery_time": max(times), "peak_error": max(peaks)}


def end_effector_error(scenario: Scenario, result: RunResult) -> dict[str, float]:
    r"""Position error of the end-effector site (`PlantConfig.named`'s
    ``payload_site``: ``tip`` on the paper's arm, ``wristsite`` on the Jaco), m.

    .. math:: e_x(t) = \lVert p(q_d(t)) - p(q(t)) \rVert

    with :math:`p` the site's world position by the plant's own forward kinematics
    (``mj_kinematics``) at the reference and at the true angles. Empty when the plant
    has no such site; ``nan`` for a run of no sample.
    """
    model = build_model(scenario)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, scenario.plant.named.payload_site)
    if site < 0:
        return {}
    if len(result) == 0:
        return dict.fromkeys(("max_error", "rmse", "iae"), math.nan)
    data = mujoco.MjData(model)
    joints = [model.joint(name).qposadr[0] for name in scenario.joint_names]

    def position(q: np.ndarray) -> np.ndarray:
        data.qpos[joints] = q
        mujoco.mj_kinematics(model, data)
        return data.site_xpos[site].copy()

    finite = np.isfinite(result.q).all(axis=1)
    err = np.full(len(result), math.inf)
    for k in np.flatnonzero(finite):
        err[k] = np.linalg.norm(position(result.q_ref[k]) - position(result.q[k]))
    dt = scenario.period
    return {"max_error": float(err.max()), "rmse": float(np.sqrt(np.mean(err**2))),
            "iae": float(err.sum() * dt)}


def fault_columns(scenario: Scenario, result: RunResult) -> dict[str, Any]:
    r"""For each actuator fault entry i of a ``diagnosis:`` run: ``diagnosis.fault{i}.joint``,
    the joint (1..n) it acts on (the one its ``isolated`` should name), and
    ``.peak_residual``, the largest :math:`|r_j|` of that joint's residual over the
    detection window :math:`[t_i, t_i + W)` from its onset (NaN if it never acts): a
    fixed threshold h detects it, passively, exactly when

    .. math:: \max_{t_i \le t_k < t_i + W} |r_{k,j}| > h
    """
    out: dict[str, Any] = {}
    t, window = result.t, scenario.diagnosis.window
    residual = result.signals.get("residual")
    for i, fault in enumerate(scenario.faults):
        if isinstance(fault, SensorFault):
            continue
        j, on = fault.joint_index, result.fault_active[:, i]
        out[f"diagnosis.fault{i}.joint"] = j + 1
        peak = math.nan
        if on.any() and residual is not None:
            onset = t[np.argmax(on)]
            inside = (t + TIME_EPS >= onset) & (t + TIME_EPS < onset + window)
            peak = float(np.abs(residual[inside, j]).max())
        out[f"diagnosis.fault{i}.peak_residual"] = peak
    return out


@dataclass(frozen=True)
class BenchMetrics:
    """The benchmark's extra columns of a run (a sweep `Extra`): per joint ``ise``,
    ``recovery_time``, ``peak_error``, ``time_at_torque_limit``; ``norm.*`` the same
    error measures on ‖e‖; ``arm.*`` the command over all joints; ``ee.*`` the
    end-effector position error; for a ``diagnosis:`` run, `fault_columns`."""

    band: float
    dwell: float
    window: float

    def __call__(self, point: Point, result: RunResult) -> dict[str, Any]:
        scenario = point.scenario
        t, e, tau, dt = result.t, np.abs(result.e), result.tau_cmd, scenario.period
        onsets = sorted({f.start for f in scenario.faults})
        first = onsets[0] if onsets else 0.0
        limit = scenario.plant.torque_limit
        with np.errstate(over="ignore", invalid="ignore"):
            norm = np.linalg.norm(result.e, axis=1)
            at_limit = (np.zeros_like(tau, dtype=bool) if limit is None
                        else np.abs(tau) >= np.asarray(limit) * (1 - 1e-9))
            steady = t >= scenario.steady_state_from
            out: dict[str, Any] = {}
            for j, name in enumerate(scenario.joint_names):
                out[f"{name}.ise"] = float((e[:, j] ** 2).sum() * dt)
                for key, value in self._recovery(t, e[:, j], onsets).items():
                    out[f"{name}.{key}"] = value
                out[f"{name}.time_at_torque_limit"] = float(at_limit[:, j].sum() * dt)
            for key, value in integrals(t, norm, dt, first).items():
                out[f"norm.{key}"] = value
            out["norm.max_abs_error"] = float(norm.max()) if len(t) else math.nan
            out["norm.max_steady_error"] = float(norm[steady].max()) if steady.any() else math.nan
            for key, value in self._recovery(t, norm, onsets).items():
                out[f"norm.{key}"] = value
            duration = max(len(t) * dt, dt)
            out["arm.effort"] = float((tau**2).sum() * dt)
            out["arm.tv_per_s"] = float(np.abs(np.diff(tau, axis=0)).sum() / duration)
            shares = [hf_power_share(tau[steady, j], dt, scenario.metrics.chatter_cutoff)
                      for j in range(tau.shape[1])]
            out["arm.hf_power_share"] = float(np.max(shares)) if shares else math.nan
            out["arm.time_at_torque_limit"] = float(at_limit.any(axis=1).sum() * dt)
        for key, value in end_effector_error(scenario, result).items():
            out[f"ee.{key}"] = value
        if scenario.diagnosis is not None:
            out.update(fault_columns(scenario, result))
        return out

    def _recovery(self, t: np.ndarray, x: np.ndarray, onsets: list[float]
                  ) -> dict[str, float]:
        return recovery(t, x, onsets, self.band, self.dwell, self.window)
