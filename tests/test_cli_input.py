"""Bad input and unwritable places, command by command: one line naming the file and what
is wrong, exit 2, checked before any work, nothing left behind (docs/reliability.md)."""

from __future__ import annotations

import errno
import json
import math
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import pytest
from mcap.writer import Writer

from fsmc_mj import paper as paper_mod
from fsmc_mj.core import io as fsmc_io
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.metrics import format_value
from fsmc_mj.recorders.mcap_log import load_log, log_summary
from tests.conftest import SCENARIOS, cli

CDF = SCENARIOS / "paper" / "cdf_50.yaml"
CGF = SCENARIOS / "paper" / "cgf_60.yaml"
SHORT = ["--set", "duration=0.3", "--set", "metrics.steady_state_from=0.1"]


def one_line(err: str, *names: str) -> str:
    """The one stderr line, which must name each of ``names`` exactly once."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fsmc-mj: error: "), err
    for name in names:
        assert lines[0].count(name) == 1, lines[0]
    return lines[0]


def files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


def closed_port() -> int:
    """A local port nothing listens at."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A log and the .rrd the tool writes beside it."""
    out = tmp_path_factory.mktemp("recorded")
    code, stdout, err = cli("run", CDF, "--out", out, "--json", "--rerun", "save", *SHORT)
    assert code == 0, err
    log = Path(json.loads(stdout)[0]["log"])
    return log, log.with_suffix(".rrd")


def _foreign_mcap(path: Path) -> None:
    """A valid, finished MCAP file that another tool wrote."""
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="another tool")
        schema = writer.register_schema("Msg", "jsonschema", b"{}")
        channel = writer.register_channel("/other", "json", schema)
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()


#: Inputs that are not a log: name -> (how to make it in a directory, words of the error).
NOT_LOGS: dict[str, tuple[Callable[[Path, tuple[Path, Path]], Path], str]] = {
    "empty": (lambda d, _: _write(d / "empty.mcap", b""), "not an MCAP file (empty)"),
    "random bytes": (lambda d, _: _write(d / "random.mcap", os.urandom(3000)),
                     "not an MCAP file"),
    "text": (lambda d, _: _write(d / "text.mcap", b"name: cdf_50\nduration: 1\n"),
             "not an MCAP file"),
    "rrd": (lambda d, rec: _write(d / "run.rrd", rec[1].read_bytes()),
            "not an MCAP file (a Rerun recording)"),
    "directory": (lambda d, _: _mkdir(d / "logs.mcap"), "is a directory"),
    "foreign mcap": (lambda d, _: _foreign(d / "foreign.mcap"), "not an fsmc-mj log"),
}


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def _foreign(path: Path) -> Path:
    _foreign_mcap(path)
    return path


COMMANDS = {
    "info": lambda log, d: ["info", log],
    "replay": lambda log, d: ["replay", log, "--save", d / "out" / "x.rrd"],
    "recover": lambda log, d: ["recover", log],
}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("kind", NOT_LOGS)
def test_what_is_not_a_log_is_one_line(tmp_path: Path, recorded: tuple[Path, Path],
                                       command: str, kind: str) -> None:
    make, message = NOT_LOGS[kind]
    bad = make(tmp_path, recorded)
    before = files(tmp_path)
    code, _, err = cli(*COMMANDS[command](bad, tmp_path))
    assert code == 2
    line = one_line(err, bad.name)
    if command == "recover" and kind == "foreign mcap":
        message = "not an fsmc-mj log"
    assert message in line
    assert files(tmp_path) == before and not (tmp_path / "out").exists()


def test_the_python_api_refuses_a_foreign_mcap(tmp_path: Path) -> None:
    path = _foreign(tmp_path / "foreign.mcap")
    for read in (load_log, log_summary):
        with pytest.raises(UserError, match="not an fsmc-mj log"):
            read(path)


def test_recover_on_a_finished_log_writes_nothing(tmp_path: Path,
                                                  recorded: tuple[Path, Path]) -> None:
    log = tmp_path / "done.mcap"
    log.write_bytes(recorded[0].read_bytes())
    code, _, err = cli("recover", log)
    assert code == 2 and "a finished log: nothing to recover" in one_line(err, log.name)
    assert files(tmp_path) == {log}


