"""Statistics of a benchmark table: intervals, paired tests, the ranking (scipy).

Every number here is a function of the rows of ``results.csv`` and the suite's
settings (docs/benchmark.md, "Statistics"), so the report can be recomputed from the
table. Degenerate data (one value, identical values, identical pairs, every block
tied) gives a stated note instead of a NaN or a scipy warning.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats

#: Two-sided level of the intervals and of the significance marks.
CONFIDENCE = 0.95
ALPHA = 0.05


def _rng(seed: int, *names: str) -> np.random.Generator:
    """A generator per (seed, names): each cell's bootstrap is reproducible on its own."""
    key = int.from_bytes(hashlib.sha256("\0".join(names).encode()).digest()[:8], "little")
    return np.random.default_rng([seed, key])


def scored(row: dict[str, Any], metric: str) -> float | None:
    """A run's value of ``metric`` for the statistics: None for a failed run or a
    non-finite value (reported apart, as failures and as counts)."""
    value = row.get(metric)
    if row["failed"] or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def interval(values: Sequence[float], resamples: int, rng: np.random.Generator
             ) -> dict[str, Any]:
    r"""Mean and percentile-bootstrap 95 % interval of ``values``
    (``scipy.stats.bootstrap``, ``resamples`` resamples).

    .. math:: \bar x = \tfrac1n \textstyle\sum_i x_i,\quad
              [\bar x^*_{(2.5\%)},\ \bar x^*_{(97.5\%)}]

    No value: everything None. One value, or all equal: the interval is the value
    itself, with a note saying why.
    """
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return {"n": 0, "mean": None, "low": None, "high": None, "note": "no value"}
    mean = float(x.mean())
    if len(x) == 1 or np.ptp(x) == 0:
        note = "one value" if len(x) == 1 else "all equal"
        return {"n": len(x), "mean": mean, "low": mean, "high": mean, "note": note}
    res = stats.bootstrap((x,), np.mean, n_resamples=resamples, confidence_level=CONFIDENCE,
                          method="percentile", rng=rng)
    ci = res.confidence_interval
    return {"n": len(x), "mean": mean, "low": float(ci.low), "high": float(ci.high),
            "note": ""}


def paired(x: Sequence[float], y: Sequence[float]) -> dict[str, Any]:
    """Two-sided Wilcoxon signed-rank test of paired ``x`` and ``y``
    (``scipy.stats.wilcoxon``). Identical pairs give p = 1 with a note; two constant
    samples (a deterministic scenario: the same run repeated, no independent pairs)
    give no p."""
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(a) == 0:
        return {"n": 0, "p": None, "note": "no pair"}
    if np.all(a == b):
        return {"n": len(a), "p": 1.0, "note": "identical"}
    if np.ptp(a) == 0 and np.ptp(b) == 0:  # a deterministic scenario: one run repeated
        return {"n": len(a), "p": None, "note": "deterministic"}
    return {"n": len(a), "p": float(stats.wilcoxon(a, b).pvalue), "note": ""}


def holm(pvalues: Sequence[float | None]) -> list[float | None]:
    r"""Holm's step-down adjustment (None stays None):
    :math:`\tilde p_{(i)} = \max_{j \le i} \min(1, (m - j + 1)\, p_{(j)})`."""
    given = [(p, i) for i, p in enumerate(pvalues) if p is not None]
    out: list[float | None] = [None] * len(pvalues)
    running = 0.0
    for rank, (p, i) in enumerate(sorted(given)):
        running = max(running, min(1.0, (len(given) - rank) * p))
        out[i] = running
    return out


def failure_rate(k: int, n: int) -> dict[str, Any]:
    """``k`` failures of ``n`` runs with the Clopper–Pearson 95 % interval
    (``scipy.stats.binomtest(k, n).proportion_ci(method="exact")``)."""
    if n == 0:
        return {"k": 0, "n": 0, "rate": None, "low": None, "high": None}
    ci = stats.binomtest(k, n).proportion_ci(CONFIDENCE, method="exact")
    return {"k": k, "n": n, "rate": k / n, "low": float(ci.low), "high": float(ci.high)}


