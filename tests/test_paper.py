"""The reproduction's bookkeeping: cells, overrides, report shape, claims and the check."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from fsmc_mj import paper
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.result import JOINT_ARRAYS, RunResult
from fsmc_mj.paper import calibrate
from tests.conftest import PAPER_JOINTS


def _fake_run(cell: paper.Cell, value: float, value2: float | None = None,
              status: str = "ok") -> paper.CellRun:
    """A run whose every metric is ``value`` (joint 1) and ``value2`` (joint 2)."""
    arrays = {name: np.zeros((3, 2)) for name in JOINT_ARRAYS}
    result = RunResult(t=np.arange(3.0), status=status, **arrays)
    result.metrics = {
        joint: {"max_steady_error": v, "band_entry_time": v, "tv_per_s": v,
                "hf_power_share": 0.0, "peak_torque": 1.0}
        for joint, v in (("joint1", value), ("joint2", value if value2 is None else value2))
    }
    return paper.CellRun(cell, result, None)


def _runs_matching_paper(expected: paper.Expected, scale: float = 1.0) -> list[paper.CellRun]:
    runs = []
    for cell in paper.all_cells():
        values = [expected.paper(cell.table, cell.column, cell.label, j) for j in PAPER_JOINTS]
        if cell.table == "hardware":
            values = [1.0 if cell.controller == "fsmc" else 2.0] * 2
        elif values[0] is None:
            values = [0.05, 0.05]
        runs.append(_fake_run(cell, scale * values[0], scale * values[1]))
    return runs


@pytest.fixture(scope="module")
def expected() -> paper.Expected:
    """The paper's values with the uniform tolerance only (no declared exceptions)."""
    return paper.load_expected().model_copy(update={"exceptions": []})


def test_declared_exceptions_have_reasons_and_stay_above_the_default():
    loaded = paper.load_expected()
    cells = [x.cell for x in loaded.exceptions]
    assert len(cells) == len(set(cells))
    for x in loaded.exceptions:
        table, column, label, joint = x.cell.split(".")
        assert loaded.paper(table, column, label, joint) is not None
        assert x.tolerance > loaded.tolerance and len(x.reason) > 40


def test_expected_holds_the_papers_tables(expected):
    assert expected.paper("table1", "CGF60", "SMC", "joint1") == 0.073
    assert expected.paper("table1", "CGF20", "FSMC", "joint2") == 0.001
    assert expected.paper("table2", "CDF200", "FSMC", "joint1") == 0.03
    assert expected.paper("table2", "CDF50", "PD", "joint1") is None
    assert len(paper.all_cells()) == 27


def test_cell_overrides_apply_profile_groups():
    profile = paper.Profile(name="x", overrides={
        "all": {"timestep": 0.0005}, "step": {"reference.final": [0.5, 0.5]},
        "smc": {"controller.k": 30.0}})
    smc_step = paper.cell_overrides(paper.Cell("table2", "CDF50", "smc"), profile)
    assert smc_step == ["controller.kind=smc", "timestep=0.0005", "reference.final=[0.5, 0.5]",
                        "controller.k=30.0"]
    fsmc_sin = paper.cell_overrides(paper.Cell("table1", "CGF60", "fsmc"), profile)
    assert fsmc_sin == ["controller.kind=fsmc", "timestep=0.0005"]


def test_report_shape_ratios_and_claims(expected):
    report = paper.build_report(paper.Profile(name="t"), _runs_matching_paper(expected), expected)
    cell = report["table1"]["CGF60"]["SMC"]["joint1"]
    assert cell == {"paper": 0.073, "ours": 0.073, "ratio": 1.0}
    assert report["table1"]["CGF60"]["PD"]["joint2"]["ratio"] is None
    assert set(report["table2"]) == {"CDF50", "CDF100", "CDF200", "CDF300"}
    assert set(report["hardware"]["GAIN80"]["FSMC"]["joint1"]) == set(paper.HARDWARE_METRICS)
    json.dumps(report, allow_nan=False)  # strict JSON
    claims = report["claims"]
    assert set(claims) == set(paper.CLAIMS) and all(isinstance(v, bool) for v in claims.values())
    # The paper's own numbers hold its claims, except "error falls with CGF" ties nothing
    # and the Table 2 times are flat: all of these hold on the paper's values.
    assert claims["table1_fsmc_error_below_smc"]
    assert claims["table1_joint1_about_10x"]
    assert claims["table2_fsmc_faster"]
    assert claims["table2_about_3x_faster"]
    assert claims["table2_time_independent_of_cdf"]
    assert claims["fsmc_smoother_control"]
    assert paper.check(report, expected) == []