def test_recover_twice_names_the_log_of_the_first(tmp_path: Path,
                                                  recorded: tuple[Path, Path]) -> None:
    part = tmp_path / "cut.mcap.part"
    data = recorded[0].read_bytes()
    part.write_bytes(data[: int(len(data) * 0.8)])
    (tmp_path / "cut.mcap").write_bytes(data)  # another log of that name: kept, not it
    assert cli("recover", part)[0] == 0
    assert files(tmp_path) == {part, tmp_path / "cut.mcap", tmp_path / "cut-1.mcap"}
    code, _, err = cli("recover", part)
    assert code == 2 and "already recovered into cut-1.mcap" in one_line(err, part.name)
    assert files(tmp_path) == {part, tmp_path / "cut.mcap", tmp_path / "cut-1.mcap"}


def test_an_unfinished_log_names_the_file_once(tmp_path: Path,
                                               recorded: tuple[Path, Path]) -> None:
    part = tmp_path / "cut.mcap.part"
    part.write_bytes(recorded[0].read_bytes()[:-200])
    code, _, err = cli("info", part)
    assert code == 2 and "not a finished MCAP log" in one_line(err, part.name)


# ------------------------------------------------------------ viewers and clusters


@pytest.mark.parametrize("url", ["not a url", "closed port"])
@pytest.mark.parametrize("command", ["run", "replay"])
def test_an_unreachable_viewer_is_one_line_before_the_run(
        tmp_path: Path, recorded: tuple[Path, Path], url: str, command: str) -> None:
    if url == "closed port":
        url = f"rerun+http://127.0.0.1:{closed_port()}/proxy"
    argv = (["run", CDF, "--out", tmp_path, "--rerun", "connect", "--rerun-url", url, *SHORT]
            if command == "run" else ["replay", recorded[0], "--connect", url])
    start = time.monotonic()
    code, _, err = cli(*argv)
    assert time.monotonic() - start < 5
    line = one_line(err, url)
    assert code == 2 and ("not a Rerun gRPC URL" in line or "no Rerun viewer" in line)
    assert "Warning" not in err and files(tmp_path) == set()


def test_replay_spawn_without_a_display_is_one_line(
        recorded: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, _, err = cli("replay", recorded[0], "--spawn")
    assert code == 2 and "--spawn needs a display" in one_line(err)


SWEEP = (f"base: {CGF}\n"
         "overrides: {duration: 0.2, metrics.steady_state_from: 0.1}\n"
         "axes:\n  - {key: controller.alpha, values: [0.3, 0.7]}\n")


def _sweep_file(tmp_path: Path, text: str = SWEEP) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return path


def test_an_unreachable_ray_cluster_is_one_line_and_writes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("ray")
    address = f"127.0.0.1:{closed_port()}"
    monkeypatch.setenv("RAY_ADDRESS", address)
    sweep = _sweep_file(tmp_path)
    (tmp_path / "out").mkdir()
    start = time.monotonic()
    code, _, err = cli("sweep", sweep, "--executor", "ray", "--out", tmp_path / "out")
    assert time.monotonic() - start < 10
    assert code == 2 and "no Ray cluster reachable" in one_line(err, address)
    assert files(tmp_path) == {sweep}


@pytest.mark.parametrize(("address", "what"), [
    ("127.0.0.1", "not host:port"),
    ("not an address", "not host:port"),
    ("host:notaport", "port 'notaport' is not a number"),
    ("127.0.0.1:99999", "port '99999' is not a number"),
    ("http://127.0.0.1:8265", "a dashboard URL, not a cluster address"),
    ("grpc://127.0.0.1:6379", "unknown scheme grpc://"),
])
def test_a_malformed_ray_address_is_one_line_before_the_out_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, address: str, what: str) -> None:
    pytest.importorskip("ray")
    monkeypatch.setenv("RAY_ADDRESS", address)
    sweep = _sweep_file(tmp_path)
    code, _, err = cli("sweep", sweep, "--executor", "ray", "--out", tmp_path / "out")
    assert code == 2 and what in one_line(err, f"RAY_ADDRESS={address}")
    assert not (tmp_path / "out").exists()


def test_a_ray_cluster_that_refuses_the_token_is_one_line_and_writes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray")
    from ray.exceptions import AuthenticationError

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AuthenticationError("Authentication failed: the token does not match")

    monkeypatch.setattr(ray, "init", refuse)
    with socket.socket() as head:  # something listens at RAY_ADDRESS: the probe passes
        head.bind(("127.0.0.1", 0))
        head.listen()
        monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{head.getsockname()[1]}")
        sweep = _sweep_file(tmp_path)
        (tmp_path / "out").mkdir()
        code, _, err = cli("sweep", sweep, "--executor", "ray", "--out", tmp_path / "out")
    assert code == 2 and "cannot connect to Ray: Authentication failed" in one_line(err)
    assert files(tmp_path) == {sweep}


