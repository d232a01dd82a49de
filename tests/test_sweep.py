"""Sweeps: expansion, validation, resume, worker-count independence, plots."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from fsmc_mj.core.errors import UserError
from fsmc_mj.sweep import load_sweep, plot_sweep, read_table, run_sweep
from tests.conftest import ROOT, SCENARIOS, cli

BASE = SCENARIOS / "paper" / "cgf_40.yaml"
#: Short runs: 0.3 s, steady-state window the second half.
SHORT = f"base: {BASE}\noverrides: {{duration: 0.3, metrics.steady_state_from: null}}\n"


def write(tmp_path: Path, body: str, name: str = "sweep.yaml") -> Path:
    path = tmp_path / name
    path.write_text(SHORT + body)
    return path


def counting(totals: list[int]):
    """A progress callback that records how many runs each call had to do."""

    def progress(rows, total):
        totals.append(total)
        return rows

    return progress


# ------------------------------------------------------------------ expansion


def test_grid_axes_combine_as_a_product_first_axis_slowest(tmp_path):
    sweep = load_sweep(write(tmp_path, """\
axes:
  - {key: faults.0.value, values: [0.2, 0.4]}
  - {key: controller.alpha, range: {start: 0.1, stop: 0.9, num: 3}}
  - {key: controller.C, logrange: {start: 1, stop: 100, num: 3}}
"""))
    values = [tuple(p.values.values()) for p in sweep.points]
    assert len(values) == 2 * 3 * 3
    assert values[0] == (0.2, 0.1, 1.0) and values[1] == (0.2, 0.1, 10.0)
    assert values[-1] == (0.4, 0.9, 100.0)
    assert {v[1] for v in values} == {0.1, 0.5, 0.9}
    assert len({p.run_id for p in sweep.points}) == len(values)
    assert sweep.points[0].overrides[-3:-1] == ["controller.alpha=0.1", "controller.C=1.0"]


def test_run_ids_depend_only_on_the_axis_values(tmp_path):
    one = load_sweep(write(tmp_path, "axes: [{key: controller.alpha, values: [0.3, 0.5]}]\n"))
    two = load_sweep(write(tmp_path, "axes: [{key: controller.alpha, values: [0.5, 0.7]}]\n",
                           "other.yaml"))
    assert one.points[1].run_id == two.points[0].run_id
    assert re.fullmatch(r"[0-9a-f]{12}", one.points[0].run_id)


RANDOM = """\
axes:
  - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 2.0}
  - {key: controller.alpha, distribution: normal, mean: 0.5, std: 0.01}
  - {key: plant.joint_friction, distribution: loguniform, low: 0.01, high: 1.0}
  - {key: controller.fractional.method, distribution: choice, choices: [soe, l1]}
"""


def test_random_axes_are_seeded_sampled_and_in_range(tmp_path):
    points = load_sweep(write(tmp_path, RANDOM + "samples: 12\nseed: 3\n")).points
    again = load_sweep(write(tmp_path, RANDOM + "samples: 12\nseed: 3\n", "again.yaml")).points
    other = load_sweep(write(tmp_path, RANDOM + "samples: 12\nseed: 4\n", "other.yaml")).points
    more = load_sweep(write(tmp_path, RANDOM + "samples: 20\nseed: 3\n", "more.yaml")).points
    assert len(points) == 12 and len(more) == 20
    assert [p.values for p in points] == [p.values for p in again]
    assert [p.values for p in points] != [p.values for p in other]
    # Per-axis generators: more samples keep the first ones (a grown sweep resumes).
    assert [p.values for p in more[:12]] == [p.values for p in points]
    for p in points:
        v = p.values
        assert 0.0 <= v["plant.payload_mass"] < 2.0
        assert 0.01 <= v["plant.joint_friction"] < 1.0
        assert abs(v["controller.alpha"] - 0.5) < 0.1
        assert v["controller.fractional.method"] in ("soe", "l1")
    assert len({p.values["controller.fractional.method"] for p in points}) == 2


def test_mixed_sweep_is_grid_times_samples_with_shared_draws(tmp_path):
    points = load_sweep(write(tmp_path, """\
axes:
  - {key: controller.kind, values: [smc, fsmc]}
  - {key: plant.payload_mass, distribution: uniform, low: 0.0, high: 2.0}
