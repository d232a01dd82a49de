"""The ``fsmc-mj`` command line: parse, call, print — no logic of its own.

User mistakes (`UserError`, bad options) print one line on stderr and exit 2.
``run`` exits 1 when a run diverged and 130 when interrupted.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from fsmc_mj.errors import UserError
from fsmc_mj.plant import JOINT_NAMES

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="MuJoCo testbench for actuator fault-tolerant control of a two-link arm.",
)
console = Console(width=max(Console().width, 110))

DEFAULT_OUT = Path("logs")
#: Metrics shown in the run table, with their column headers.
SUMMARY_METRICS = {
    "max_steady_error": "max |e| steady (rad)",
    "rmse": "rmse (rad)",
    "settling_time": "settling (s)",
    "tv_per_s": "TV(τ)/s (N·m/s)",
}


def _jsonable(value: Any) -> Any:
    """Strict JSON: nan → null, ±inf → "inf"/"-inf"."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def _output_dir(out: Path | None) -> Path:
    """The log directory: the default logs/ is created, a given one must exist."""
    if out is None:
        try:
            DEFAULT_OUT.mkdir(exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create output directory: {exc.strerror}",
                            file=str(DEFAULT_OUT)) from None
        return DEFAULT_OUT
    if not out.is_dir():
        raise UserError("output directory does not exist", file=str(out))
    probe = out / ".fsmc-mj-write-test"
    try:
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise UserError(f"output directory is not writable: {exc.strerror}",
                        file=str(out)) from None
    return out


def _load_all(paths: list[Path], overrides: list[str]):
    """Validate every scenario (and build its plant and controller) before running any."""
    from fsmc_mj.scenario import load_scenario
    from fsmc_mj.sim import prepare

    scenarios = [load_scenario(p, overrides) for p in paths]
    for scenario in scenarios:
        prepare(scenario)
    return scenarios


def _fmt(value: float) -> str:
    return f"{value:.4g}" if math.isfinite(value) else ("—" if math.isnan(value) else "never")


@app.command()
def run(
    scenarios: Annotated[list[Path], typer.Argument(help="Scenario YAML files.")],
    out: Annotated[Path | None, typer.Option(help="Log directory (default logs/).")] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override a key, e.g. --set controller.alpha=0.7."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print results as JSON.")] = False,
) -> None:
    """Run scenarios, write one MCAP log each, print their metrics."""
    from fsmc_mj.recorders.mcap_log import McapRecorder
    from fsmc_mj.sim import simulate

    loaded = _load_all(scenarios, set_ or [])
    out_dir = _output_dir(out)
    rows = []
    for scenario in loaded:
        recorder = McapRecorder(out_dir)
        result = simulate(scenario, recorders=[recorder])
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
        print(json.dumps(_jsonable(rows), indent=2))
    else:
        table = Table(title="fsmc-mj run")
        for col in ("scenario", "status", "joint", *SUMMARY_METRICS.values()):
            table.add_column(col)
        for row in rows:
            status = row["status"]
            if row["status_time"] is not None:
                status += f" at {row['status_time']:.4g} s"
            for j in JOINT_NAMES:
                m = row["metrics"][j]
                table.add_row(row["scenario"], status, j, *(_fmt(m[k]) for k in SUMMARY_METRICS))
        console.print(table)
        for row in rows:
            console.print(f"log: {row['log']}")
    statuses = {row["status"] for row in rows}
    if "interrupted" in statuses:
        raise typer.Exit(130)
    if "diverged" in statuses:
        raise typer.Exit(1)


@app.command()
def validate(
    scenarios: Annotated[list[Path], typer.Argument(help="Scenario YAML files.")],
    set_: Annotated[list[str] | None, typer.Option("--set", help="Override a key.")] = None,
) -> None:
    """Check scenario files without running them."""
    for scenario in _load_all(scenarios, set_ or []):
        console.print(f"ok: {scenario.source_path} ({scenario.name})")


