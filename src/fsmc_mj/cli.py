"""The ``fsmc-mj`` command line: parse, call, print — no logic of its own.

User mistakes (`UserError`, bad options) print one line on stderr and exit 2.
``run`` exits 1 when a run diverged; a command interrupted by SIGINT, SIGTERM or
SIGHUP exits 128 + the signal's number (130, 143, 129; `fsmc_mj.core.interrupts`).
"""

from __future__ import annotations

import os
import sys
import warnings
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from fsmc_mj.core import interrupts
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import json_text
from fsmc_mj.core.metrics import format_value

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="MuJoCo testbench for fault-tolerant control of robot arms under actuator faults.",
)
console = Console(width=max(Console().width, 110))

DEFAULT_OUT = Path("logs")
ROS2_HELP = ("Write all-ROS 2 MCAP logs (profile ros2, every channel CDR) for ROS 2 tools "
             "such as rosbags.")
SCENARIOS_HELP = "Scenario YAML files, or names of shipped ones (paper/cgf_40; fsmc-mj list)."
#: Metrics shown in the run table, with their column headers.
SUMMARY_METRICS = {
    "max_steady_error": "max |e| steady (rad)",
    "rmse": "rmse (rad)",
    "settling_time": "settling (s)",
    "tv_per_s": "TV(τ)/s (N·m/s)",
}