samples: 4
""")).points
    assert [p.values["controller.kind"] for p in points] == ["smc"] * 4 + ["fsmc"] * 4
    masses = [p.values["plant.payload_mass"] for p in points]
    assert masses[:4] == masses[4:] and len(set(masses)) == 4


# ----------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("axes: [{key: controller.alpha, valuse: [0.5]}]\n",
         r":3: axes\.0\.valuse: unknown key \(did you mean 'values'\?\)"),
        ("axes:\n  - {key: controller.alpha, values: [0.5], range: {start: 0, stop: 1, num: 2}}\n",
         r":4: axes\.0: an axis takes exactly one of .* got values, range"),
        ("axes:\n  - key: controller.alpha\n    values:\n      - 0.5\n      - 1.5\n",
         r":7: axes\.0\.values\.1: controller\.alpha=1\.5: controller\.alpha: must be in \(0, 1\)"),
        ("axes: [{key: controller.alhpa, values: [0.5]}]\n",
         r":3: axes\.0\.values\.0: controller\.alhpa=0\.5: .*unknown key"),
        ("axes: [{key: controller.alpha, distribution: uniform, low: 0.1, high: 0.9}]\n",
         r":3: axes\.0: a random axis needs `samples: N`"),
        ("axes: [{key: controller.alpha, values: [0.5]}]\nsamples: 3\n",
         r":4: samples: samples is only for random axes"),
        ("axes: [{key: controller.alpha, distribution: normal, low: 0.1, high: 0.9}]\nsamples: 2\n",
         r":3: axes\.0: distribution normal takes mean, std, got high, low"),
        ("axes:\n  - {key: controller.alpha, values: [0.5]}\n"
         "  - {key: controller.alpha, values: [0.6]}\n",
         r":5: axes\.1\.key: 'controller\.alpha' is already an axis"),
        ("axes: []\n", r":3: axes: .*at least 1 item"),
        ("axes: [{key: seed, values: [2001-01-01]}]\n",
         r":3: axes\.0\.values: values must be finite numbers"),
        ("axes: [{key: seed, values: [.nan]}]\n", r":3: axes\.0\.values: values must be finite"),
        # A plant variant its MJCF cannot carry is refused before any run.
        ("axes:\n  - {key: plant.payload_mass, values: [1.0]}\n"
         "  - {key: plant.payload_site, values: [tip, nosuch]}\n",
         r":5: axes\.1\.values\.1: plant\.payload_site=\"nosuch\": plant\.payload_site: the "
         r"MJCF has no site named 'nosuch' \(its sites on links: tip\)"),
    ],
)
def test_mistakes_are_one_line_errors_with_file_and_line(tmp_path, body, expected):
    path = write(tmp_path, body)
    with pytest.raises(UserError) as info:
        run_sweep(path, out_dir=tmp_path / "out")
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path))
    assert re.search(expected, message), message
    assert not (tmp_path / "out").exists()  # nothing written


def test_bad_fixed_override_and_missing_base_point_at_the_sweep_file(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(f"base: {BASE}\noverrides:\n  duration: -1\n"
                    "axes: [{key: controller.alpha, values: [0.5]}]\n")
    with pytest.raises(UserError, match=r"s\.yaml:3: overrides\.duration: duration=-1: "):
        load_sweep(path)
    path.write_text("base: nowhere.yaml\naxes: [{key: controller.alpha, values: [0.5]}]\n")
    with pytest.raises(UserError, match=r"s\.yaml:1: base: no such scenario file"):
        load_sweep(path)


# -------------------------------------------------------------------- running

#: A grid with a diverging point: no joint may exceed 0.5 rad/s.
DIVERGING = "axes:\n  - {key: divergence.max_velocity, values: [1000.0, 0.5]}\n" \
            "  - {key: faults.0.value, values: [0.4, 0.8]}\n"


def test_table_is_the_same_for_any_worker_count_and_diverged_runs_are_rows(tmp_path):
    path = write(tmp_path, DIVERGING)
    one = run_sweep(path, workers=1, out_dir=tmp_path / "w1")
    two = run_sweep(load_sweep(path), workers=2, out_dir=tmp_path / "w2")  # read once, as the CLI
    assert one.read_bytes() == two.read_bytes()
    columns, rows = read_table(one)
    assert columns[:4] == ["run_id", "divergence.max_velocity", "faults.0.value", "status"]
    assert {"joint1.max_steady_error", "run.lyapunov_violation_share"} <= set(columns)
    assert [r["run_id"] for r in rows] == sorted(r["run_id"] for r in rows)
    status = {(r["divergence.max_velocity"], r["status"]) for r in rows}
    assert status == {(1000.0, "ok"), (0.5, "diverged")}
    for r in rows:
        assert (r["status_time"] is None) == (r["status"] == "ok")
    assert (tmp_path / "w1" / "sweep.parquet").read_bytes() == (
        tmp_path / "w2" / "sweep.parquet").read_bytes()


def test_the_columns_do_not_depend_on_the_order_in_which_runs_finish(tmp_path, monkeypatch):
    # One point has a sensor fault and so the measured-error columns; the other has not.
    import fsmc_mj.sweep as sweep_mod

    path = write(tmp_path, "axes:\n  - {key: faults, values: [[], [{joint: joint1, sensor: "
                           "position, kind: bias, value: 0.05}]]}\n")
    first = run_sweep(path, workers=1, out_dir=tmp_path / "in_order")
    local = sweep_mod.EXECUTORS["local"]

    def reversed_rows(jobs, workers):
        batches = [list(reversed(rows)) for rows in local(jobs, workers)]
        yield from reversed(batches)

    monkeypatch.setitem(sweep_mod.EXECUTORS, "local", reversed_rows)
    second = run_sweep(path, workers=1, out_dir=tmp_path / "reversed")
    assert first.read_bytes() == second.read_bytes()
    assert "joint1.measured_rmse" in read_table(first)[0]


#: Two lockstep groups (time steps) of 2 × 2 × 2 runs, with diverging runs, three laws.
ENGINES = """axes:
  - {key: timestep, values: [0.001, 0.0005]}
  - {key: divergence.max_velocity, values: [1000.0, 0.5]}
  - {key: faults.0.value, values: [0.4, 0.8]}
  - {key: controller, values: [{kind: fsmc, C: [10.0, 20.0]}, {kind: smc, k: 20.0}, {kind: pd}]}