def test_check_fails_outside_tolerance_and_on_broken_claims(expected):
    runs = _runs_matching_paper(expected, scale=1.6)
    report = paper.build_report(paper.Profile(name="t"), runs, expected)
    failures = paper.check(report, expected)
    assert len(failures) == 2 * 7 * 2  # every SMC/FSMC cell of Tables 1 and 2, both joints
    # An FSMC slower than the SMC breaks a required claim.
    swapped = [
        _fake_run(r.cell, 1.0 if r.cell.controller == "fsmc" else 0.5)
        if r.cell.table == "table2" else r for r in _runs_matching_paper(expected)
    ]
    report = paper.build_report(paper.Profile(name="t"), swapped, expected)
    assert any("claim not held" in f for f in paper.check(report, expected))


def test_check_uses_declared_exceptions(expected):
    looser = expected.model_copy(update={"exceptions": [paper.LooserCell(
        cell="table1.CGF60.SMC.joint1", tolerance=3.0, reason="declared for the test")]})
    runs = _runs_matching_paper(expected)
    runs = [_fake_run(r.cell, 0.073 * 2, 0.074) if r.cell.key == "table1.CGF60.SMC" else r
            for r in runs]
    report = paper.build_report(paper.Profile(name="t"), runs, expected)
    assert len(paper.check(report, expected)) == 1
    assert paper.check(report, looser) == []


def test_diverged_run_has_no_value_and_fails_check(expected):
    runs = [_fake_run(r.cell, 0.073, 0.074, status="diverged")
            if r.cell.key == "table1.CGF60.SMC"
            else r for r in _runs_matching_paper(expected)]
    report = paper.build_report(paper.Profile(name="t"), runs, expected)
    assert report["table1"]["CGF60"]["SMC"]["joint1"]["ours"] is None
    assert any("run diverged" in f for f in paper.check(report, expected))


def test_runs_do_not_depend_on_worker_count(tmp_path):
    short = paper.Profile(name="short", overrides={"all": {
        "duration": 0.3, "metrics.steady_state_from": 0.1}})
    cells = [paper.Cell("table1", "CGF60", "fsmc"), paper.Cell("table2", "CDF50", "smc"),
             paper.Cell("hardware", "GAIN80", "pd")]
    one = paper.run_cells(cells, short, workers=1)
    two = paper.run_cells(cells, short, workers=2)
    assert [r.cell for r in one] == cells == [r.cell for r in two]
    for a, b in zip(one, two, strict=True):
        assert a.result.equal_arrays(b.result)
        # NaN metrics (no step) compare equal only as text.
        assert json.dumps(a.result.metrics, sort_keys=True) == json.dumps(
            b.result.metrics, sort_keys=True)


def test_calibration_objective_and_profile_round_trip(tmp_path, expected):
    runs = [_fake_run(c, *(expected.paper(c.table, c.column, c.label, j) for j in PAPER_JOINTS))
            for c in calibrate.cells({"table1": ("CGF60",), "table2": ("CDF50",)})]
    assert calibrate.objective(runs, expected) == 0.0
    off = [_fake_run(paper.Cell("table2", "CDF50", "fsmc"), 0.04 * math.e)]
    assert calibrate.objective(off, expected) == pytest.approx(1.0)
    never = [_fake_run(paper.Cell("table2", "CDF50", "fsmc"), math.inf)]
    assert calibrate.objective(never, expected) == calibrate.PENALTY
    # An FSMC slower than the SMC is penalised once per joint, on top of the misfit.
    slow = [_fake_run(paper.Cell("table2", "CDF50", "smc"), 0.11, 0.12),
            _fake_run(paper.Cell("table2", "CDF50", "fsmc"), 0.2, 0.2)]
    misfit = 2 * math.log(0.2 / 0.04) ** 2
    assert calibrate.objective(slow, expected) == pytest.approx(
        (misfit + 2 * calibrate.PENALTY) / 6)

    values = {p.key: p.low for p in calibrate.SEARCH_SPACE}
    profile = calibrate.profile_from(values, {"fit_objective": 0.5})
    assert profile.overrides["step"]["reference.final"] == [0.1, 0.1]
    calibrate.write_profile(profile, tmp_path / "calibrated.yaml")
    assert paper.load_profile("calibrated", tmp_path) == profile


def test_bad_profile_names_and_files(tmp_path):
    from fsmc_mj import UserError

    with pytest.raises(UserError, match="unknown profile"):
        paper.load_profile("nonsense")
    with pytest.raises(UserError, match="run `fsmc-mj calibrate` first"):
        paper.load_profile("calibrated", tmp_path)
    (tmp_path / "calibrated.yaml").write_text("name: calibrated\nbogus: 1\n")
    with pytest.raises(UserError, match="bogus"):
        paper.load_profile("calibrated", tmp_path)