def _version(value: bool) -> None:
    if value:
        from fsmc_mj.core.provenance import version

        print(f"fsmc-mj {version()}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """The options before the command (the app's help is the Typer's)."""


def _output_dir(out: Path | None, default: Path = DEFAULT_OUT) -> Path:
    """The output directory (``default`` under logs/ when not given), created with its
    parents if missing and checked writable (`fsmc_mj.core.io.output_dir`)."""
    from fsmc_mj.core.io import output_dir

    return output_dir(default if out is None else out)


class RerunMode(StrEnum):
    save = "save"
    connect = "connect"
    spawn = "spawn"


DEFAULT_RERUN_URL = "rerun+http://127.0.0.1:9876/proxy"


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _require_display(option: str, instead: str) -> None:
    """A `UserError` naming ``option`` (and the options to use ``instead``) unless a
    display exists to spawn a viewer on: refused before any work, not run headless."""
    if not _has_display():
        raise UserError(f"{option} needs a display (DISPLAY or WAYLAND_DISPLAY); use {instead}")


def _spawn_viewer() -> None:
    """Start a Rerun viewer (`_require_display` checked that it can show)."""
    import rerun as rr

    rr.spawn(connect=False)


def _rerun_recorders(mode: RerunMode | None, url: str, mcap_path) -> list:
    """The Rerun recorder for ``--rerun``, if any (``mcap_path()`` names the .rrd)."""
    if mode is None:
        return []
    from fsmc_mj.recorders.rerun_rec import RerunRecorder

    if mode is RerunMode.save:
        return [RerunRecorder(rrd_path=lambda: mcap_path().with_suffix(".rrd"))]
    if mode is RerunMode.spawn:
        _spawn_viewer()
    return [RerunRecorder(connect=url)]


def _load_all(paths: list[Path], overrides: list[str]):
    """Validate every scenario (and build its plant and controller) before running any."""
    from fsmc_mj.core.scenario import load_scenario
    from fsmc_mj.core.sim import prepare

    scenarios = [load_scenario(p, overrides) for p in paths]
    for scenario in scenarios:
        prepare(scenario)
    return scenarios


@app.command()
def run(
    scenarios: Annotated[list[Path], typer.Argument(help=SCENARIOS_HELP)],
    out: Annotated[Path | None, typer.Option(help="Log directory (default logs/).")] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override a key, e.g. --set controller.alpha=0.7."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print results as JSON.")] = False,
    rerun: Annotated[
        RerunMode | None,
        typer.Option(help="Also send each run to Rerun: save NAME.rrd beside the log, "
                     "connect to a viewer at --rerun-url, or spawn a viewer."),
    ] = None,
    rerun_url: Annotated[str, typer.Option(help="Viewer gRPC URL for --rerun connect.")] = (
        DEFAULT_RERUN_URL),
    ros2: Annotated[bool, typer.Option("--ros2", help=ROS2_HELP)] = False,
) -> None:
    """Run scenarios, write one MCAP log each, print their metrics."""
    from fsmc_mj.core.sim import simulate
    from fsmc_mj.recorders.mcap_log import McapRecorder

    loaded = _load_all(scenarios, set_ or [])
    if rerun is RerunMode.spawn:
        _require_display("--rerun spawn", "--rerun save or --rerun connect")
    if rerun is RerunMode.connect:
        from fsmc_mj.recorders.rerun_rec import check_viewer

        check_viewer(rerun_url, "--rerun-url")
    out_dir = _output_dir(out)
    rows = []
    for scenario in loaded:
        recorder = McapRecorder(out_dir, ros2=ros2)
        sinks = [recorder, *_rerun_recorders(rerun, rerun_url, lambda r=recorder: r.path)]
        try:
            result = simulate(scenario, recorders=sinks, keep=False)
        except OSError as exc:
            # A full disk or a vanished directory mid-run: one line, exit 2. Logs of the
            # runs before are finished; this run's flushed chunks stay in its .part.
            part = recorder.path.with_name(recorder.path.name + ".part") if recorder.path else None
            kept = part is not None and part.exists()
            raise UserError(
                f"cannot write the log of {scenario.name!r}: {exc.strerror or exc}"
                + (" (the .part is kept for `fsmc-mj recover`)" if kept else ""),
                file=str(exc.filename or (part if kept else out_dir)),
            ) from None
        rows.append({
            "scenario": scenario.name,
            "status": result.status,
            "status_time": result.status_time,
            "status_reason": result.status_reason,
            "log": str(recorder.path),
            "metrics": result.metrics,
        })
        if result.status == "interrupted":
            break
    if as_json:
        print(json_text(rows), end="")
    else:
        table = Table(title="fsmc-mj run")
        for col in ("scenario", "status", "joint", *SUMMARY_METRICS.values()):
            table.add_column(col)
        for scenario, row in zip(loaded, rows, strict=False):  # rows end at an interrupt
            status = row["status"]
            if row["status_time"] is not None:
                status += f" at {row['status_time']:.4g} s"
            for j in scenario.joint_names:
                m = row["metrics"][j]
                table.add_row(row["scenario"], status, j,
                              *(format_value(m[k]) for k in SUMMARY_METRICS))
        console.print(table)
        for row in rows:
            console.print(f"log: {row['log']}")
            if rerun is RerunMode.save:
                console.print(f"rrd: {Path(row['log']).with_suffix('.rrd')}")
    statuses = {row["status"] for row in rows}
    if "interrupted" in statuses:
        raise typer.Exit(128 + interrupts.signal_for(rows[-1]["status_reason"]))
    if "diverged" in statuses:
        raise typer.Exit(1)


@app.command()
def validate(
    scenarios: Annotated[list[Path], typer.Argument(help=SCENARIOS_HELP)],
    set_: Annotated[list[str] | None, typer.Option("--set", help="Override a key.")] = None,
) -> None:
    """Check scenario files without running them; every bad file gets its line."""
    bad = 0
    for path in scenarios:
        try:
            (scenario,) = _load_all([path], set_ or [])
        except UserError as exc:
            print(f"fsmc-mj: error: {exc}", file=sys.stderr)
            bad += 1
            continue
        console.print(f"ok: {scenario.source_path} ({scenario.name})")
    if bad:
        raise typer.Exit(2)


@app.command("model-check")
def model_check(
    states: Annotated[int, typer.Option(min=1, help="Random states to compare.")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed of the random states.")] = 0,
    tolerance: Annotated[float, typer.Option(help="Largest accepted difference.")] = 1e-9,
    gravity: Annotated[str, typer.Option(
        help="Gravity convention of the plant: eq7 (as printed), template (sign reversed) "
             "or off (none).")] = "eq7",
) -> None:
    """Compare MuJoCo's M, Coriolis and gravity with the paper's eq. (8)."""
    from fsmc_mj.core.arm import default_model_path
    from fsmc_mj.core.plant import check_convention

    path = default_model_path()
    result = check_convention(gravity, states=states, seed=seed)
    console.print(f"model: {path} (gravity convention {gravity})")
    console.print(f"states compared: {result.states}")
    console.print(f"max |M_mujoco - M_eq8|        = {result.mass_matrix:.3e}")
    console.print(f"max |C_mujoco - B(q,qd) qd|   = {result.coriolis:.3e}")
    console.print(f"max |G_mujoco - G_eq8|        = {result.gravity:.3e}")
    ok = result.worst <= tolerance
    console.print(f"{'PASS' if ok else 'FAIL'}: largest difference {result.worst:.3e} "
                  f"(tolerance {tolerance:g})")
    if not ok:
        raise typer.Exit(1)


def _progress(desc: str):
    """A tqdm progress bar over an iterable of known length (stderr, disabled if not a tty)
    of runs (paper cells or sweep rows). An interrupted run stops the command, with its
    signal."""
    from tqdm import tqdm

    def wrap(items, total):
        for item in tqdm(items, total=total, desc=desc, unit="run", disable=None):
            status, reason = ((item["status"], item["status_reason"]) if isinstance(item, dict)
                              else (item.result.status, item.result.status_reason))
            if status == "interrupted":
                raise interrupts.Interrupted(interrupts.signal_for(reason))
            yield item

    return wrap


def _print_report(report: dict[str, Any]) -> None:
    from fsmc_mj.paper import HARDWARE_METRICS, TABLE_HEADER, hardware_rows, table_rows

    titles = {
        "table1": f"Table 1 — max steady-state error (rad) [{report['metric']['table1']}]",
        "table2": f"Table 2 — time to the 5 % band (s) [{report['metric']['table2']}]",
    }
    for table, title in titles.items():
        t = Table(title=f"{title} — profile {report['profile']}")
        for col in TABLE_HEADER:
            t.add_column(col, justify="right" if col in ("paper", "ours", "ours/paper") else "left")
        for row in table_rows(report, table):
            t.add_row(*row)
        console.print(t)
    t = Table(title="Hardware extremes (Figs. 6, 7 analog): torque ripple")
    for col in ("case", "law", "joint", *HARDWARE_METRICS):
        t.add_column(col)
    for row in hardware_rows(report):
        t.add_row(*row)
    console.print(t)
    t = Table(title="The paper's claims")
    t.add_column("claim")
    t.add_column("held")
    for name, held in report["claims"].items():
        t.add_row(report["claim_texts"][name], "held" if held else "NOT HELD")
    console.print(t)


@app.command()
def paper(
    profile: Annotated[str, typer.Option(help="literal | calibrated | template, or the "
                                         "path of a profile file (calibrate --out).")] = (
        "literal"),
    out: Annotated[Path | None, typer.Option(help="Report directory "
                                             "(default logs/paper-PROFILE); its mcap/ "
                                             "must be one paper wrote, or absent.")] = None,
    json_file: Annotated[Path | None, typer.Option("--json", help="Also write the report "
                                                   "JSON here.")] = None,
    check: Annotated[bool, typer.Option("--check", help="Exit 1 unless the report meets "
                                        "scenarios/paper/check/expected.yaml.")] = False,
    workers: Annotated[int | None, typer.Option(min=1, help="Parallel runs "
                                                "(default: all cores).")] = None,
    figures: Annotated[bool, typer.Option(help="Write the PNG figures (--no-figures: "
                                          "remove those of a previous run).")] = True,
    study: Annotated[str | None, typer.Option(help="Instead of the tables: 'sensitivity' "
                                              "(each reading flipped), 'timestep' or "
                                              "'finestep' (1e-4, 1e-5 s RK4).")] = None,
    reading: Annotated[str | None, typer.Option(help="Fault-model reading instead of the "
                                                "profile's (paper_text, rho_model, ...; "
                                                "docs/reproduction.md).")] = None,
    compare_readings: Annotated[bool, typer.Option(
        "--compare-readings", help="Instead of the tables: every Table 1/2 cell under each "
        "fault-model reading, ranked by distance to the paper (written to readings-PROFILE.md "
        "in --out, default logs/; in a source checkout also into docs/reproduction.md).")
    ] = False,
    ros2: Annotated[bool, typer.Option("--ros2", help=ROS2_HELP)] = False,
) -> None:
    """Run the paper's experiments and print them beside the paper's numbers."""
    from fsmc_mj import paper as paper_mod
    from fsmc_mj.core.io import distinct, output_file, write_atomic, writing

    # Options that cannot go together are refused before any work.
    if study is not None and compare_readings:
        raise UserError("--study and --compare-readings: give one of them")
    mode = "--study" if study is not None else "--compare-readings" if compare_readings else None
    if mode and (json_file is not None or check):
        raise UserError(f"{'--json' if json_file is not None else '--check'} is for the "
                        f"tables, not for {mode}")
    prof = paper_mod.load_profile(profile)
    if reading is not None:
        prof = prof.model_copy(update={"reading": paper_mod.reading_named(reading)})
    expected = paper_mod.load_expected()
    if compare_readings:
        _compare_readings(prof, expected, out, workers)
        return
    if study is not None:
        _study(study, prof, expected, out, workers)
        return
    out = DEFAULT_OUT / f"paper-{prof.name}" if out is None else out
    if json_file is not None:
        if Path(os.path.realpath(json_file)).is_relative_to(os.path.realpath(out / "mcap")):
            raise UserError("--json is inside the log folder the run replaces",
                            file=str(json_file))
        reports = paper_mod.REPORT_FILES + paper_mod.FIGURE_FILES
        distinct({}, {**{name: out / name for name in reports}, "--json": json_file})
        json_file = output_file(json_file)
    out = _output_dir(out)
    with writing("the paper report", out):
        runs = paper_mod.run_replacing_logs(paper_mod.all_cells(), prof, out / "mcap",
                                            workers=workers, ros2=ros2,
                                            progress=_progress(f"paper ({prof.name})"))
        report = paper_mod.build_report(prof, runs, expected)
        failures = paper_mod.check(report, expected) if check else None
        paper_mod.write_outputs(report, out, failures)
        if json_file is not None:
            write_atomic(json_file, json_text(report))
        if not figures:
            paper_mod.remove_figures(out)
        else:
            from fsmc_mj.core.scenario import load_scenario
            from fsmc_mj.paper.figures import write_figures

            first = load_scenario(paper_mod.paper_dir() / "cgf_60.yaml")
            write_figures(runs, out, first.steady_state_from, first.metrics.band)
    _print_report(report)
    also = "report.json, cells.csv, figures, mcap/" if figures else "report.json, cells.csv, mcap/"
    console.print(f"report: {out / 'report.md'} (and {also})")
    if failures:
        console.print(f"[bold red]check failed[/]: {len(failures)} problem(s)")
        for failure in failures:
            console.print(f"  - {failure}")
        raise typer.Exit(1)
    if check:
        console.print("[bold green]check passed[/]")


def _study(kind: str, prof, expected, out: Path | None, workers: int | None) -> None:
    from fsmc_mj import paper as paper_mod
    from fsmc_mj.core.io import write_atomic
    from fsmc_mj.paper import sensitivity

    if kind not in sensitivity.STUDIES:
        raise UserError(f"--study: unknown study {kind!r} "
                        f"(expected one of {', '.join(sensitivity.STUDIES)})")
    out = _output_dir(out)
    text = sensitivity.markdown(kind, sensitivity.study(kind, prof, expected, workers))
    label = paper_mod.profile_label(prof)
    text = f"Profile `{prof.name}`, reading `{paper_mod.reading_name(prof.reading)}`.\n\n{text}"
    path = write_atomic(out / f"{kind}-{label}.md", text)
    # Into docs/reproduction.md too, where it has a generated section for this study.
    docs = paper_mod.write_profile_section(prof, f"{kind}-{label}", text)
    print(text)
    console.print(f"written: {path}" + (f" and {docs}" if docs else ""))


def _compare_readings(prof, expected, out: Path | None, workers: int | None) -> None:
    from fsmc_mj import paper as paper_mod
    from fsmc_mj.core.io import write_atomic
    from fsmc_mj.paper import sensitivity

    out = _output_dir(out)
    results = sensitivity.compare_readings(prof, expected, workers)
    text = sensitivity.readings_markdown(prof, results, expected)
    path = write_atomic(out / f"readings-{prof.name}.md", text)
    docs = paper_mod.write_profile_section(prof, f"readings-{prof.name}", text)
    print(text)
    best, dist = sensitivity.ranking(results, expected)[0]
    console.print(f"closest reading for profile {prof.name}: {best} (×{dist:.3g})")
    console.print(f"written: {path}" + (f" and {docs}" if docs else ""))


@app.command()
def sweep(
    sweep_file: Annotated[Path, typer.Argument(
        help="A sweep YAML file (docs/sweeps.md), or a shipped sweep's name "
        "(sweeps/cgf_fsmc_alpha).")],
    workers: Annotated[int | None, typer.Option(min=1, help="Parallel runs "
                                                "(default: all cores).")] = None,
    out: Annotated[Path | None, typer.Option(help="Table directory "
                                             "(default logs/sweep-STEM).")] = None,
    logs: Annotated[bool, typer.Option("--logs", help="Keep each run's MCAP log.")] = False,
    plot: Annotated[bool, typer.Option("--plot", help="Draw a metric over the axes.")] = False,
    metric: Annotated[str | None, typer.Option(
        help="Metric to plot (default: the first joint's max_steady_error).")] = None,
    engine: Annotated[str, typer.Option(help="batch (runs in lockstep) | single (each "
                                        "run alone); same table.")] = "batch",
    executor: Annotated[str, typer.Option(help="local (process pool) | ray (RAY_ADDRESS "
                                          "or a local Ray instance).")] = "local",
    ros2: Annotated[bool, typer.Option("--ros2", help="With --logs: " + ROS2_HELP)] = False,
) -> None:
    """Run a grid or Monte-Carlo sweep into one resumable table (CSV, Parquet)."""
    from fsmc_mj import sweep as sweep_mod

    sweep_mod.check_options(engine, executor, logs, ros2)
    loaded = sweep_mod.load_sweep(sweep_file)  # validate before creating anything
    if plot:
        sweep_mod.check_plot(loaded, metric)
    out = _output_dir(out, DEFAULT_OUT / f"sweep-{sweep_file.stem}")
    table = sweep_mod.run_sweep(loaded, workers=workers, out_dir=out, logs=logs,
                                progress=_progress("sweep"), engine=engine,
                                executor=executor, ros2=ros2)
    console.print(f"table: {table}")
    if plot:
        console.print(f"plot: {sweep_mod.plot_sweep(table, out / 'sweep.png', metric=metric)}")
    statuses = {row["status"] for row in sweep_mod.read_table(table)[1]}
    if statuses - {"ok"}:
        console.print(f"runs not ok: {', '.join(sorted(statuses - {'ok'}))}")
        raise typer.Exit(1)


@app.command()
def benchmark(
    suite_file: Annotated[Path, typer.Argument(
        help="A suite YAML file (docs/benchmark.md), e.g. benchmarks/suites/quick.yaml.")],
    out: Annotated[Path | None, typer.Option(help="Report directory "
                                             "(default logs/benchmark-STEM).")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="Parallel runs "
                                                "(default: all cores).")] = None,
    executor: Annotated[str, typer.Option(help="local (process pool) | ray (RAY_ADDRESS "
                                          "or a local Ray instance).")] = "local",
    quick: Annotated[bool, typer.Option("--quick", help="Only the suite's first three "
                                        "seeds (a smoke run).")] = False,
    tune: Annotated[bool, typer.Option("--tune", help="Tune every controller first, with "
                                       "the suite's equal tuning budget.")] = False,
) -> None:
    """Run a fault suite: every controller × scenario × seed, statistics and a report."""
    from fsmc_mj import benchmark as bench_mod
    from fsmc_mj import sweep as sweep_mod
    from fsmc_mj.benchmark import tune as tune_mod

    sweep_mod.check_options("batch", executor)
    suite = bench_mod.load_suite(suite_file, quick=quick)  # validate before creating anything
    if tune and suite.spec.tuning is None:
        raise UserError("--tune needs a tuning: section in the suite", file=str(suite_file))
    out = _output_dir(out, DEFAULT_OUT / f"benchmark-{suite_file.stem}")
    if tune:
        tuned = tune_mod.tune(suite, out, workers=workers, executor=executor,
                              progress=_progress("tuning"))
        suite = bench_mod.load_suite(suite_file, quick=quick, controllers=tuned)
        console.print(f"tuned: {out / 'tuned.yaml'}")
    try:
        report = bench_mod.run_benchmark(suite, out, workers=workers, executor=executor,
                                         progress=_progress("benchmark"))
    except KeyboardInterrupt:  # exits 128 + the signal (`main`)
        print(f"fsmc-mj: interrupted: the finished runs are kept in {out / 'runs.csv'}; "
              "run again to resume (no report written)", file=sys.stderr)
        raise
    console.print(f"report: {report}")
    console.print(f"table: {out / 'results.csv'}")


@app.command()
def calibrate(
    trials: Annotated[int, typer.Option(min=1, help="Optuna trials.")] = 60,
    seed: Annotated[int, typer.Option(help="Sampler seed.")] = 0,
    workers: Annotated[int | None, typer.Option(min=1, help="Parallel runs per trial.")] = None,
    out: Annotated[Path | None, typer.Option(help="Profile file to write (a name ending "
                                             "in .yaml or .yml), or a folder to write "
                                             "calibrated.yaml into (an existing folder or "
                                             "any other name, created with its parents; "
                                             "default logs/); `fsmc-mj paper --profile "
                                             "FILE` runs it.")] = None,
    reading: Annotated[str, typer.Option(help="Fault-model reading the fit runs under "
                                         "(docs/reproduction.md).")] = "paper_text",
) -> None:
    """Fit the values the paper omits to its Tables 1 and 2 (the calibrated profile)."""
    from tqdm import tqdm

    from fsmc_mj.core.io import output_file
    from fsmc_mj.paper import calibrate as calibrate_mod
    from fsmc_mj.paper import reading_named

    fault_reading = reading_named(reading)
    # --out is a folder for calibrated.yaml (default logs/) when it is one or its name
    # does not end in .yaml/.yml; else the profile file.
    is_file = out is not None and not out.is_dir() and out.suffix in (".yaml", ".yml")
    folder, name = (out.parent, out.name) if is_file else (out, "calibrated.yaml")
    path = output_file(_output_dir(folder) / name)
    package = Path(__file__).resolve().parent
    if path.resolve().is_relative_to(package):
        # The shipped profile is what `paper --profile calibrated --check` checks.
        raise UserError("will not write into the installed package", file=str(path))
    with tqdm(total=trials, desc="calibrate", unit="trial", disable=None) as bar:
        def tick(study, trial):
            bar.update(1)
            bar.set_postfix(best=f"{study.best_value:.4g}")

        try:
            profile = calibrate_mod.calibrate(trials=trials, seed=seed, workers=workers,
                                              progress=tick, reading=fault_reading)
        except KeyboardInterrupt:  # exits 128 + the signal (`main`)
            bar.close()
            print(f"fsmc-mj: interrupted: no profile written to {path}",
                  file=sys.stderr)
            raise
    calibrate_mod.write_profile(profile, path)
    console.print(f"fit objective {profile.fit['fit_objective']:.4g}, held-out "
                  f"{profile.fit['held_out_objective']:.4g}")
    for key, value in profile.fit["best_values"].items():
        console.print(f"  {key} = {value:.6g}")
    console.print(f"written: {path}")


@app.command("list")
def list_() -> None:
    """Print every shipped scenario, sweep and profile by name, with its description."""
    from fsmc_mj.core import shipped
    from fsmc_mj.paper import load_profile

    table = Table(title="shipped (fsmc-mj run NAME, sweep NAME, paper --profile NAME)")
    for col in ("kind", "name", "description"):
        table.add_column(col)
    for kind in shipped.FOLDERS:
        if kind == "profile":  # the one profile without a file
            table.add_row(kind, "literal", load_profile("literal").description)
        for entry in shipped.entries(kind):
            table.add_row(entry.kind, entry.name, entry.description)
    console.print(table)


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(help="An MCAP log written by fsmc-mj.")],
    save: Annotated[Path | None, typer.Option(help="Write the recording to this .rrd.")] = None,
    connect: Annotated[str | None, typer.Option(help="Stream to a viewer at this gRPC "
                                                "URL.")] = None,
    spawn: Annotated[bool, typer.Option("--spawn", help="Start a viewer (needs a "
                                        "display).")] = False,
    ros2: Annotated[Path | None, typer.Option(help="Also write the log again here as an "
                                              "all-ROS 2 MCAP (for rosbags and other ROS 2 "
                                              "tools).")] = None,
) -> None:
    """Turn an MCAP log into the Rerun recording and blueprint of the live run, or into
    an all-ROS 2 MCAP (--ros2 OUT.mcap)."""
    from fsmc_mj.core.io import distinct, output_file, writing
    from fsmc_mj.recorders.mcap_log import log_summary
    from fsmc_mj.recorders.rerun_rec import check_viewer
    from fsmc_mj.recorders.rerun_rec import replay as replay_log

    log_summary(log)  # a log it can read, before anything is written or started
    if save is None and connect is None and not spawn and ros2 is None:
        raise UserError("replay needs --save OUT.rrd, --connect URL, --spawn or "
                        "--ros2 OUT.mcap", file=str(log))
    if spawn:
        _require_display("--spawn", "--save OUT.rrd or --connect URL")
    if connect is not None:
        check_viewer(connect, "--connect")
    outputs = {option: output_file(path) for option, path in (("--save", save),
                                                               ("--ros2", ros2)) if path}
    distinct({"the log it reads": log}, outputs)
    save = outputs.get("--save")
    if ros2 is not None:
        _convert_to_ros2(log, outputs["--ros2"])
    if spawn:
        _spawn_viewer()
        connect = connect or DEFAULT_RERUN_URL
    if save is None and connect is None:
        return
    with writing("the recording", save or log):
        replay_log(log, rrd_path=save, connect=connect)
    if save is not None:
        console.print(f"rrd: {save}")


@app.command()
def bench(
    what: Annotated[str, typer.Argument(help="fractional | recording | paper | closed_loop "
                                        "| sweep | all")] = "all",
    json_file: Annotated[Path | None, typer.Option("--json", help="Write the results "
                                                   "here.")] = None,
    quick: Annotated[bool, typer.Option(help="Smaller sizes (a smoke run).")] = False,
) -> None:
    """Measure: fractional operators, recording, paper suite, closed loop, sweep throughput."""
    from fsmc_mj.core.io import output_file, write_atomic
    from fsmc_mj.tools import bench as bench_mod

    if json_file is not None:
        json_file = output_file(json_file)
    try:
        results = bench_mod.run(what, quick=quick)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    console.print(bench_mod.format_results(results))
    if json_file is not None:
        write_atomic(json_file, json_text(results))


def _convert_to_ros2(log: Path, out: Path) -> None:
    """``replay --ros2``: write ``log`` again as an all-ROS 2 MCAP ``out`` (a path
    checked by `fsmc_mj.core.io.output_file` and `fsmc_mj.core.io.distinct`)."""
    from fsmc_mj.core.io import writing
    from fsmc_mj.recorders.mcap_log import convert_log

    with writing("the ROS 2 log", out):
        convert_log(log, out)
    console.print(f"ros2: {out}")


@app.command()
def info(
    log: Annotated[Path, typer.Argument(help="An MCAP log written by fsmc-mj.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Summarise a log: scenario, status, channels, sample count, metrics."""
    from fsmc_mj.recorders.mcap_log import log_summary

    summary = log_summary(log)
    if as_json:
        print(json_text(summary), end="")
        return

    def plain(line: str) -> None:
        console.print(line, markup=False, highlight=False)  # a reason may hold [brackets]

    status = summary["status"]
    if summary.get("status_time") is not None:
        status += f" at {summary['status_time']:.4g} s ({summary['status_reason']})"
    plain(f"log:       {log}")
    plain(f"scenario:  {summary['scenario']}")
    plain(f"status:    {status}")
    plain(f"samples:   {summary['sample_count']} over {summary['duration']:.4g} s")
    plain(f"versions:  fsmc_mj {summary['run'].get('fsmc_mj_version')}, "
          f"mujoco {summary['run'].get('mujoco_version')}, "
          f"commit {summary['run'].get('git_commit')}")
    plain(f"attached:  {', '.join(summary['attachments'])}")
    for label in summary["faults"]:
        plain(f"fault:     {label}")
    channels = Table(title="channels")
    channels.add_column("topic")
    channels.add_column("messages", justify="right")
    for topic, count in summary["channels"].items():
        channels.add_row(topic, str(count))
    console.print(channels)
    metrics = summary.get("metrics") or {}
    joints = [j for j in summary["joints"] if j in metrics]
    if joints:
        table = Table(title="metrics")
        table.add_column("metric")
        for j in joints:
            table.add_column(j, justify="right")
        for key in metrics[joints[0]]:
            table.add_row(key, *(format_value(float(metrics[j][key])) for j in joints))
        console.print(table)
    if "diagnosis" in metrics:
        _print_diagnosis(metrics["diagnosis"], summary["faults"], summary["joints"])


#: The columns of `info`'s diagnosis table: a fault's score and its heading.
_DIAGNOSIS_COLUMNS = {"observable": "observable", "detected": "detected",
                      "missed": "missed", "delay": "delay (s)", "isolated": "isolated",
                      "rho_error": "ρ̂ error", "offset_error": "T̂_off error (N·m)"}


def _print_diagnosis(scores: dict[str, Any], labels: list[str], joints: list[str]) -> None:
    """The diagnosis scores of a log (`fsmc_mj.core.metrics.Scores`): one row per fault,
    the isolated joint by its name."""
    table = Table(title="diagnosis")
    table.add_column("fault")
    for heading in _DIAGNOSIS_COLUMNS.values():
        table.add_column(heading, justify="right")
    for key, score in scores.items():
        if isinstance(score, dict):
            index = int(key.removeprefix("fault"))
            label = labels[index] if index < len(labels) else key
            isolated = score["isolated"]
            named = {**score, "isolated": None if isolated != isolated  # NaN: no alarm
                     else joints[int(isolated) - 1]}
            table.add_row(label, *(format_value(named[c]) for c in _DIAGNOSIS_COLUMNS))
    console.print(table)
    console.print(f"false alarms: {scores['false_alarms']} "
                  f"({format_value(scores['false_alarms_per_s'])} per s)")


@app.command()
def recover(
    part: Annotated[Path, typer.Argument(help="A .mcap.part left by a killed run.")],
) -> None:
    """Write a valid log from every complete chunk of a truncated ``.part`` file."""
    from fsmc_mj.core.io import writing
    from fsmc_mj.recorders.mcap_log import recover as recover_log

    with writing("the recovered log", part.parent):
        out = recover_log(part)
    console.print(f"recovered: {out}")


def _warning_line(message: Warning | str, category: type[Warning], filename: str,
                  lineno: int, file: Any = None, line: str | None = None) -> None:
    """A Python warning as one line on stderr, like an error (no file, line or source)."""
    print(f"fsmc-mj: warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``fsmc-mj`` console script."""
    warnings.showwarning = _warning_line
    # Rerun's Rust logger (set up when rerun is imported) prints its own lines for what the
    # CLI reports in one (a failed .rrd write, an unreachable viewer); a RUST_LOG set wins.
    os.environ.setdefault("RUST_LOG", "off")
    if not (sys.argv[1:] if argv is None else argv):
        argv = ["--help"]  # no arguments: the help, and exit 0
    try:
        # Without standalone mode click returns the exit code instead of exiting.
        with interrupts.handled():
            code = app(args=argv, standalone_mode=False)
        if code == 130:  # typer's for any KeyboardInterrupt: name the signal's own
            code = 128 + interrupts.last_signal()
    except UserError as exc:
        print(f"fsmc-mj: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except (typer.Abort, KeyboardInterrupt):  # also a signal before the command started
        print("fsmc-mj: interrupted", file=sys.stderr)
        sys.exit(128 + interrupts.last_signal())
    except typer.TyperException as exc:  # usage errors: bad option, missing argument
        print(f"fsmc-mj: error: {' '.join(exc.format_message().split())}", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:
        if not _interrupted(exc):
            raise
        # A signal inside an extension module's import comes out as its ImportError.
        print("fsmc-mj: interrupted", file=sys.stderr)
        sys.exit(128 + interrupts.last_signal())
    sys.exit(code if isinstance(code, int) else 0)


def _interrupted(exc: BaseException | None) -> bool:
    """Whether a signal (a `KeyboardInterrupt`) is the cause of ``exc``, at any depth."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


if __name__ == "__main__":
    main()