"""


def test_the_batch_engine_writes_the_table_of_the_single_engine(tmp_path):
    import fsmc_mj.sweep as sweep_mod

    path = write(tmp_path, ENGINES)
    sweep = load_sweep(path)
    jobs = sweep_mod._jobs(sweep.points, "batch", 2, None)
    assert all(job.batched for job in jobs) and len(jobs) == 4  # 2 groups, 2 workers
    assert sum(len(job.points) for job in jobs) == len(sweep.points) == 24
    single = run_sweep(path, workers=1, out_dir=tmp_path / "single", engine="single")
    batch = run_sweep(path, workers=2, out_dir=tmp_path / "batch", engine="batch")
    assert single.read_bytes() == batch.read_bytes()
    assert (tmp_path / "single" / "sweep.parquet").read_bytes() == (
        tmp_path / "batch" / "sweep.parquet").read_bytes()
    _, rows = read_table(batch)
    assert {r["status"] for r in rows} == {"ok", "diverged"}


def test_logs_and_lone_runs_run_alone(tmp_path):
    import fsmc_mj.sweep as sweep_mod

    sweep = load_sweep(write(tmp_path, "axes: [{key: plant.payload_mass, values: [0.0, 1.0]}, "
                                       "{key: faults.0.value, values: [0.2, 0.6]}]\n"))
    jobs = sweep_mod._jobs(sweep.points, "batch", 2, None)
    assert sorted(len(job.points) for job in jobs) == [2, 2]  # one group per plant
    logged = sweep_mod._jobs(sweep.points, "batch", 2, str(tmp_path))
    assert [(len(job.points), job.batched) for job in logged] == [(1, False)] * 4
    lone = load_sweep(write(tmp_path, "axes: [{key: timestep, values: [0.001, 0.002]}]\n"))
    assert not any(job.batched for job in sweep_mod._jobs(lone.points, "batch", 1, None))


def test_bad_engine_executor_or_missing_ray_are_user_errors(tmp_path, monkeypatch):
    import sys

    path = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2]}]\n")
    with pytest.raises(UserError, match="unknown engine 'fast'"):
        run_sweep(path, out_dir=tmp_path / "out", engine="fast")
    with pytest.raises(UserError, match="unknown executor 'dask'"):
        run_sweep(path, out_dir=tmp_path / "out", executor="dask")
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    with pytest.raises(UserError, match=r"pip install 'fsmc-mj\[ray\]'"):
        run_sweep(path, out_dir=tmp_path / "out", executor="ray")
    assert not (tmp_path / "out").exists()


def test_rerun_runs_only_the_missing_points(tmp_path):
    half = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.6]}]\n", "half.yaml")
    full = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.4, 0.6, 0.8]}]\n")
    totals: list[int] = []
    run_sweep(half, out_dir=tmp_path / "out", progress=counting(totals))
    table = run_sweep(full, workers=2, out_dir=tmp_path / "out", progress=counting(totals))
    run_sweep(full, out_dir=tmp_path / "out", progress=counting(totals))
    fresh = run_sweep(full, out_dir=tmp_path / "fresh")
    assert totals == [2, 2, 0]
    assert table.read_bytes() == fresh.read_bytes()
    _, rows = read_table(table)
    assert len(rows) == len({r["run_id"] for r in rows}) == 4


def test_values_of_any_yaml_type_round_trip_through_the_table(tmp_path):
    path = write(tmp_path, """\
