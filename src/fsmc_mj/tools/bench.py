"""``fsmc-mj bench``: the project's speed figures, measured (never in unit tests).

- ``fractional``: µs per step of each online Caputo operator (`bench_fractional`).
- ``recording``: a 10 s, 1 kHz FSMC run alone, with the MCAP log, with MCAP + RRD, and
  with the ROS 2 flavour of the log (``--ros2``), in turn over five rounds; the
  overhead is the ratio of the fastest wall times.
- ``paper``: wall time of the whole ``fsmc-mj paper`` suite (27 runs, MCAP logs
  included) on all cores, and µs per control period of each law.
- ``closed_loop``: a bare ``mj_step`` loop of the paper's plant and integrator (RK4,
  1 ms), and one closed-loop run of SMC, FSMC and PD with the fault layer (cgf_60):
  the ratio of their per-step costs; also the CPU cost per run-step of each law in the
  batched engine (64 runs in lockstep) against the bare loop's CPU cost. The same for
  the Kinova Jaco (jaco/gain50_joint2, each law on its MuJoCo nominal model).
- ``sweep``: throughput of a sweep on the batched engine (a 10 × 10 × 10 grid of
  10 s FSMC runs at 1 kHz; ``--quick``: 40 runs of 1 s), in runs/s, sim-steps/s and
  as a fraction of cores × the bare ``mj_step`` rate; and the single-run engine on
  the first 100 (quick: 40) of them.

`contract` picks the summary numbers (top-level ``--json`` keys).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco

from fsmc_mj import paper
from fsmc_mj.core import shipped
from fsmc_mj.core.io import write_atomic
from fsmc_mj.core.period import initial_state
from fsmc_mj.core.plant import build_model
from fsmc_mj.core.references import make_reference
from fsmc_mj.core.scenario import Scenario, load_scenario
from fsmc_mj.core.sim import simulate
from fsmc_mj.tools import bench_fractional

SECTIONS = ("fractional", "recording", "paper", "closed_loop", "sweep")


def _best_of(fn: Callable[[], Any], repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _shortened(path: Path, duration: float, *overrides: str) -> Scenario:
    """The scenario file ``path`` shortened to ``duration`` seconds, its steady window the
    second half, with ``overrides``."""
    return load_scenario(path, [f"duration={duration}",
                                f"metrics.steady_state_from={duration / 2}", *overrides])


def _cgf_60(duration: float, *overrides: str) -> Scenario:
    """The paper's cgf_60 scenario shortened to ``duration`` seconds."""
    return _shortened(paper.paper_dir() / "cgf_60.yaml", duration, *overrides)


def recording(quick: bool = False) -> dict[str, Any]:
    """Wall time of one FSMC run without and with recorders.

    The variants run in turn, round after round, so that a slow spell of the
    machine (this VM drifts by ±20 %) falls on all of them; each ratio is of the
    fastest round of each (the run's cost without the machine's noise), and
    ``ratio_mcap_rrd_median`` is the median of the ratios within one round.
    """
    from fsmc_mj.recorders.mcap_log import McapRecorder
    from fsmc_mj.recorders.rerun_rec import RerunRecorder

    duration, rounds = (2.0, 3) if quick else (10.0, 5)
    scenario = _cgf_60(duration)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)

        def with_mcap() -> None:
            simulate(scenario, recorders=[McapRecorder(out)])

        def with_both() -> None:
            mcap = McapRecorder(out)
            rrd = RerunRecorder(rrd_path=lambda: mcap.path.with_suffix(".rrd"))
            simulate(scenario, recorders=[mcap, rrd])

        variants = {"bare": lambda: simulate(scenario), "mcap": with_mcap, "both": with_both,
                    "ros2": lambda: simulate(scenario, recorders=[McapRecorder(out, ros2=True)])}
        times: dict[str, list[float]] = {name: [] for name in variants}
        for _ in range(rounds):
            for name, fn in variants.items():
                times[name].append(_best_of(fn, repeats=1))
    bare, mcap_s, both_s, ros2_s = (min(times[name]) for name in variants)
    samples = scenario.n_samples
    return {
        "scenario": f"cgf_60 FSMC, {duration:g} s at 1 kHz ({samples} samples)",
        "rounds": rounds,
        "bare_s": bare,
        "mcap_s": mcap_s,
        "mcap_rrd_s": both_s,
        "ratio_mcap": mcap_s / bare,
        "ratio_mcap_rrd": both_s / bare,
        "mcap_ros2_s": ros2_s,
        "ratio_mcap_ros2": ros2_s / bare,
        "ratio_mcap_rrd_median": statistics.median(
            b / a for a, b in zip(times["bare"], times["both"], strict=True)
        ),
        "target_ratio": 1.25,
        "us_per_sample_bare": 1e6 * bare / samples,
        "us_per_sample_recording": 1e6 * (both_s - bare) / samples,
    }


