"""Detection thresholds calibrated on held-out fault-free runs (``diagnosis_calibration``).

Before the evaluation, `calibrate` runs every suite scenario without its faults
(``faults: []``), every controller passive, under the calibration seeds, records each
run's residual (``RunResult.signals["residual"]``) and sets each joint's fixed threshold
h0 to the smallest value whose false-alarm rate on those runs is at most the suite's
rate shared over the joints (docs/benchmark.md, "Calibrated thresholds"). A passive
run's residual does not depend on the threshold, so one run per (scenario, controller,
seed) gives the rate at every threshold.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from fsmc_mj.benchmark.suite import Suite
from fsmc_mj.core.faults import TIME_EPS
from fsmc_mj.core.metrics import Scores
from fsmc_mj.core.sim import simulate


@dataclasses.dataclass(frozen=True)
class Edges:
    r"""The false alarms a fixed threshold h raises on one joint over runs: the rising
    edges of :math:`|r_k| > h` at quiet samples k (as `Scores` counts them), each the
    interval of thresholds :math:`a_{k-1} \le h < a_k` (:math:`a = |r|`, the sample
    before the run's first taken as no alarm), and the quiet time, s.

    .. math:: h_0 = \min\{h \ge 0 : \mathrm{count}(h') \le \text{rate} \cdot T_{quiet}
              \ \text{for every}\ h' \ge h\}
    """

    low: np.ndarray
    high: np.ndarray
    time: float

    @classmethod
    def of(cls, runs: list[tuple[np.ndarray, np.ndarray, float]]) -> Edges:
        """From (|r| of one joint (m,), quiet mask (m,), control period) per run."""
        lows, highs, time = [], [], 0.0
        for a, quiet, dt in runs:
            before = np.concatenate([[-np.inf], a[:-1]])
            up = quiet & (a > before)
            lows.append(before[up])
            highs.append(a[up])
            time += int(quiet.sum()) * dt
        return cls(np.sort(np.concatenate(lows)), np.sort(np.concatenate(highs)), time)

    def count(self, h: np.ndarray) -> np.ndarray:
        r"""False alarms at each threshold of ``h``:
        :math:`\#\{k: a_{k-1} \le h < a_k\} = \#\{a_{k-1} \le h\} - \#\{a_k \le h\}`."""
        h = np.asarray(h, dtype=float)
        return (np.searchsorted(self.low, h, side="right")
                - np.searchsorted(self.high, h, side="right"))

    def rate(self, h: np.ndarray) -> np.ndarray:
        """False alarms per second of quiet time at each threshold of ``h``."""
        return self.count(h) / self.time

    def smallest(self, rate: float) -> float:
        """The smallest threshold h ≥ 0 from which on the rate stays at most ``rate``
        (at every h' ≥ h: an alarm always on raises no edge, so a bare "rate at h" would
        take h = 0). The count rises at an edge's bottom and falls at its top, so its
        largest value above h is at h or at one of those points."""
        points = np.unique(np.concatenate([[0.0], self.low, self.high]))
        points = points[np.isfinite(points) & (points >= 0)]
        ahead = np.maximum.accumulate(self.count(points)[::-1])[::-1]
        return float(points[np.argmax(ahead <= rate * self.time)])  # the top one qualifies


Runs = list[tuple[np.ndarray, np.ndarray, float]]


def healthy_residuals(suite: Suite) -> dict[str, list[Runs]]:
    """Run the calibration runs; per controller and joint, (|r| (m,), quiet mask (m,),
    control period) of each."""
    cal = suite.spec.diagnosis_calibration
    assert cal is not None
    points = suite.expand(suite.controllers, cal.seeds, healthy=True,
                          blame=("diagnosis_calibration",))
    out: dict[str, list[Runs]] = {}
    for point in points:
        run = simulate(point.scenario)
        quiet = run.t + TIME_EPS >= Scores(point.scenario).quiet
        residual = np.abs(run.signals["residual"])
        joints = out.setdefault(point.values["controller"],
                                [[] for _ in range(residual.shape[1])])
        for j, runs in enumerate(joints):
            runs.append((residual[:, j], quiet, point.scenario.period))
    return out


#: The ROC's false-alarm rates, as multiples of the suite's: thresholds calibrated for
#: each (`Edges.smallest`), from far stricter to far looser than the evaluation's.
ROC_RATES = np.logspace(-2.0, 2.0, 41)


def calibrate(suite: Suite) -> tuple[Suite, dict[str, Any], dict[str, list[Edges]]]:
    """The suite with each joint's calibrated threshold in its ``diagnosis:`` section
    (the evaluation's points expanded anew), and the record of the calibration: the
    thresholds (N·m), each joint's rate at its threshold and the runs' quiet time; and per
    controller (and ``all``: every calibration run), each joint's `Edges` (for `roc`)."""
    cal = suite.spec.diagnosis_calibration
    assert cal is not None and suite.diagnosis is not None
    by_law = healthy_residuals(suite)
    n = len(next(iter(by_law.values())))
    pooled = [[run for law in by_law.values() for run in law[j]] for j in range(n)]
    edges = [Edges.of(runs) for runs in pooled]
    share = cal.false_alarm_rate / n  # the arm's rate, shared over the joints
    thresholds = [e.smallest(share) for e in edges]
    calibrated = dataclasses.replace(suite, diagnosis={**suite.diagnosis,
                                                       "threshold": thresholds})
    record = {"seeds": cal.seeds, "false_alarm_rate": cal.false_alarm_rate,
              "runs": len(pooled[0]), "quiet_time": edges[0].time,
              "threshold": thresholds,
              "rate": [float(e.rate(h)) for e, h in zip(edges, thresholds, strict=True)]}
    per_law = {"all": edges, **{c: [Edges.of(r) for r in law] for c, law in by_law.items()}}
    points = calibrated.expand(suite.controllers, suite.seeds)
    return dataclasses.replace(calibrated, points=points), record, per_law


def auc(false_alarms: np.ndarray, detection: np.ndarray) -> float:
    r"""The area under a ROC curve whose false-alarm axis is scaled to [0, 1] by its
    largest value, the points sorted by it and (0, 0) added (``numpy.trapezoid``):

    .. math:: \mathrm{AUC} = \int_0^1 P_{det}\, d(x / x_{max})
    """
    x = np.concatenate([[0.0], np.asarray(false_alarms, dtype=float)])
    y = np.concatenate([[0.0], np.asarray(detection, dtype=float)])
    order = np.lexsort((y, x))  # ties in x: the lower detection first (a vertical step)
    top = x.max()
    return float(np.trapezoid(y[order], x[order] / top)) if top > 0 else 1.0


def roc(record: dict[str, Any], edges: dict[str, list[Edges]], rows: list[dict[str, Any]],
        laws: list[str]) -> dict[str, dict[str, Any]]:
    """Per law, the ROC of the calibrated fixed threshold: for each rate of `ROC_RATES`
    × the suite's, each joint's threshold calibrated for it on all the calibration runs
    (`Edges.smallest`, as the evaluation's), the law's own false-alarm rate over the arm
    on its calibration runs and its detection rate on the evaluation's faulty passive
    runs (``peak_residual > h`` of each actuator fault of the runs that ended ``ok``,
    `fault_columns`), and `auc`."""
    out = {}
    for law in laws:
        peaks = [(r[f"diagnosis.{f}.peak_residual"], r[f"diagnosis.{f}.joint"])
                 for r in rows if r["controller"] == law and r["status"] == "ok"
                 for f in _faults(r)]
        peaks = [(p, j) for p, j in peaks if isinstance(p, float) and math.isfinite(p)]
        x, y = [], []
        for multiple in ROC_RATES:
            share = multiple * record["false_alarm_rate"] / len(edges["all"])
            h = [e.smallest(share) for e in edges["all"]]
            x.append(float(sum(e.rate(hj) for e, hj in zip(edges[law], h, strict=True))))
            y.append(sum(p > h[j - 1] for p, j in peaks) / len(peaks) if peaks else math.nan)
        out[law] = {"rate_multiple": ROC_RATES.tolist(), "false_alarm_rate": x,
                    "detection": y, "faults": len(peaks),
                    "auc": auc(np.array(x), np.array(y)) if peaks else math.nan}
    return out


def _faults(row: dict[str, Any]) -> list[str]:
    return sorted({k.split(".")[1] for k in row
                   if k.startswith("diagnosis.fault") and k.endswith(".peak_residual")})