def test_figures_from_a_short_suite(tmp_path):
    from fsmc_mj.paper.figures import write_figures

    short = paper.Profile(name="short", overrides={"all": {
        "duration": 0.3, "metrics.steady_state_from": 0.1}})
    runs = paper.run_cells(paper.all_cells(), short, workers=2)
    paths = write_figures(runs, tmp_path, steady_from=0.1, band=0.05)
    assert [p.name for p in paths] == ["fig3_cgf_errors.png", "fig4_cdf_errors.png",
                                       "fig6_gain80_torque.png", "fig7_offset300_torque.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    assert not list(tmp_path.glob("*.part*"))


SHORT_PROFILE = paper.Profile(name="short", overrides={"all": {
    "duration": 0.3, "metrics.steady_state_from": 0.1}})


def test_a_suite_replaces_its_previous_logs_only_once_complete(tmp_path, monkeypatch):
    cells, log_dir = paper.all_cells()[:2], tmp_path / "mcap"

    def logs_of(runs: list[paper.CellRun]) -> set[Path]:
        return {Path(r.log) for r in runs} | {log_dir / paper.LOG_MARKER}

    first = paper.run_replacing_logs(cells, SHORT_PROFILE, log_dir, workers=1)
    assert set(log_dir.iterdir()) == logs_of(first) and len(first) == 2
    second = paper.run_replacing_logs(cells, SHORT_PROFILE, log_dir, workers=1)
    assert set(log_dir.iterdir()) == logs_of(second)
    assert logs_of(first) & logs_of(second) == {log_dir / paper.LOG_MARKER}
    assert list(tmp_path.iterdir()) == [log_dir]  # no temporary folder left beside it

    def interrupt_after_one(runs, total):
        for i, run in enumerate(runs):
            if i == 1:
                raise KeyboardInterrupt
            yield run

    with pytest.raises(KeyboardInterrupt):
        paper.run_replacing_logs(cells, SHORT_PROFILE, log_dir, workers=1,
                                 progress=interrupt_after_one)
    assert set(log_dir.iterdir()) == logs_of(second)
    assert list(tmp_path.iterdir()) == [log_dir]

    real_replace = os.replace

    def full_disk_at_the_swap(src, dst):
        if Path(src).name.startswith(".mcap-new-"):
            raise OSError(28, "No space left on device")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", full_disk_at_the_swap)
    with pytest.raises(OSError):
        paper.run_replacing_logs(cells, SHORT_PROFILE, log_dir, workers=1)
    assert set(log_dir.iterdir()) == logs_of(second)
    assert list(tmp_path.iterdir()) == [log_dir]


def test_a_log_folder_not_written_by_paper_is_refused_before_any_run(tmp_path, monkeypatch):
    from fsmc_mj import UserError

    log_dir = tmp_path / "mcap"
    log_dir.mkdir()
    (log_dir / "notes.txt").write_text("mine")
    monkeypatch.setattr(paper.cells, "run_cells", lambda *a, **k: pytest.fail("ran"))
    with pytest.raises(UserError, match="is not a log folder of `fsmc-mj paper`") as info:
        paper.run_replacing_logs(paper.all_cells()[:1], SHORT_PROFILE, log_dir, workers=1)
    assert str(log_dir) in str(info.value) and "\n" not in str(info.value)
    assert [p.name for p in log_dir.iterdir()] == ["notes.txt"]
    assert list(tmp_path.iterdir()) == [log_dir]


@pytest.mark.parametrize(("names", "replaced"), [
    # Logs of a paper run from before the marker: replaced.
    (["cdf_100-20261215T015701_171563.mcap", "cgf_60-20261215T015701_547207-1.mcap"], True),
    # A sweep's logs (the run id between name and stamp), or one stray file: kept.
    (["cgf_40-0317ca4d4cd4-20261215T024448_056126.mcap"], False),
    (["cdf_100-20261215T015701_171563.mcap", "notes.txt"], False),
])
def test_an_unmarked_folder_is_replaced_only_if_it_holds_paper_logs(tmp_path, monkeypatch,
                                                                   names, replaced):
    log_dir = tmp_path / "mcap"
    log_dir.mkdir()
    for name in names:
        (log_dir / name).write_bytes(b"")
    monkeypatch.setattr(paper.cells, "run_cells", lambda *a, **k: [])
    if replaced:
        paper.run_replacing_logs(paper.all_cells()[:1], SHORT_PROFILE, log_dir, workers=1)
        assert [p.name for p in log_dir.iterdir()] == [paper.LOG_MARKER]
    else:
        with pytest.raises(UserError, match="is not a log folder of `fsmc-mj paper`"):
            paper.run_replacing_logs(paper.all_cells()[:1], SHORT_PROFILE, log_dir, workers=1)
        assert sorted(p.name for p in log_dir.iterdir()) == sorted(names)


def _dead_pid() -> int:
    import subprocess
    import sys

    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    return int(child.stdout)


def test_temporary_folders_of_dead_runs_go_away_and_the_logs_are_0755(tmp_path):
    dead, alive = _dead_pid(), os.getppid()
    stale = [tmp_path / f".mcap-new-{dead}-0", tmp_path / f".mcap-old-{dead}-3"]
    running = tmp_path / f".mcap-new-{alive}-0"  # a run beside this one: untouched
    for folder in (*stale, running):
        folder.mkdir()
        (folder / "x.mcap.part").write_bytes(b"\0" * 100)
    umask = os.umask(0o022)
    try:
        paper.run_replacing_logs(paper.all_cells()[:1], SHORT_PROFILE, tmp_path / "mcap",
                                 workers=1)
    finally:
        os.umask(umask)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["mcap", running.name])
    assert (tmp_path / "mcap").stat().st_mode & 0o777 == 0o755