def paper_suite(quick: bool = False) -> dict[str, Any]:
    """Wall time of the paper suite on all cores, and the cost of one control period."""
    profile = paper.load_profile("literal")
    per_law = {}
    for law in paper.CONTROLLERS:
        scenario = _cgf_60(2.0, f"controller.kind={law}")
        per_law[law] = 1e6 * _best_of(lambda s=scenario: simulate(s)) / scenario.n_samples
    out: dict[str, Any] = {"us_per_control_period": per_law, "workers": os.cpu_count()}
    if not quick:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            paper.run_cells(paper.all_cells(), profile, log_dir=Path(tmp))
            out["suite_wall_s"] = time.perf_counter() - start
        out["suite_runs"] = len(paper.all_cells())
        out["target_s"] = 5.0
    return out


def fractional(quick: bool = False) -> dict[str, Any]:
    sizes = (1_000, 10_000) if quick else (1_000, 10_000, 100_000, 600_000)
    channels = (2,) if quick else (2, 1000)
    return {"rows": bench_fractional.run(sizes, channels)}


def _bare_step(scenario: Scenario) -> tuple[float, float, str]:
    """Wall and CPU seconds per ``mj_step`` of the scenario's plant and integrator (no
    control; each the best of 3), and the integrator's description.

    Each loop starts at the scenario's initial state: MuJoCo's cost depends on the
    active constraints, and q = 0 puts the Jaco outside two joint ranges (about 4× the
    cost of a step at its home pose).
    """
    model = build_model(scenario)
    data = mujoco.MjData(model)
    steps = scenario.n_samples * scenario.substeps
    start_state = initial_state(scenario, make_reference(scenario.reference))
    wall = cpu = float("inf")
    for _ in range(3):
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:] = start_state
        start, start_cpu = time.perf_counter(), time.process_time()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        wall = min(wall, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    return wall / steps, cpu / steps, f"{scenario.integrator}, {scenario.timestep:g} s"


def _jaco(duration: float, *overrides: str) -> Scenario:
    """The shipped jaco/gain50_joint2 scenario shortened to ``duration`` seconds."""
    return _shortened(shipped.path("scenarios", "jaco", "gain50_joint2.yaml"), duration,
                      *overrides)


#: The plants `closed_loop` measures: (scenario of a duration and overrides, what it is,
#: the key of a fault value the batched runs vary).
PLANTS: dict[str, tuple[Callable[..., Scenario], str, str]] = {
    "two_link": (_cgf_60, "cgf_60 (gain faults on both joints)", "faults.0.value"),
    "jaco": (_jaco, "jaco/gain50_joint2 (gain fault on joint_2, MuJoCo nominal model)",
             "faults.0.value"),
}


def _closed_loop_of(plant: str, duration: float) -> dict[str, Any]:
    from fsmc_mj.core.batch import simulate_batch

    make, what, varied = PLANTS[plant]
    bare, bare_cpu, integrator = _bare_step(make(duration))
    per_step, batched = {}, {}
    for law in paper.CONTROLLERS:
        scenario = make(duration, f"controller.kind={law}")
        steps = scenario.n_samples * scenario.substeps
        per_step[law] = _best_of(lambda s=scenario: simulate(s)) / steps
        # The same law in the batched engine: one group of runs, their faults differing.
        runs = [make(duration, f"controller.kind={law}", f"{varied}={0.2 + 0.01 * i}")
                for i in range(BATCH_RUNS)]
        start = time.process_time()
        simulate_batch(runs)
        batched[law] = (time.process_time() - start) / (len(runs) * steps)
    return {
        "scenario": f"{what}, {duration:g} s, {integrator}",
        "bare_us_per_step": 1e6 * bare,
        "us_per_step": {law: 1e6 * v for law, v in per_step.items()},
        "ratio": {law: v / bare for law, v in per_step.items()},
        "bare_cpu_us_per_step": 1e6 * bare_cpu,
        "batched_runs": BATCH_RUNS,
        "batched_cpu_us_per_run_step": {law: 1e6 * v for law, v in batched.items()},
        "batched_ratio": {law: v / bare_cpu for law, v in batched.items()},
    }


def closed_loop(quick: bool = False) -> dict[str, Any]:
    r"""Per-step cost of each law with the fault layer, against the bare ``mj_step`` loop
    of the same plant: the paper's arm (the top-level numbers) and the Jaco (``jaco``).

    .. math::

        \text{ratio} = \frac{t_\text{simulate}}{N\,n_\text{sub}\,t_\text{step}}

    for a run of N control periods of n_sub physics steps, t_step the seconds of one
    bare ``mj_step``.
    """
    duration = 2.0 if quick else 10.0
    return {**_closed_loop_of("two_link", duration), "target_ratio": 3.0,
            "jaco": _closed_loop_of("jaco", duration)}


#: Runs of the batched closed-loop measurement (one batch of the sweep engine).
BATCH_RUNS = 64


def _grid_sweep(directory: Path, duration: float, sizes: tuple[int, int, int]) -> Path:
    """A sweep file over both fault gains and the FSMC surface gain C."""
    f1, f2, c = sizes
    path = directory / f"bench-{f1}x{f2}x{c}.yaml"
    return write_atomic(path, (
        f"base: {paper.paper_dir() / 'cgf_60.yaml'}\n"
        f"overrides: {{duration: {duration}, metrics.steady_state_from: {duration / 2}}}\n"
        "axes:\n"
        f"  - {{key: faults.0.value, range: {{start: 0.2, stop: 1.0, num: {f1}}}}}\n"
        f"  - {{key: faults.1.value, range: {{start: 0.2, stop: 1.0, num: {f2}}}}}\n"
        f"  - {{key: controller.C, range: {{start: 10.0, stop: 30.0, num: {c}}}}}\n"))


def sweep_throughput(quick: bool = False) -> dict[str, Any]:
    r"""Runs/s and sim-steps/s of a sweep, and the fraction of cores × bare rate.

    .. math::

        \text{efficiency} = \frac{R\,N\,n_\text{sub} / t_\text{wall}}
                                 {n_\text{cores} / t_\text{bare}}

    for R runs of N control periods of n_sub steps, t_bare the seconds of one bare step.
    """
    from fsmc_mj.sweep import load_sweep, run_sweep

    duration, sizes, subset = (1.0, (4, 5, 2), (4, 5, 2)) if quick else (
        10.0, (10, 10, 10), (10, 10, 1))
    bare, bare_cpu, integrator = _bare_step(_cgf_60(min(duration, 2.0)))
    cores = os.cpu_count() or 1
    out: dict[str, Any] = {"cores": cores, "bare_us_per_step": 1e6 * bare,
                           "bare_cpu_us_per_step": 1e6 * bare_cpu,
                           "load_average_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        for engine, grid in (("batch", sizes), ("single", subset)):
            path = _grid_sweep(Path(tmp), duration, grid)
            sweep = load_sweep(path)
            first = _cgf_60(duration)
            steps = len(sweep.points) * first.n_samples * first.substeps
            start, cpu = time.perf_counter(), _cpu_seconds()
            run_sweep(path, out_dir=Path(tmp) / engine, engine=engine)
            wall, cpu = time.perf_counter() - start, _cpu_seconds() - cpu
            out[engine] = {
                "sweep": f"{len(sweep.points)} FSMC runs of {duration:g} s ({integrator})",
                "runs": len(sweep.points), "wall_s": wall, "cpu_s": cpu,
                "runs_per_s": len(sweep.points) / wall, "sim_steps_per_s": steps / wall,
                "efficiency": steps / wall / (cores / bare),
                # What the efficiency would be on cores not shared with other work.
                "cpu_efficiency": steps / cpu * bare_cpu,
            }
    out["load_average_after"] = os.getloadavg()[0]
    out["efficiency"] = out["batch"]["efficiency"]
    out["speedup_over_single"] = out["batch"]["runs_per_s"] / out["single"]["runs_per_s"]
    out["target_efficiency"] = 0.5
    return out


def _cpu_seconds() -> float:
    """CPU seconds of this process and its finished children (the sweep's workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def contract(results: dict[str, Any]) -> dict[str, Any]:
    """The top-level ``--json`` summary keys, from the sections that were run."""
    out: dict[str, Any] = {}
    if "closed_loop" in results:
        out["closed_loop_ratio"] = results["closed_loop"]["ratio"]
        out["closed_loop_ratio_jaco"] = results["closed_loop"]["jaco"]["ratio"]
    if "recording" in results:
        out["recorder_overhead"] = results["recording"]["ratio_mcap_rrd"]
    if "sweep" in results:
        out["sweep_efficiency"] = results["sweep"]["efficiency"]
    if "suite_wall_s" in results.get("paper", {}):
        out["paper_suite_s"] = results["paper"]["suite_wall_s"]
    if "fractional" in results:
        soe = {r["n"]: r["us_per_step"] for r in results["fractional"]["rows"]
               if r["method"] == "soe" and r["channels"] == 2}
        out["fractional_flatness"] = soe[max(soe)] / soe[min(soe)]
        out["fractional_flatness_n"] = [min(soe), max(soe)]
    return out


def run(what: str = "all", quick: bool = False) -> dict[str, Any]:
    """Run one section (or ``all``) and return its numbers, with the `contract` keys."""
    chosen = SECTIONS if what == "all" else (what,)
    unknown = [w for w in chosen if w not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown benchmark {unknown[0]!r} (expected one of "
                         f"{', '.join(SECTIONS)}, all)")
    functions = {"fractional": fractional, "recording": recording, "paper": paper_suite,
                 "closed_loop": closed_loop, "sweep": sweep_throughput}
    results = {name: functions[name](quick) for name in chosen}
    return {**results, **contract(results)}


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
                  f"(x{r['ratio_mcap_rrd']:.2f}; target x{r['target_ratio']}), "
                  f"+MCAP --ros2 {r['mcap_ros2_s']:.3f} s (x{r['ratio_mcap_ros2']:.2f})",
                  f"  median of the {r['rounds']} rounds' ratios, MCAP+RRD: "
                  f"x{r['ratio_mcap_rrd_median']:.2f}",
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
    if "closed_loop" in results:
        c = results["closed_loop"]
        for plant, target in ((c, f" (target x{c['target_ratio']:g})"), (c["jaco"], "")):
            laws = ", ".join(f"{k} {v:.1f} µs (x{plant['ratio'][k]:.2f})"
                             for k, v in plant["us_per_step"].items())
            batched = ", ".join(f"{k} {v:.1f} µs (x{plant['batched_ratio'][k]:.2f})"
                                for k, v in plant["batched_cpu_us_per_run_step"].items())
            lines += [f"closed loop — {plant['scenario']}:",
                      f"  one run: bare mj_step {plant['bare_us_per_step']:.2f} µs; "
                      f"{laws}{target}",
                      f"  batched, {plant['batched_runs']} runs, CPU per run-step: bare "
                      f"{plant['bare_cpu_us_per_step']:.2f} µs; {batched}"]
    if "sweep" in results:
        w = results["sweep"]
        for engine in ("batch", "single"):
            e = w[engine]
            lines.append(f"sweep, {engine} engine — {e['sweep']}: {e['wall_s']:.1f} s, "
                         f"{e['runs_per_s']:.2f} runs/s, {e['sim_steps_per_s']:,.0f} "
                         f"sim-steps/s, {e['efficiency']:.0%} of {w['cores']} cores × bare "
                         f"rate ({1e6 / w['bare_us_per_step']:,.0f} steps/s); per CPU "
                         f"second {e['cpu_efficiency']:.0%} of the bare rate")
        lines.append(f"  batch ÷ single: x{w['speedup_over_single']:.2f}; target "
                     f"{w['target_efficiency']:.0%}; load average {w['load_average_before']:.2f}"
                     f" before, {w['load_average_after']:.2f} after")
    return "\n".join(lines)