@app.command("model-check")
def model_check(
    states: Annotated[int, typer.Option(min=1, help="Random states to compare.")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed of the random states.")] = 0,
    tolerance: Annotated[float, typer.Option(help="Largest accepted difference.")] = 1e-9,
) -> None:
    """Compare MuJoCo's M, Coriolis and gravity with the paper's eq. (8)."""
    import mujoco

    from fsmc_mj.plant import default_model_path
    from fsmc_mj.plant import model_check as check

    path = default_model_path()
    result = check(mujoco.MjModel.from_xml_path(str(path)), states=states, seed=seed)
    console.print(f"model: {path}")
    console.print(f"states compared: {result.states}")
    console.print(f"max |M_mujoco - M_eq8|        = {result.mass_matrix:.3e}")
    console.print(f"max |C_mujoco - B(q,qd) qd|   = {result.coriolis:.3e}")
    console.print(f"max |G_mujoco - G_eq8|        = {result.gravity:.3e}")
    ok = result.worst <= tolerance
    console.print(f"{'PASS' if ok else 'FAIL'}: largest difference {result.worst:.3e} "
                  f"(tolerance {tolerance:g})")
    if not ok:
        raise typer.Exit(1)


def _log_path(path: Path) -> Path:
    if not path.is_file():
        raise UserError("no such log file", file=str(path))
    return path


@app.command()
def info(
    log: Annotated[Path, typer.Argument(help="An MCAP log written by fsmc-mj.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Summarise a log: scenario, status, channels, sample count, metrics."""
    from fsmc_mj.recorders.mcap_log import log_summary

    try:
        summary = log_summary(_log_path(log))
    except ValueError as exc:
        raise UserError(str(exc), file=str(log)) from None
    if as_json:
        print(json.dumps(_jsonable(summary), indent=2, default=str))
        return
    status = summary["status"]
    if summary.get("status_time") is not None:
        status += f" at {summary['status_time']:.4g} s ({summary['status_reason']})"
    console.print(f"log:       {log}")
    console.print(f"scenario:  {summary['scenario']}")
    console.print(f"status:    {status}")
    console.print(f"samples:   {summary['sample_count']} over {summary['duration']:.4g} s")
    console.print(f"versions:  fsmc_mj {summary['run'].get('fsmc_mj_version')}, "
                  f"mujoco {summary['run'].get('mujoco_version')}, "
                  f"commit {summary['run'].get('git_commit')}")
    console.print(f"attached:  {', '.join(summary['attachments'])}")
    channels = Table(title="channels")
    channels.add_column("topic")
    channels.add_column("messages", justify="right")
    for topic, count in summary["channels"].items():
        channels.add_row(topic, str(count))
    console.print(channels)
    metrics = summary.get("metrics") or {}
    joints = [j for j in JOINT_NAMES if j in metrics]
    if joints:
        table = Table(title="metrics")
        table.add_column("metric")
        for j in joints:
            table.add_column(j, justify="right")
        for key in metrics[joints[0]]:
            table.add_row(key, *(_fmt(float(metrics[j][key])) for j in joints))
        console.print(table)


@app.command()
def recover(
    part: Annotated[Path, typer.Argument(help="A .mcap.part left by a killed run.")],
) -> None:
    """Write a valid log from every complete chunk of a truncated ``.part`` file."""
    from fsmc_mj.recorders.mcap_log import recover as recover_log

    try:
        out = recover_log(_log_path(part))
    except ValueError as exc:
        raise UserError(str(exc), file=str(part)) from None
    console.print(f"recovered: {out}")


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``fsmc-mj`` console script."""
    try:
        # Without standalone mode click returns the exit code instead of exiting.
        code = app(args=argv, standalone_mode=False)
    except UserError as exc:
        print(f"fsmc-mj: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except typer.Abort:
        print("fsmc-mj: interrupted", file=sys.stderr)
        sys.exit(130)
    except typer.TyperException as exc:  # usage errors: bad option, missing argument
        print(f"fsmc-mj: error: {' '.join(exc.format_message().split())}", file=sys.stderr)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