# ------------------------------------------------------------------ full disks


class _FullFile:
    """A file on a full disk: writing or flushing what was written fails with ENOSPC."""

    def __init__(self, file: IO[bytes]) -> None:
        self._file = file

    def write(self, data: bytes) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def flush(self) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._file, name)


def _full(path: Path, mode: str = "wb") -> IO[bytes]:
    return _FullFile(open(path, mode))  # type: ignore[return-value]


def _read_only(path: Path, mode: str = "wb") -> IO[bytes]:
    raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))


DISKS = {"ENOSPC": (_full, "No space left on device"),
         "EROFS": (_read_only, "Read-only file system")}


def _recover_input(tmp_path: Path, recorded: tuple[Path, Path]) -> list[Any]:
    part = tmp_path / "cut.mcap.part"
    part.write_bytes(recorded[0].read_bytes()[:-5000])
    return ["recover", part]


def _replay_input(tmp_path: Path, recorded: tuple[Path, Path]) -> list[Any]:
    return ["replay", recorded[0], "--save", tmp_path / "replay" / "x.rrd"]


WRITERS: dict[str, Callable[[Path, tuple[Path, Path]], list[Any]]] = {
    "paper": lambda d, _: ["paper", "--out", d / "report", "--workers", "1", "--no-figures"],
    "sweep --logs": lambda d, _: ["sweep", _sweep_file(d), "--logs", "--workers", "1",
                                  "--out", d / "table"],
    "recover": _recover_input,
    "replay --save": _replay_input,
}


@pytest.mark.parametrize("disk", DISKS)
@pytest.mark.parametrize("command", WRITERS)
def test_a_full_or_read_only_disk_is_one_line_and_leaves_nothing(
        tmp_path: Path, recorded: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch,
        command: str, disk: str) -> None:
    argv = WRITERS[command](tmp_path, recorded)
    before = files(tmp_path)
    opener, message = DISKS[disk]
    monkeypatch.setattr(fsmc_io, "open_for_writing", opener)
    start = time.monotonic()
    code, _, err = cli(*argv)
    assert time.monotonic() - start < 60
    assert code == 2 and message in one_line(err), err
    assert files(tmp_path) == before  # no .part, no table, no report, no half a log


def test_replay_save_to_a_directory_is_one_line(tmp_path: Path,
                                                recorded: tuple[Path, Path]) -> None:
    code, _, err = cli("replay", recorded[0], "--save", tmp_path)
    assert code == 2 and "is a directory, not a file" in one_line(err, str(tmp_path))
    assert files(tmp_path) == set()


# ------------------------------------------------------------------ sweep tables


#: Damage -> (the table's text after it, the error's ``file:line:``, words of the error).
DAMAGE: dict[str, tuple[Callable[[bytes], bytes], str, str]] = {
    "stray row": (lambda table: table + b"stray\n", "sweep.csv:4:", "a row of 1 cells"),
    "random bytes": (lambda table: b"\x00\xff" + os.urandom(2000), "sweep.csv:",
                     "not a sweep table"),
}


@pytest.mark.parametrize("damage", DAMAGE)
def test_a_damaged_sweep_table_is_one_line_on_resume(tmp_path: Path, damage: str) -> None:
    sweep = _sweep_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    code, _, err = cli("sweep", sweep, "--out", out, "--workers", "1")
    assert code == 0, err
    table = out / "sweep.csv"
    spoil, where, message = DAMAGE[damage]
    table.write_bytes(spoil(table.read_bytes()))
    damaged = table.read_bytes()
    code, _, err = cli("sweep", sweep, "--out", out, "--workers", "1")
    text = one_line(err, "sweep.csv")
    assert code == 2 and message in text and where in text
    assert table.read_bytes() == damaged  # left as it was


