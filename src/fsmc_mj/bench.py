"""``fsmc-mj bench``: the numbers the issues ask for, measured (never in unit tests).

- ``fractional``: µs per step of each online Caputo operator (`bench_fractional`).
- ``recording``: a 10 s, 1 kHz FSMC run alone, with the MCAP log, and with MCAP + RRD;
  the overhead is the ratio of wall times (best of three).
- ``paper``: wall time of the whole ``fsmc-mj paper`` suite (27 runs, MCAP logs
  included) on all cores, and µs per control period of each law.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fsmc_mj import bench_fractional, paper
from fsmc_mj.scenario import load_scenario
from fsmc_mj.sim import simulate

SECTIONS = ("fractional", "recording", "paper")


def _best_of(fn: Callable[[], Any], repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def recording(quick: bool = False) -> dict[str, Any]:
    """Wall time of one FSMC run without and with recorders."""
    from fsmc_mj.recorders.mcap_log import McapRecorder
    from fsmc_mj.recorders.rerun_rec import RerunRecorder

    duration = 2.0 if quick else 10.0
    scenario = load_scenario(paper.paper_dir() / "cgf_60.yaml", [f"duration={duration}"])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        bare = _best_of(lambda: simulate(scenario))

        def with_mcap() -> None:
            simulate(scenario, recorders=[McapRecorder(out)])

        def with_both() -> None:
            mcap = McapRecorder(out)
            rrd = RerunRecorder(rrd_path=lambda: mcap.path.with_suffix(".rrd"))
            simulate(scenario, recorders=[mcap, rrd])

        mcap_s, both_s = _best_of(with_mcap), _best_of(with_both)
    samples = scenario.n_samples
    return {
        "scenario": f"cgf_60 FSMC, {duration:g} s at 1 kHz ({samples} samples)",
        "bare_s": bare,
        "mcap_s": mcap_s,
        "mcap_rrd_s": both_s,
        "ratio_mcap": mcap_s / bare,
        "ratio_mcap_rrd": both_s / bare,
        "target_ratio": 1.25,
        "us_per_sample_bare": 1e6 * bare / samples,
        "us_per_sample_recording": 1e6 * (both_s - bare) / samples,
    }


def paper_suite(quick: bool = False) -> dict[str, Any]:
    """Wall time of the paper suite on all cores, and the cost of one control period."""
    profile = paper.load_profile("literal")
    per_law = {}
    for law in paper.CONTROLLERS:
        scenario = load_scenario(paper.paper_dir() / "cgf_60.yaml",
                                 [f"controller.kind={law}", "duration=2.0",
                                  "metrics.steady_state_from=1.0"])
        per_law[law] = 1e6 * _best_of(lambda s=scenario: simulate(s)) / scenario.n_samples
    out: dict[str, Any] = {"us_per_control_period": per_law, "workers": os.cpu_count()}
    if not quick:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            paper.run_cells(paper.all_cells(), profile, log_dir=Path(tmp))
            out["suite_wall_s"] = time.perf_counter() - start
        out["suite_runs"] = len(paper.all_cells())
        out["target_s"] = 20.0
    return out


def fractional(quick: bool = False) -> dict[str, Any]:
    sizes = (1_000, 10_000) if quick else (1_000, 10_000, 100_000, 600_000)
    channels = (2,) if quick else (2, 1000)
    return {"rows": bench_fractional.run(sizes, channels)}


def run(what: str = "all", quick: bool = False) -> dict[str, Any]:
    """Run one section (or ``all``) and return its numbers."""
    chosen = SECTIONS if what == "all" else (what,)
    unknown = [w for w in chosen if w not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown benchmark {unknown[0]!r} (expected one of "
                         f"{', '.join(SECTIONS)}, all)")
    functions = {"fractional": fractional, "recording": recording, "paper": paper_suite}
    return {name: functions[name](quick) for name in chosen}


def format_results(results: dict[str, Any]) -> str:
    lines = []
    if "fractional" in results:
        lines += ["fractional operators (µs per step, marginal cost at step n):",
                  bench_fractional.format_table(results["fractional"]["rows"]), ""]
    if "recording" in results:
        r = results["recording"]
        lines += [f"recording overhead — {r['scenario']}:",
                  f"  bare {r['bare_s']:.3f} s, +MCAP {r['mcap_s']:.3f} s "
                  f"(x{r['ratio_mcap']:.2f}), +MCAP+RRD {r['mcap_rrd_s']:.3f} s "
                  f"(x{r['ratio_mcap_rrd']:.2f}; target x{r['target_ratio']})",
                  f"  {r['us_per_sample_bare']:.1f} µs per sample simulated, "
                  f"{r['us_per_sample_recording']:.1f} µs per sample recorded", ""]
    if "paper" in results:
        p = results["paper"]
        laws = ", ".join(f"{k} {v:.1f}" for k, v in p["us_per_control_period"].items())
        lines.append(f"µs per control period (RK4, 1 kHz): {laws}")
        if "suite_wall_s" in p:
            lines.append(f"paper suite: {p['suite_runs']} runs with MCAP logs in "
                         f"{p['suite_wall_s']:.1f} s on {p['workers']} cores "
                         f"(target {p['target_s']:g} s)")
    return "\n".join(lines)
