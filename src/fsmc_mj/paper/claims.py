"""The paper's claims (`CLAIMS`), each held or not by a report's numbers."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any


def _finite(x: float | None) -> float | None:
    # A claim compares values only: an infinite one holds no claim, as a missing one.
    return x if x is not None and math.isfinite(x) else None


def _all(values: Iterable[bool | None]) -> bool:
    vals = list(values)
    return bool(vals) and all(v is True for v in vals)


def _less(a: float | None, b: float | None) -> bool | None:
    return None if a is None or b is None else a < b


def _factor(a: float | None, b: float | None, at_least: float) -> bool | None:
    return None if a is None or not b else a / b >= at_least


#: The paper's claims, by name (the keys of a report's ``claims``).
CLAIMS: dict[str, str] = {
    "table1_fsmc_error_below_smc":
        "CGF: FSMC steady-state error below SMC's in every cell (Table 1)",
    "table1_joint1_about_10x":
        "CGF: joint 1 error about 10x smaller under FSMC (held: >= 5x in every cell)",
    "table1_joint2_about_5x":
        "CGF: joint 2 error about 5x smaller under FSMC (held: >= 2.5x in every cell)",
    "table1_error_falls_with_cgf": "CGF: error falls from CGF 60 % to 20 % under both laws",
    "table2_fsmc_faster": "CDF: FSMC reaches the 5 % band before SMC in every cell (Table 2)",
    "table2_about_3x_faster": "CDF: FSMC about 3x faster (held: >= 1.5x in every cell)",
    "table2_time_independent_of_cdf":
        "CDF: the response time hardly depends on the fault size (max/min <= 1.5)",
    "fsmc_smoother_control":
        "FSMC torque smoother than SMC's (lower total variation) in both hardware cases",
}


def claims(report: dict[str, Any]) -> dict[str, bool]:
    """The paper's claims (`CLAIMS`), each held (True) or not (False) in this report.

    Stated factors ("about ten times") are held when at least half of them is
    reached in every cell.
    """
    t1, t2, hw = report["table1"], report["table2"], report["hardware"]
    # The joints of the paper's arm, as every table names them.
    arm = list(next(iter(next(iter(t1.values())).values())))

    def ours(table: dict, col: str, label: str, joint: str) -> float | None:
        return _finite(table[col][label][joint]["ours"])

    def every(table: dict, test: Callable[[str, str], bool | None]) -> bool:
        return _all(test(col, j) for col in table for j in arm)

    def monotone(label: str) -> bool:
        return _all(
            _less(ours(t1, b, label, j), ours(t1, a, label, j))
            for j in arm
            for a, b in (("CGF60", "CGF40"), ("CGF40", "CGF20"))
        )

    def flat(label: str) -> bool:
        ok = []
        for j in arm:
            vals = [ours(t2, col, label, j) for col in t2]
            ok.append(None not in vals and max(vals) <= 1.5 * min(vals))
        return _all(ok)

    def below(table: dict, a: str, b: str) -> Callable[[str, str], bool | None]:
        return lambda c, j: _less(ours(table, c, a, j), ours(table, c, b, j))

    def factor(table: dict, at_least: float) -> Callable[[str, str], bool | None]:
        return lambda c, j: _factor(ours(table, c, "SMC", j), ours(table, c, "FSMC", j),
                                    at_least)

    held = {
        "table1_fsmc_error_below_smc": every(t1, below(t1, "FSMC", "SMC")),
        "table1_joint1_about_10x": _all(factor(t1, 5.0)(c, "joint1") for c in t1),
        "table1_joint2_about_5x": _all(factor(t1, 2.5)(c, "joint2") for c in t1),
        "table1_error_falls_with_cgf": monotone("SMC") and monotone("FSMC"),
        "table2_fsmc_faster": every(t2, below(t2, "FSMC", "SMC")),
        "table2_about_3x_faster": every(t2, factor(t2, 1.5)),
        "table2_time_independent_of_cdf": flat("SMC") and flat("FSMC"),
        "fsmc_smoother_control": _all(
            _less(_finite(hw[c]["FSMC"][j]["tv_per_s"]), _finite(hw[c]["SMC"][j]["tv_per_s"]))
            for c in hw for j in arm),
    }
    return {name: bool(value) for name, value in held.items()}