@pytest.mark.parametrize(("axes", "metric", "message"), [
    ("  - {key: controller.alpha, values: [0.3, 0.7]}\n", "bogus",
     "--metric: no metric 'bogus' (the metrics: joint1.max_abs_error, "
     "joint1.max_steady_error, joint1.rmse, "),
    ("  - {key: controller.alpha, values: [0.3, 0.7]}\n", "joint1.rms",
     "--metric: no metric 'joint1.rms' (did you mean 'joint1.rmse'? the metrics: "),
    ("  - {key: controller.alpha, values: [0.3]}\n  - {key: controller.C, values: [10]}\n"
     "  - {key: faults.0.value, values: [0.5]}\n", "joint1.rmse",
     "--plot draws one or two axes, the sweep has 3"),
])
def test_sweep_plot_options_are_checked_before_any_run(tmp_path: Path, axes: str, metric: str,
                                                       message: str) -> None:
    sweep = _sweep_file(tmp_path, SWEEP.split("axes:")[0] + "axes:\n" + axes)
    code, _, err = cli("sweep", sweep, "--plot", "--metric", metric, "--out", tmp_path / "o")
    assert code == 2 and message in one_line(err, sweep.name)
    assert files(tmp_path) == {sweep}


def test_sweep_plot_names_every_metric_a_run_has(tmp_path: Path) -> None:
    from fsmc_mj.sweep import check_plot, load_sweep, read_table, run_sweep

    sweep = load_sweep(_sweep_file(tmp_path))
    columns, _ = read_table(run_sweep(sweep, out_dir=tmp_path / "o", workers=1))
    for metric in columns[columns.index("status_reason") + 1 : -1]:
        check_plot(sweep, metric)  # every metric column of a real table passes


def test_sweep_plot_takes_a_metric_that_only_some_points_have(tmp_path: Path) -> None:
    # Only the point with a sensor fault has the measured error: the plot draws it there.
    sweep = _sweep_file(tmp_path, SWEEP.split("axes:")[0] + "axes:\n  - {key: faults, values: "
                        "[[], [{joint: joint1, sensor: position, kind: bias, value: 0.05}]]}\n")
    code, _, err = cli("sweep", sweep, "--plot", "--metric", "joint1.measured_rmse",
                       "--out", tmp_path / "o", "--workers", "1")
    assert code == 0, err
    assert (tmp_path / "o" / "sweep.png").stat().st_size > 0


# ------------------------------------------------------------------ other inputs


def test_a_non_utf8_profile_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "template.yaml").write_bytes(b"name: template\ndescription: \xff\xfe\n")
    with pytest.raises(UserError, match=r"template\.yaml: not UTF-8 text \(byte 28\)"):
        paper_mod.load_profile("template", tmp_path)


def test_paper_json_is_checked_before_any_run(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("x\n")
    start = time.monotonic()
    code, _, err = cli("paper", "--json", tmp_path / "a_file" / "r.json")
    assert time.monotonic() - start < 5
    assert code == 2 and "a_file: is a file, not a directory" in one_line(err)
    assert files(tmp_path) == {tmp_path / "a_file"}


def test_output_places_are_created_with_their_parents(tmp_path: Path,
                                                      recorded: tuple[Path, Path]) -> None:
    code, _, err = cli("run", CDF, "--out", tmp_path / "a" / "b", *SHORT)
    assert code == 0, err and len(list((tmp_path / "a" / "b").glob("*.mcap"))) == 1
    code, _, err = cli("sweep", _sweep_file(tmp_path), "--out", tmp_path / "c" / "d",
                       "--workers", "1")
    assert code == 0, err
    assert (tmp_path / "c" / "d" / "sweep.csv").is_file()
    code, _, err = cli("replay", recorded[0], "--save", tmp_path / "e" / "f" / "x.rrd")
    assert code == 0, err
    assert (tmp_path / "e" / "f" / "x.rrd").stat().st_size > 1000
    assert fsmc_io.output_file(tmp_path / "g" / "h" / "r.json") == tmp_path / "g/h/r.json"
    assert (tmp_path / "g" / "h").is_dir()


def test_sweep_out_on_a_file_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "plain.txt").write_text("x\n")
    sweep = _sweep_file(tmp_path)
    code, _, err = cli("sweep", sweep, "--out", tmp_path / "plain.txt")
    assert code == 2 and "is a file, not a directory" in one_line(err, "plain.txt")


# ------------------------------------------------------------------ the command line


def test_no_arguments_prints_the_help_and_exits_0() -> None:
    code, out, err = cli()
    assert code == 0 and err == "" and "Usage" in out and "replay" in out


def test_h_and_version() -> None:
    code, out, _ = cli("-h")
    assert code == 0 and "Usage" in out
    code, out, _ = cli("run", "-h")
    assert code == 0 and "--rerun-url" in out
    code, out, err = cli("--version")
    assert code == 0 and out.startswith("fsmc-mj ") and err == ""


