"""The command line end to end, in-process: exit codes, outputs, one-line errors."""

from __future__ import annotations

import json

import pytest

from fsmc_mj.cli import main
from fsmc_mj.recorders.mcap_log import load_log
from tests.conftest import SCENARIOS

CDF = str(SCENARIOS / "paper" / "cdf_50.yaml")
SHORT = ["--set", "duration=0.5", "--set", "metrics.steady_state_from=0.2"]


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        main(list(argv))
    out, err = capsys.readouterr()
    return info.value.code, out, err


def test_run_writes_a_log_and_prints_json(tmp_path, capsys):
    code, out, err = _cli(capsys, "run", CDF, "--out", str(tmp_path), "--json", *SHORT)
    assert code == 0, err
    rows = json.loads(out)
    assert rows[0]["scenario"] == "cdf_50" and rows[0]["status"] == "ok"
    log = load_log(rows[0]["log"])
    assert len(log) == 500 and log.status == "ok"
    assert [p.suffix for p in tmp_path.iterdir()] == [".mcap"]

    code, out, _ = _cli(capsys, "info", rows[0]["log"], "--json")
    summary = json.loads(out)
    assert code == 0 and summary["scenario"] == "cdf_50" and summary["sample_count"] == 500
    # cdf_50's two fault entries, named in the plain summary too.
    assert summary["faults"] == ["0: offset joint1 [0, ∞) s", "1: offset joint2 [0, ∞) s"]
    code, out, _ = _cli(capsys, "info", rows[0]["log"])
    assert code == 0 and "fault:     1: offset joint2 [0, ∞) s" in out


def test_info_prints_a_status_reason_with_brackets_as_recorded(tmp_path, capsys):
    code, out, _ = _cli(capsys, "run", CDF, "--out", str(tmp_path), "--json", *SHORT,
                        "--set", "controller.kind=smc", "--set", "controller.k=1e308")
    (row,) = json.loads(out)
    assert code == 1 and row["status_reason"].startswith("controller torque [")
    code, out, _ = _cli(capsys, "info", row["log"])
    assert code == 0 and f"({row['status_reason']})" in out


def test_diverged_run_exits_1_with_a_closed_log(tmp_path, capsys):
    code, out, _ = _cli(capsys, "run", CDF, "--out", str(tmp_path), "--json", *SHORT,
                        "--set", "controller.kind=pd",
                        "--set", "faults=[{joint: joint1, kind: gain, value: 100.0}]")
    assert code == 1
    row = json.loads(out)[0]
    assert row["status"] == "diverged" and load_log(row["log"]).status == "diverged"


def test_rerun_save_beside_the_log_and_replay(tmp_path, capsys):
    code, out, err = _cli(capsys, "run", CDF, "--out", str(tmp_path), "--json", *SHORT,
                          "--rerun", "save")
    assert code == 0, err
    log = json.loads(out)[0]["log"]
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".mcap", ".rrd"]
    assert (tmp_path / (log.rsplit("/", 1)[1].removesuffix(".mcap") + ".rrd")).is_file()
    code, _, err = _cli(capsys, "replay", log, "--save", str(tmp_path / "again.rrd"))
    assert code == 0, err
    assert (tmp_path / "again.rrd").stat().st_size > 1000


def test_spawn_without_display_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, _, err = _cli(capsys, "run", CDF, "--out", str(tmp_path / "out"), *SHORT,
                        "--rerun", "spawn")
    assert code == 2
    assert err.strip().splitlines() == [
        "fsmc-mj: error: --rerun spawn needs a display (DISPLAY or WAYLAND_DISPLAY); use "
        "--rerun save or --rerun connect"]
    assert not (tmp_path / "out").exists()  # nothing run, nothing written


def test_recover_a_truncated_part(tmp_path, capsys):
    code, out, _ = _cli(capsys, "run", CDF, "--out", str(tmp_path), "--json", *SHORT)
    log = tmp_path / json.loads(out)[0]["log"].rsplit("/", 1)[1]
    part = tmp_path / "cut.mcap.part"
    data = log.read_bytes()
    part.write_bytes(data[: int(len(data) * 0.8)])
    code, _, err = _cli(capsys, "recover", str(part))
    assert code == 0, err
    recovered = load_log(tmp_path / "cut.mcap")
    assert recovered.status == "interrupted" and 0 < len(recovered) <= 500


def test_model_check_passes(capsys):
    code, out, _ = _cli(capsys, "model-check", "--states", "200")
    assert code == 0 and "PASS" in out


@pytest.mark.parametrize(("argv", "message"), [
    (["bench", "nonsense"], "unknown benchmark 'nonsense'"),
    (["paper", "--profile", "nonsense"], "unknown profile 'nonsense'"),
    (["paper", "--study", "nonsense"], "unknown study 'nonsense'"),
    # Refused before anything is loaded or run (not even the profile).
    (["paper", "--profile", "x", "--study", "timestep", "--compare-readings"],
     "--study and --compare-readings: give one of them"),
    (["paper", "--profile", "x", "--study", "timestep", "--json", "r.json"],
     "--json is for the tables, not for --study"),
    (["paper", "--profile", "x", "--compare-readings", "--check"],
     "--check is for the tables, not for --compare-readings"),
    (["info", "missing.mcap"], "missing.mcap: no such file"),
    (["run", CDF, "--out", "/dev/null/dir"], "/dev/null/dir: cannot create the directory"),
    (["run", CDF, "--rerun", "sideways"], "Invalid value for '--rerun'"),
    (["run", CDF, "--set", "nokey"], "expected KEY=VALUE"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    code, _, err = _cli(capsys, *argv)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and message in err, err


def test_recover_refuses_a_non_mcap(tmp_path, capsys):
    junk = tmp_path / "junk.mcap.part"
    junk.write_bytes(b"not an mcap file at all")
    code, _, err = _cli(capsys, "recover", str(junk))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "junk.mcap").exists()


def test_sweep_command_writes_a_table_and_plot(tmp_path, capsys):
    sweep = tmp_path / "s.yaml"
    base = SCENARIOS / "paper" / "cgf_60.yaml"
    sweep.write_text(
        f"base: {base}\n"
        "overrides: {duration: 0.3, metrics.steady_state_from: 0.1}\n"
        "axes:\n  - {key: controller.alpha, values: [0.3, 0.7]}\n")
    code, _, err = _cli(capsys, "sweep", str(sweep), "--out", str(tmp_path), "--plot",
                          "--workers", "1")
    assert code == 0, err
    assert (tmp_path / "sweep.csv").read_text().count("\n") == 3
    assert (tmp_path / "sweep.png").stat().st_size > 1000
    code, _, err = _cli(capsys, "sweep", str(tmp_path / "missing.yaml"))
    assert code == 2 and "no such file" in err


def test_a_signal_that_comes_out_as_another_error_still_exits_as_a_signal(monkeypatch, capsys):
    import signal

    from fsmc_mj import cli
    from fsmc_mj.core import interrupts

    def import_cut_by_a_signal(**kwargs):
        try:
            raise interrupts.Interrupted(signal.SIGTERM)
        except KeyboardInterrupt as exc:  # as an extension module's init reports it
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(cli, "app", import_cut_by_a_signal)
    with pytest.raises(SystemExit) as info:
        cli.main(["list"])
    assert info.value.code == 128 + signal.SIGTERM
    assert capsys.readouterr().err == "fsmc-mj: interrupted\n"
    monkeypatch.setattr(cli, "app", lambda **kwargs: 1 / 0)
    with pytest.raises(ZeroDivisionError):  # any other error is not hidden
        cli.main(["list"])