axes:
  - {key: controller.kind, values: [smc, pd]}
  - {key: plant.torque_limit, values: [null, [500, 400]]}
""")
    totals: list[int] = []
    table = run_sweep(path, out_dir=tmp_path / "out", progress=counting(totals))
    first = table.read_bytes()
    run_sweep(path, out_dir=tmp_path / "out", progress=counting(totals))
    assert totals == [4, 0] and table.read_bytes() == first
    _, rows = read_table(table)
    assert {(r["controller.kind"], r["plant.torque_limit"]) for r in rows} == {
        (kind, limit) for kind in ("smc", "pd") for limit in (None, "[500, 400]")}


@pytest.mark.parametrize("engine", ["batch", "single"])
def test_an_interrupted_run_is_not_recorded_and_runs_again(tmp_path, monkeypatch, engine):
    import fsmc_mj.sweep as sweep_mod

    path = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.4, 0.6]}]\n")
    real = sweep_mod._run_job

    def ctrl_c_on_second(job):
        return [{**row, "status": "interrupted"} if row["faults.0.value"] == 0.4 else row
                for row in real(job)]

    monkeypatch.setattr(sweep_mod, "_run_job", ctrl_c_on_second)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(path, workers=1, out_dir=tmp_path / "out", engine=engine)
    _, rows = read_table(tmp_path / "out" / "sweep.csv")
    assert sorted(r["faults.0.value"] for r in rows) == [0.2, 0.6]
    monkeypatch.setattr(sweep_mod, "_run_job", real)
    totals: list[int] = []
    run_sweep(path, out_dir=tmp_path / "out", progress=counting(totals))
    assert totals == [1]


def test_resume_refuses_a_table_made_from_another_scenario(tmp_path):
    path = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2]}]\n")
    run_sweep(path, out_dir=tmp_path / "out")
    path.write_text(path.read_text().replace("duration: 0.3", "duration: 0.4"))
    with pytest.raises(UserError, match="different scenario"):
        run_sweep(path, out_dir=tmp_path / "out")
    other = write(tmp_path, "axes: [{key: controller.alpha, values: [0.5]}]\n", "other.yaml")
    with pytest.raises(UserError, match="not the table of this sweep"):
        run_sweep(other, out_dir=tmp_path / "out")


def test_logs_writes_one_mcap_per_run(tmp_path):
    path = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.6]}]\n")
    run_sweep(path, out_dir=tmp_path / "out", logs=True)
    logs = sorted((tmp_path / "out" / "mcap").glob("*.mcap"))
    assert len(logs) == 2 and all(p.name.startswith("cgf_40-") for p in logs)


# ------------------------------------------------------------------- plotting


def test_plots_one_and_two_axes(tmp_path):
    two = run_sweep(write(tmp_path, DIVERGING), out_dir=tmp_path / "two")
    one = run_sweep(write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.6]}]\n",
                          "one.yaml"), out_dir=tmp_path / "one")
    for table in (one, two):
        png = plot_sweep(table, table.with_suffix(".png"), metric="run.lyapunov_violation_share")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(UserError, match=r"did you mean 'joint1\.rmse'"):
        plot_sweep(one, tmp_path / "x.png", metric="joint1.rmse_")


def test_the_default_metric_is_the_first_joints_steady_error_whatever_its_name(tmp_path):
    table = run_sweep(write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.6]}]\n"),
                      out_dir=tmp_path / "out")
    # The same table of an arm whose joints are named otherwise.
    renamed = tmp_path / "renamed" / "sweep.csv"
    renamed.parent.mkdir()
    renamed.write_text(table.read_text().replace("joint1.", "shoulder.")
                       .replace("joint2.", "elbow."))
    png = plot_sweep(renamed, tmp_path / "renamed.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_sweep(table, tmp_path / "paper.png").read_bytes() == plot_sweep(
        table, tmp_path / "named.png", metric="joint1.max_steady_error").read_bytes()


def test_shipped_sweeps_load():
    for path in sorted((ROOT / "scenarios" / "sweeps").glob("*.yaml")):
        sweep = load_sweep(path)
        assert len(sweep.points) >= 10
        assert all(not math.isnan(v) for p in sweep.points for v in p.values.values())


def test_sweep_command_takes_engine_and_executor(tmp_path, capsys, monkeypatch):
    import sys

    from fsmc_mj.cli import main

    path = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.6]}]\n")

    def cli(*argv: str) -> tuple[int, str]:
        with pytest.raises(SystemExit) as info:
            main(["sweep", str(path), *argv])
        return info.value.code, capsys.readouterr().err

    assert cli("--out", str(tmp_path), "--engine", "single") == (0, "")
    assert (tmp_path / "sweep.csv").read_text().count("\n") == 3
    code, err = cli("--engine", "fast")
    assert code == 2 and err == ("fsmc-mj: error: unknown engine 'fast' (expected batch or "
                                 "single)\n")
    monkeypatch.setitem(sys.modules, "ray", None)
    code, err = cli("--executor", "ray")
    assert code == 2 and err.count("\n") == 1 and "pip install 'fsmc-mj[ray]'" in err


def test_the_console_script_exits_1_when_a_point_diverged(tmp_path):
    sweep = write(tmp_path, "axes:\n  - {key: controller, values: [{kind: pd, kp: 1.0, "
                  "kd: 1.0}, {kind: pd, kp: 1.0e300, kd: 1.0e300}]}\n")
    done = subprocess.run([sys.executable, "-m", "fsmc_mj.cli", "sweep", str(sweep), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stderr
    assert "runs not ok: diverged" in done.stdout
    assert [r["status"] for r in read_table(tmp_path / "out" / "sweep.csv")[1]] == [
        "ok", "diverged"]


@pytest.mark.parametrize(("cell", "value", "expected"), [
    ("status", "bogus", r"sweep.csv:3: status 'bogus' is not one of ok, diverged, interrupted"),
    ("joint1.rmse", "notanumber", r"sweep.csv:3: joint1.rmse 'notanumber' is not a number"),
    ("status_time", "soon", r"sweep.csv:3: status_time 'soon' is not a number"),
    ("faults.0.value", "notanumber", r"sweep.csv: run \w+: faults.0.value is 'notanumber', "
                                     r"the sweep's point has '0\.[26]'"),
])
def test_resume_refuses_a_damaged_row(tmp_path, cell, value, expected):
    path = write(tmp_path, "axes: [{key: faults.0.value, values: [0.2, 0.6]}]\n")
    table = run_sweep(path, out_dir=tmp_path / "out")
    columns = read_table(table)[0]
    lines = table.read_text().splitlines(keepends=True)
    cells = lines[2].split(",")
    cells[columns.index(cell)] = value
    lines[2] = ",".join(cells)
    table.write_text("".join(lines))
    damaged = table.read_text()
    code, _, err = cli("sweep", path, "--out", tmp_path / "out")
    assert code == 2
    assert len(err.splitlines()) == 1 and re.search(expected, err), err
    assert table.read_text() == damaged
