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
from typing import Any

import numpy as np

from fsmc_mj.benchmark.suite import Suite
from fsmc_mj.core.metrics import _TIME_EPS, Scores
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


def healthy_residuals(suite: Suite) -> list[list[tuple[np.ndarray, np.ndarray, float]]]:
    """Run the calibration runs; per joint, (|r| (m,), quiet mask (m,), control period)
    of each."""
    cal = suite.spec.diagnosis_calibration
    assert cal is not None
    points = suite.expand(suite.controllers, cal.seeds, healthy=True,
                          blame=("diagnosis_calibration",))
    per_joint: list[list[tuple[np.ndarray, np.ndarray, float]]] = []
    for point in points:
        run = simulate(point.scenario)
        quiet = run.t + _TIME_EPS >= Scores(point.scenario).quiet
        residual = np.abs(run.signals["residual"])
        per_joint += [[] for _ in range(residual.shape[1] - len(per_joint))]
        for j in range(residual.shape[1]):
            per_joint[j].append((residual[:, j], quiet, point.scenario.period))
    return per_joint


def calibrate(suite: Suite) -> tuple[Suite, dict[str, Any]]:
    """The suite with each joint's calibrated threshold in its ``diagnosis:`` section
    (the evaluation's points expanded anew), and the record of the calibration: the
    thresholds (N·m), each joint's rate at its threshold and the runs' quiet time."""
    cal = suite.spec.diagnosis_calibration
    assert cal is not None and suite.diagnosis is not None
    per_joint = healthy_residuals(suite)
    edges = [Edges.of(runs) for runs in per_joint]
    share = cal.false_alarm_rate / len(edges)  # the arm's rate, shared over the joints
    thresholds = [e.smallest(share) for e in edges]
    calibrated = dataclasses.replace(suite, diagnosis={**suite.diagnosis,
                                                       "threshold": thresholds})
    record = {"seeds": cal.seeds, "false_alarm_rate": cal.false_alarm_rate,
              "runs": len(per_joint[0]), "quiet_time": edges[0].time,
              "threshold": thresholds,
              "rate": [float(e.rate(h)) for e, h in zip(edges, thresholds, strict=True)]}
    return dataclasses.replace(calibrated, points=calibrated.expand(suite.controllers,
                                                                    suite.seeds)), record