def ranking(rows: list[dict[str, Any]], controllers: list[str], metric: str
            ) -> dict[str, Any]:
    """Mean rank of each controller on ``metric`` over the blocks (scenario, seed) that
    have a run of every controller, failures ranked worst (as +inf; ties share the
    average rank, ``scipy.stats.rankdata``), and the Friedman test of the blocks
    (``scipy.stats.friedmanchisquare``; it needs three controllers or more)."""
    blocks: dict[tuple[str, int], dict[str, float]] = {}
    for row in rows:
        value = row.get(metric)
        if row["failed"]:
            value = math.inf
        if not isinstance(value, int | float) or math.isnan(value):
            continue
        blocks.setdefault((row["scenario"], row["seed"]), {})[row["controller"]] = float(value)
    full = [b for _, b in sorted(blocks.items()) if len(b) == len(controllers)]
    table = np.array([[b[c] for c in controllers] for b in full]).reshape(-1, len(controllers))
    if len(full) == 0:
        return {"blocks": 0, "mean_rank": dict.fromkeys(controllers), "order": list(controllers),
                "statistic": None, "p": None, "note": "no block with every controller"}
    ranks = stats.rankdata(table, axis=1)
    mean_rank = {c: float(r) for c, r in zip(controllers, ranks.mean(axis=0), strict=True)}
    order = sorted(controllers, key=lambda c: (mean_rank[c], c))
    result = {"blocks": len(full), "mean_rank": mean_rank, "order": order,
              "statistic": None, "p": None, "note": ""}
    if len(controllers) < 3:
        result["note"] = "Friedman needs three controllers or more"
    elif len(full) < 2:
        result["note"] = "Friedman needs two blocks or more"
    elif all(len(set(row)) == 1 for row in table.tolist()):
        result["note"] = "every block tied"
    else:
        # Failures are +inf: the test works on the ranks, where they are the largest.
        test = stats.friedmanchisquare(*ranks.T)
        result.update(statistic=float(test.statistic), p=float(test.pvalue))
    return result


def summarize(rows: list[dict[str, Any]], controllers: list[str], scenarios: list[str],
              metrics: list[str], reference: str, resamples: int, seed: int
              ) -> dict[str, Any]:
    """Every number of the report, from the table's rows (each with ``failed``).

    Returns
    -------
    dict
        ``cells[scenario][controller][metric]``: `interval` plus ``nonfinite`` (runs
        not failed whose value is inf: a recovery never reached) and ``missing`` (nan:
        nothing to measure, a recovery without a fault); ``tests[scenario][metric][controller]``:
        `paired` against ``reference`` with ``p_holm`` (Holm over the controllers of
        that scenario and metric) and ``direction`` (sign of the mean paired
        difference); ``failures[scenario][controller]`` and ``failures_all[controller]``:
        `failure_rate`; ``ranking``: `ranking` on the first metric (the primary one).
    """
    by_cell: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        by_cell.setdefault((row["scenario"], row["controller"]), []).append(row)
    cells: dict[str, Any] = {}
    tests: dict[str, Any] = {}
    failures: dict[str, Any] = {}
    for s in scenarios:
        cells[s], tests[s], failures[s] = {}, {}, {}
        for c in controllers:
            runs = by_cell.get((s, c), [])
            failures[s][c] = failure_rate(sum(r["failed"] for r in runs), len(runs))
            cells[s][c] = {}
            for m in metrics:
                values = [v for r in runs if (v := scored(r, m)) is not None]
                cell = interval(values, resamples, _rng(seed, s, c, m))
                rest = [r.get(m) for r in runs if not r["failed"]]
                cell["nonfinite"] = sum(1 for v in rest if isinstance(v, float) and
                                        math.isinf(v))
                cell["missing"] = len(rest) - len(values) - cell["nonfinite"]
                cells[s][c][m] = cell
        for m in metrics:
            ref = {r["seed"]: scored(r, m) for r in by_cell.get((s, reference), [])}
            results = {}
            for c in controllers:
                if c == reference:
                    continue
                pairs = [(v, ref[r["seed"]]) for r in by_cell.get((s, c), [])
                         if (v := scored(r, m)) is not None and ref.get(r["seed"]) is not None]
                test = paired([p[0] for p in pairs], [p[1] for p in pairs])
                diff = float(np.mean([a - b for a, b in pairs])) if pairs else 0.0
                test["direction"] = int(np.sign(diff))
                results[c] = test
            for c, p in zip(results, holm([t["p"] for t in results.values()]), strict=True):
                results[c]["p_holm"] = p
            tests[s][m] = results
    failures_all = {}
    for c in controllers:
        runs = [r for r in rows if r["controller"] == c]
        failures_all[c] = failure_rate(sum(r["failed"] for r in runs), len(runs))
    return {"cells": cells, "tests": tests, "failures": failures,
            "failures_all": failures_all, "ranking": ranking(rows, controllers, metrics[0])}