def _inf_runs(expected: paper.Expected) -> list[paper.CellRun]:
    """The paper's numbers, but the SMC of CDF 50 % never enters the band on joint 1
    and the FSMC of CGF 60 % has no value (NaN) on joint 2."""
    runs = _runs_matching_paper(expected)
    for i, r in enumerate(runs):
        if r.cell.key == "table2.CDF50.SMC":
            runs[i] = _fake_run(r.cell, math.inf, 0.1)
        if r.cell.key == "table1.CGF60.FSMC":
            runs[i] = _fake_run(r.cell, 0.007, math.nan)
    return runs


def test_a_band_never_reached_is_inf_not_a_missing_value(expected, tmp_path):
    report = paper.build_report(paper.Profile(name="t"), _inf_runs(expected), expected)
    rows = {tuple(r[:3]): r[3:] for r in paper.table_rows(report, "table2")}
    assert rows[("CDF50", "SMC", "joint1")][1:] == ["inf", "inf"]
    rows1 = {tuple(r[:3]): r[3:] for r in paper.table_rows(report, "table1")}
    assert rows1[("CGF60", "FSMC", "joint2")][1:] == ["—", "—"]
    assert report["claims"] == paper.build_report(
        paper.Profile(name="t"), [_fake_run(r.cell, math.nan, 0.1)
                                  if r.cell.key == "table2.CDF50.SMC" else r
                                  for r in _inf_runs(expected)], expected)["claims"]
    assert any("table2.CDF50.SMC.joint1: ratio inf" in f for f in paper.check(report, expected))
    paper.write_outputs(report, tmp_path, None)
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["table2"]["CDF50"]["SMC"]["joint1"]["ours"] == "inf"
    assert data["table1"]["CGF60"]["FSMC"]["joint2"]["ours"] is None
    assert "table2,CDF50,SMC,joint1,0.11,inf,inf" in (tmp_path / "cells.csv").read_text()
    assert "| CDF50 | SMC | joint1 | 0.11 | inf | inf |" in (tmp_path / "report.md").read_text()


def test_no_figures_removes_the_figures_of_a_previous_run(expected, tmp_path, monkeypatch):
    from tests.conftest import cli

    out = tmp_path / "out"
    out.mkdir()
    for name in (*paper.FIGURE_FILES, "mine.png"):
        (out / name).write_bytes(b"png")
    monkeypatch.setattr(paper, "run_replacing_logs",
                        lambda *a, **k: _runs_matching_paper(expected))
    code, _, err = cli("paper", "--out", out, "--no-figures")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted([*paper.REPORT_FILES, "mine.png"])


def test_an_empty_log_folder_is_replaced(tmp_path, monkeypatch):
    log_dir = tmp_path / "mcap"
    log_dir.mkdir()
    monkeypatch.setattr(paper.cells, "run_cells", lambda *a, **k: [])
    paper.run_replacing_logs(paper.all_cells()[:1], SHORT_PROFILE, log_dir, workers=1)
    assert [p.name for p in log_dir.iterdir()] == [paper.LOG_MARKER]


def test_no_job_starts_once_a_cell_was_interrupted(monkeypatch):
    from fsmc_mj.core import interrupts

    jobs = []

    def interrupted(args):
        cells = args[0]
        jobs.append(len(cells))
        runs = [_fake_run(cell, 0.1) for cell, _ in cells]
        runs[0].result.status, runs[0].result.status_reason = ("interrupted",
                                                               "interrupted by SIGTERM")
        return runs

    monkeypatch.setattr(paper.cells, "_run_cells", interrupted)
    with pytest.raises(interrupts.Interrupted) as info:
        paper.run_cells(paper.all_cells(), SHORT_PROFILE, workers=1)
    assert info.value.signum == interrupts.signal.SIGTERM and len(jobs) == 1