def test_validate_reports_every_bad_file(tmp_path: Path) -> None:
    bad1, bad2 = tmp_path / "bad1.yaml", tmp_path / "bad2.yaml"
    bad1.write_text("duration: -1\n")
    bad2.write_bytes(b"\xff\n")
    code, out, err = cli("validate", bad1, CDF, bad2)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 2, err
    assert "bad1.yaml" in lines[0] and "bad2.yaml" in lines[1] and "not UTF-8" in lines[1]
    assert "ok:" in out and "cdf_50" in out


def test_an_infinite_metric_prints_as_inf() -> None:
    assert tuple(map(format_value, (math.inf, -math.inf, math.nan, 0.5))) == \
        ("inf", "-inf", "—", "0.5")


def test_a_python_warning_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import warnings

    from fsmc_mj import cli as cli_mod

    def warn(paths: list[Path], overrides: list[str]) -> list[Any]:
        warnings.warn("Rerun: the viewer\nwent away", RuntimeWarning, stacklevel=1)
        return []

    monkeypatch.setattr(cli_mod, "_load_all", warn)
    code, _, err = cli("run", CDF, "--out", tmp_path)
    assert code == 0 and err == "fsmc-mj: warning: Rerun: the viewer went away\n"


def test_a_fifo_as_an_output_is_refused_before_work(tmp_path: Path,
                                                    recorded: tuple[Path, Path]) -> None:
    """A rename over a device, FIFO or socket would replace it by a regular file."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for argv in (["replay", recorded[0], "--save", fifo],
                 ["replay", recorded[0], "--ros2", fifo],
                 ["bench", "fractional", "--quick", "--json", fifo],
                 ["paper", "--json", fifo, "--out", tmp_path / "out"]):
        code, _, err = cli(*argv)
        assert code == 2 and "is not a regular file" in one_line(err, str(fifo)), argv
    link = tmp_path / "to-pipe"  # as /dev/stdout leads to a pipe
    link.symlink_to(fifo.name)
    code, _, err = cli("replay", recorded[0], "--save", link)
    assert code == 2 and "is not a regular file" in one_line(err, str(link))
    assert fifo.is_fifo() and sorted(p.name for p in tmp_path.iterdir()) == ["pipe", "to-pipe"]
    for path in (fifo, link):
        with pytest.raises(UserError, match="not a regular file"):
            fsmc_io.write_atomic(path, "x")
    assert fifo.is_fifo() and link.is_symlink()


def test_an_output_symlink_is_written_through(tmp_path: Path,
                                              recorded: tuple[Path, Path]) -> None:
    """The file the link leads to is replaced; the link stays a link."""
    target, link = tmp_path / "target.rrd", tmp_path / "link.rrd"
    target.write_text("old")
    link.symlink_to(target.name)
    code, _, err = cli("replay", recorded[0], "--save", link)
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == target.name
    assert target.read_bytes()[:4] == b"RRF2"  # a Rerun recording
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.rrd", "target.rrd"]
    assert fsmc_io.write_atomic(link, "new") == target and target.read_text() == "new"
    assert link.is_symlink()


def test_an_output_that_is_the_input_or_another_output_is_refused(
        tmp_path: Path, recorded: tuple[Path, Path]) -> None:
    log = tmp_path / "good.mcap"
    log.write_bytes(recorded[0].read_bytes())
    (tmp_path / "alias.mcap").symlink_to(log.name)
    for option in ("--save", "--ros2"):
        for same in (log, tmp_path / "alias.mcap", tmp_path / "." / "good.mcap"):
            code, _, err = cli("replay", log, option, same)
            assert code == 2 and f"{option} would overwrite the log it reads" in one_line(err)
    both = tmp_path / "same.out"
    code, _, err = cli("replay", log, "--save", both, "--ros2", both)
    assert code == 2 and "--save and --ros2 name the same file" in one_line(err, str(both))
    assert log.read_bytes() == recorded[0].read_bytes() and not both.exists()
    out = tmp_path / "report"
    code, _, err = cli("paper", "--json", out / "report.json", "--out", out, "--no-figures")
    assert code == 2 and "report.json and --json name the same file" in one_line(err)
    code, _, err = cli("paper", "--json", out / "mcap" / "r.json", "--out", out)
    assert code == 2 and "--json is inside the log folder" in one_line(err)
    assert not (out / "mcap").exists() and not (out / "report.json").exists()