#: The rows of the report's diagnosis table, in order.
DIAGNOSIS_ROWS = ("detection", "delay", "false_alarms_per_s", "isolation", "rho_error",
                  "offset_error")


def _finite(values: Sequence[Any]) -> list[float]:
    return [float(v) for v in values
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)]


def diagnosis_cell(runs: list[dict[str, Any]], resamples: int, rng: np.random.Generator
                   ) -> dict[str, Any]:
    r"""The diagnosis scores of one (scenario, entry) cell, over its runs that ended ``ok``
    and every actuator fault entry i of each (the ``diagnosis.fault{i}.*`` columns).

    - ``detection``: detected among the observable faults, `failure_rate` (Clopper–Pearson);
    - ``isolation``: isolated to its own joint (``isolated == joint``) among the detected,
      `failure_rate`;
    - ``delay``, ``rho_error``, ``offset_error``: `interval` of the finite values (a
      delay of each detected fault);
    - ``false_alarms_per_s``: `interval` of each run's rate.

    .. math:: \hat p_{det} = \frac{\#\{\text{detected} \wedge \text{observable}\}}
                                  {\#\{\text{observable}\}}
    """
    runs = [r for r in runs if r["status"] == "ok"]
    faults = sorted({key.split(".")[1] for r in runs for key in r
                     if key.startswith("diagnosis.fault") and key.endswith(".observable")})
    scores = [{k: r.get(f"diagnosis.{f}.{k}") for k in ("observable", "detected", "delay",
                                                          "isolated", "joint", "rho_error",
                                                          "offset_error")}
              for r in runs for f in faults]
    observable = [s for s in scores if s["observable"] is True]
    detected = [s for s in scores if s["detected"] is True]
    return {
        "detection": failure_rate(sum(s["detected"] is True for s in observable),
                                  len(observable)),
        "delay": interval(_finite([s["delay"] for s in detected]), resamples, rng),
        "false_alarms_per_s": interval(_finite([r.get("diagnosis.false_alarms_per_s")
                                                for r in runs]), resamples, rng),
        "isolation": failure_rate(sum(s["isolated"] == s["joint"] for s in detected),
                                  len(detected)),
        "rho_error": interval(_finite([s["rho_error"] for s in scores]), resamples, rng),
        "offset_error": interval(_finite([s["offset_error"] for s in scores]), resamples,
                                 rng),
    }


def diagnosis_summary(rows: list[dict[str, Any]], entries: list[str], scenarios: list[str],
                      resamples: int, seed: int) -> dict[str, Any]:
    """``[scenario][entry]``: `diagnosis_cell` of the runs of that cell (each cell's
    bootstrap with its own generator, as `summarize`)."""
    return {s: {c: diagnosis_cell([r for r in rows if r["scenario"] == s
                                   and r["controller"] == c], resamples,
                                  _rng(seed, s, c, "diagnosis"))
                for c in entries} for s in scenarios}
