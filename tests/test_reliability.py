"""Reliability (issue 8): runs that go wrong end with a status and a valid log.

Divergence ends a run as ``diverged`` (exit 1) without stopping the runs beside it;
Ctrl-C, SIGTERM and SIGHUP end it as ``interrupted`` (exit 130, 143, 129) with a complete
log; SIGKILL leaves a
``.part`` whose flushed chunks `recover` rescues; a directory that cannot be written or
a disk that fills up is one line and exit 2, and the logs finished before stay valid;
the same scenario and seed give the same bytes, with 1 worker or 2. docs/reliability.md
sums it up.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
import pytest
from mcap.reader import make_reader

from fsmc_mj import load_scenario, simulate
from fsmc_mj import paper as paper_mod
from fsmc_mj.core import interrupts
from fsmc_mj.core import io as fsmc_io
from fsmc_mj.core.result import RunResult
from fsmc_mj.recorders import mcap_log
from fsmc_mj.recorders.mcap_log import SAMPLE_TOPICS, McapRecorder, load_log, log_summary, recover
from fsmc_mj.recorders.mcap_writer import BlockWriter
from fsmc_mj.sweep import read_table
from tests.conftest import SCENARIOS, cli

PAPER = SCENARIOS / "paper"
CDF = PAPER / "cdf_50.yaml"
SHORT = ["duration=0.5", "metrics.steady_state_from=0.2"]
PERIOD = 0.001  # every paper scenario's control period
FLUSH_EVERY = 2000  # McapRecorder's default, which the CLI uses


def sets(overrides: list[str]) -> list[str]:
    return [arg for o in overrides for arg in ("--set", o)]


def same_bits(a: RunResult, b: RunResult) -> bool:
    # Bit for bit, NaN included (np.array_equal would call two NaNs different).
    return len(a) == len(b) and all(
        x.tobytes() == y.tobytes() for x, y in zip(a.arrays().values(), b.arrays().values(),
                                                   strict=True))


def assert_consistent_log(path: Path, period: float = PERIOD) -> RunResult:
    """A finished log whose channels agree: one message per sample on every sample
    channel, sample times 0, period, 2·period, … (no sample lost or written twice)."""
    summary = log_summary(path)
    counts = {summary["channels"][topic] for topic in SAMPLE_TOPICS}
    loaded = load_log(path)
    assert counts == {len(loaded)} == {summary["sample_count"]}, summary["channels"]
    np.testing.assert_allclose(loaded.t, np.arange(len(loaded)) * period, rtol=0, atol=1e-9)
    return loaded


def parts(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.part"))


def logs(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.mcap"))


# ------------------------------------------------------------------ divergence

DIVERGING = {
    # A shoulder actuator that multiplies the PD torque by 100 from t = 1.2 s: the run goes
    # past one recorder block (1000 samples) before it blows up.
    "pd gain 100": ["controller.kind=pd", "duration=3.0",
                    "faults=[{joint: joint1, kind: gain, value: 100.0, start: 1.2}]"],
    # A huge constant offset that a tiny switching gain cannot reject.
    "smc offset 5e5, k 1e-3": ["controller.kind=smc", "controller.k=0.001", "duration=3.0",
                               "faults=[{joint: joint1, kind: offset, value: 5.0e+5}]"],
}


@pytest.mark.parametrize("overrides", DIVERGING.values(), ids=DIVERGING.keys())
def test_a_diverging_run_ends_diverged_with_a_valid_log(tmp_path: Path,
                                                        overrides: list[str]) -> None:
    overrides = [*overrides, "metrics.steady_state_from=0.2"]
    expected = simulate(load_scenario(CDF, overrides))
    assert expected.status == "diverged" and "rad/s" in expected.status_reason
    assert 0 < expected.status_time < 3.0 and len(expected) < 3000

    code, out, err = cli("run", CDF, "--out", tmp_path, "--json", *sets(overrides))
    assert code == 1 and "Traceback" not in err, err
    row = json.loads(out)[0]
    assert (row["status"], row["status_time"]) == ("diverged", expected.status_time)
    assert parts(tmp_path) == [] and logs(tmp_path) == [Path(row["log"])]
    loaded = assert_consistent_log(Path(row["log"]))
    summary = log_summary(Path(row["log"]))
    assert (summary["status"], summary["status_time"]) == ("diverged", expected.status_time)
    # Metrics of the samples it had: the same as in-process, finite where defined.
    assert same_bits(loaded, expected)
    assert json.dumps(loaded.metrics, sort_keys=True) == json.dumps(expected.metrics,
                                                                    sort_keys=True)
    assert all(np.isfinite(loaded.metrics[j]["max_abs_error"]) for j in ("joint1", "joint2"))


FAULTY_PD = paper_mod.Profile(
    name="x",
    overrides={"pd": {"faults": [{"joint": "joint1", "kind": "gain", "value": 100.0}]},
               "all": {"duration": 0.5, "metrics.steady_state_from": 0.2}},
)


@pytest.fixture(scope="module")
def suite(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[list, Path]]:
    """The paper suite under `FAULTY_PD` with 1 and 2 workers: {workers: (runs, log dir)}."""
    out = {}
    for workers in (1, 2):
        log_dir = tmp_path_factory.mktemp(f"suite{workers}")
        out[workers] = (paper_mod.run_cells(paper_mod.all_cells(), FAULTY_PD, workers=workers,
                                            log_dir=log_dir), log_dir)
    return out


def test_a_diverging_cell_does_not_stop_the_suite(suite: dict[int, tuple[list, Path]]) -> None:
    runs, log_dir = suite[2]
    assert len(runs) == len(paper_mod.all_cells()) == 27
    statuses = {r.cell.key: r.result.status for r in runs}
    assert {k for k, s in statuses.items() if s == "diverged"} == {
        r.cell.key for r in runs if r.cell.controller == "pd"}
    assert {s for k, s in statuses.items() if ".PD" not in k} == {"ok"}
    # Every cell, diverged or not, has its own finished log, and the log agrees with it.
    assert parts(log_dir) == [] and len(logs(log_dir)) == 27
    for r in runs:
        loaded = assert_consistent_log(Path(r.log))
        assert loaded.status == r.result.status and same_bits(loaded, r.result)


# ------------------------------------------------------------------ determinism


def test_same_scenario_and_seed_give_identical_logs(tmp_path: Path) -> None:
    overrides = ["seed=7", *SHORT, "disturbance={kind: sinusoid, amplitude: 3.0}"]
    rows = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        code, out, err = cli("run", CDF, "--out", tmp_path / name, "--json", *sets(overrides))
        assert code == 0, err
        rows.append(json.loads(out)[0])
    assert json.dumps(rows[0]["metrics"]) == json.dumps(rows[1]["metrics"])
    first, second = (Path(r["log"]) for r in rows)

    def content(path: Path) -> dict[str, Any]:
        with open(path, "rb") as f:
            reader = make_reader(f)
            messages: dict[str, list] = {}
            for _, channel, msg in reader.iter_messages(log_time_order=False):
                messages.setdefault(channel.topic, []).append(
                    (msg.log_time, msg.publish_time, msg.sequence, msg.data))
            return {
                "messages": messages,
                "metadata": [(m.name, dict(m.metadata)) for m in reader.iter_metadata()],
                "attachments": [(a.name, a.media_type, a.create_time, a.log_time, a.data)
                                for a in reader.iter_attachments()],
            }

    a, b = content(first), content(second)
    assert set(a["messages"]) == {*SAMPLE_TOPICS, "/robot_description", "/scene"}
    # Nothing legitimately differs between the two: no field is ignored. Only the file
    # names do (a UTC timestamp), and with them the whole files are the same bytes.
    assert a == b
    assert first.read_bytes() == second.read_bytes()


def test_the_paper_suite_does_not_depend_on_the_worker_count(
        suite: dict[int, tuple[list, Path]]) -> None:
    (one, _), (two, _) = suite[1], suite[2]
    assert [r.cell for r in one] == [r.cell for r in two]
    for a, b in zip(one, two, strict=True):
        assert same_bits(a.result, b.result), a.cell.key
        assert (a.result.status, a.result.status_time) == (b.result.status, b.result.status_time)
        assert json.dumps(a.result.metrics, sort_keys=True) == json.dumps(b.result.metrics,
                                                                          sort_keys=True)


# ------------------------------------------------------------------ Ctrl-C in-process


class _SigintAt:
    """A recorder that raises SIGINT when it gets its ``at``-th block (after the MCAP
    recorder before it in the list has written the same block)."""

    def __init__(self, at: int) -> None:
        self.at, self.blocks = at, 0

    def start(self, info: Any) -> None: ...

    def write(self, chunk: RunResult) -> None:
        self.blocks += 1
        if self.blocks == self.at:
            signal.raise_signal(signal.SIGINT)

    def finish(self, result: RunResult) -> None: ...

    def abort(self) -> None: ...


def _sigint_in_the_mcap_writer(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    # Inside the MCAP writer itself, between encoding the first block of samples (the
    # second chunk: the first holds the static messages) and writing it.
    add = BlockWriter.add_block
    calls = [0]

    def add_block(self: Any, *args: Any, **kwargs: Any) -> None:
        calls[0] += 1
        if calls[0] == 2:
            signal.raise_signal(signal.SIGINT)
        add(self, *args, **kwargs)

    monkeypatch.setattr(BlockWriter, "add_block", add_block)
    return []


class _CtrlCInTheLoop:
    """A controller that is interrupted at t = 1.5 s, outside any recorder write."""

    def __init__(self, period: float) -> None:
        from fsmc_mj.core.controllers import make_controller

        scenario = load_scenario(CDF, ["controller.kind=pd"])
        self._inner = make_controller(scenario.controller, period)
        self.period = period

    def reset(self) -> None:
        self._inner.reset()

    def compute(self, t: float, q: Any, qdot: Any, ref: Any) -> Any:
        if t >= 1.5:
            raise KeyboardInterrupt
        return self._inner.compute(t, q, qdot, ref)


CTRL_C: dict[str, Callable[[pytest.MonkeyPatch], list[Any]]] = {
    "inside the MCAP writer": _sigint_in_the_mcap_writer,
    "in the recorder after the MCAP one": lambda mp: [_SigintAt(2)],
    "in the control loop": lambda mp: [],
}


@pytest.mark.parametrize("where", CTRL_C)
def test_ctrl_c_anywhere_gives_a_log_equal_to_the_result(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str) -> None:
    # Before the fix, a Ctrl-C inside a recorder's write left half a block in the log and
    # the loop wrote the block again: duplicated samples, even a corrupt message.
    scenario = load_scenario(CDF, ["controller.kind=pd", "duration=3.0", *SHORT[1:]])
    recorder = McapRecorder(tmp_path)
    extra = CTRL_C[where](monkeypatch)
    controller = _CtrlCInTheLoop(PERIOD) if where == "in the control loop" else None
    try:
        result = simulate(scenario, recorders=[recorder, *extra], controller=controller)
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C escaped simulate")
    assert result.status == "interrupted" and 1000 <= len(result) < 3000
    assert result.status_time == pytest.approx(len(result) * PERIOD)
    loaded = assert_consistent_log(recorder.path)
    assert loaded.status == "interrupted" and same_bits(loaded, result)


# ------------------------------------------------------------------ real signals

LONG_RUN = ["controller.kind=pd", "duration=60"]


@contextlib.contextmanager
def fsmc_mj_process(*argv: str | Path) -> Iterator[subprocess.Popen[str]]:
    """``fsmc-mj ARGV`` in its own process, killed if still alive at the end."""
    # Its own session: the cleanup kills its pool workers too, which hold its pipes.
    proc = subprocess.Popen([sys.executable, "-m", "fsmc_mj.cli", *map(str, argv)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)


def long_run(out: Path) -> contextlib.AbstractContextManager[subprocess.Popen[str]]:
    """``fsmc-mj run`` of a 60 s scenario in its own process, killed if still alive."""
    return fsmc_mj_process("run", PAPER / "cgf_60.yaml", "--out", out, *sets(LONG_RUN))


def wait_for_part(out: Path, proc: subprocess.Popen[str], min_bytes: int,
                  timeout: float = 90, finished: int = 0) -> Path:
    """The run's ``.part`` once it holds at least ``min_bytes`` (and ``finished`` logs
    are finished beside it)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        found = parts(out)
        try:
            if found and found[0].stat().st_size >= min_bytes and len(logs(out)) >= finished:
                return found[0]
        except FileNotFoundError:  # that log was finished meanwhile: look again
            pass
        time.sleep(0.02)
    pytest.fail(f"no .part of {min_bytes} bytes after {timeout} s")


#: What ``kill``, ``timeout``, ``docker stop`` (SIGTERM) and a closed terminal (SIGHUP)
#: send, as Ctrl-C: the exit code (128 + the signal's number) and the runs' status reason.
SIGNALS = {
    "SIGINT": (signal.SIGINT, 130, "interrupted by the user"),
    "SIGTERM": (signal.SIGTERM, 143, "interrupted by SIGTERM"),
    "SIGHUP": (signal.SIGHUP, 129, "interrupted by SIGHUP"),
}


@pytest.mark.parametrize("name", SIGNALS)
def test_a_signal_finishes_the_log_as_interrupted(tmp_path: Path, name: str) -> None:
    # Before, SIGTERM and SIGHUP killed the process and left only the .part.
    signum, code, reason = SIGNALS[name]
    with long_run(tmp_path) as proc:
        wait_for_part(tmp_path, proc, 1_500_000)  # a few chunks in: the run is well under way
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == code and "Traceback" not in err, err
    assert parts(tmp_path) == [] and len(logs(tmp_path)) == 1
    loaded = assert_consistent_log(logs(tmp_path)[0])
    summary = log_summary(logs(tmp_path)[0])
    assert summary["status"] == loaded.status == "interrupted"
    assert loaded.status_reason == reason
    assert 0 < len(loaded) < 60_000
    assert summary["status_time"] == pytest.approx(len(loaded) * PERIOD)


@pytest.mark.parametrize("workers", [1, 2])
def test_sigterm_ends_the_paper_suite_and_keeps_the_previous_logs(tmp_path: Path,
                                                                 workers: int) -> None:
    # With 2 workers the signal reaches the main process only (as from `timeout`), which
    # passes it on; with 1, the cell running in-process is interrupted and the suite
    # stops there. The new set of logs is not complete, so the previous one stays.
    previous = tmp_path / "mcap" / "previous.mcap"
    previous.parent.mkdir()
    previous.write_bytes(b"the previous suite's log")
    marker = previous.parent / paper_mod.LOG_MARKER  # a log folder `paper` wrote
    marker.write_text("")
    with fsmc_mj_process("paper", "--no-figures", "--workers", workers, "--out",
                         tmp_path) as proc:
        deadline = time.monotonic() + 60
        while not (new := sorted(tmp_path.glob(".mcap-new-*"))):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.02)
        wait_for_part(new[0], proc, 1_000_000, finished=1)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "Traceback" not in err, err
    assert [p.name for p in tmp_path.iterdir()] == ["mcap"]  # no report, no new set
    assert set(previous.parent.iterdir()) == {previous, marker}
    assert previous.read_bytes() == b"the previous suite's log"


def test_sighup_ends_a_sweep_with_its_table_and_logs(tmp_path: Path) -> None:
    sweep = SCENARIOS / "sweeps" / "cgf_fsmc_alpha.yaml"
    with fsmc_mj_process("sweep", sweep, "--logs", "--workers", 2, "--out", tmp_path) as proc:
        wait_for_part(tmp_path / "mcap", proc, 500_000, finished=2)
        proc.send_signal(signal.SIGHUP)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 129 and "Traceback" not in err, err
    assert parts(tmp_path) == parts(tmp_path / "mcap") == []
    _, rows = read_table(tmp_path / "sweep.csv")
    assert 0 < len(rows) < 30 and {r["status"] for r in rows} == {"ok"}  # done ones only
    statuses = {load_log(path).status for path in logs(tmp_path / "mcap")}
    assert statuses == {"ok", "interrupted"}


class _SignalAt:
    """A recorder that sends this process ``signum`` in its ``start`` or ``finish``."""

    def __init__(self, signum: int, when: str) -> None:
        self.signum, self.when = signum, when

    def start(self, info: Any) -> None:
        if self.when == "start":
            signal.raise_signal(self.signum)

    def write(self, chunk: RunResult) -> None: ...

    def finish(self, result: RunResult) -> None:
        if self.when == "finish":
            signal.raise_signal(self.signum)

    def abort(self) -> None: ...


def test_a_signal_as_a_run_starts_waits_for_its_loop(tmp_path: Path) -> None:
    # Raised in the middle of a recorder's start, it would leave a .part.
    scenario = load_scenario(CDF, ["controller.kind=pd", *SHORT])
    recorder = McapRecorder(tmp_path)
    with interrupts.handled():
        result = simulate(scenario, recorders=[recorder, _SignalAt(signal.SIGTERM, "start")])
    assert (result.status, result.status_reason, len(result)) == (
        "interrupted", "interrupted by SIGTERM", 0)
    assert parts(tmp_path) == [] and load_log(recorder.path).status == "interrupted"


def test_a_signal_as_a_run_finishes_is_raised_once_its_logs_are(tmp_path: Path) -> None:
    scenario = load_scenario(CDF, ["controller.kind=pd", *SHORT])
    recorder = McapRecorder(tmp_path)
    with interrupts.handled(), pytest.raises(interrupts.Interrupted) as info:
        simulate(scenario, recorders=[recorder, _SignalAt(signal.SIGHUP, "finish")])
    # A pool worker's comes back pickled (it broke the pool when it could not be read).
    assert pickle.loads(pickle.dumps(info.value)).signum == info.value.signum == signal.SIGHUP
    loaded = assert_consistent_log(recorder.path)
    assert loaded.status == "ok" and len(loaded) == scenario.n_samples


def test_sigkill_leaves_a_part_that_recover_rescues(tmp_path: Path) -> None:
    out, snapshot = tmp_path / "out", tmp_path / "snapshot"
    out.mkdir()
    snapshot.mkdir()
    with long_run(out) as proc:
        part = wait_for_part(out, proc, 2_000_000)
        # What is on disk now is a prefix of what the kill will leave: its samples are the
        # least the recovery must give back.
        early = snapshot / part.name
        shutil.copyfile(part, early)
        time.sleep(0.3)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert logs(out) == [] and parts(out) == [part]
    flushed = len(load_log(recover(early)))
    assert flushed >= FLUSH_EVERY  # 2 MB on disk hold at least the first flush

    code, stdout, err = cli("recover", part)
    assert code == 0, err
    recovered_path = out / part.name.removesuffix(".part")
    assert logs(out) == [recovered_path]
    assert f"recovered:{recovered_path}" in "".join(stdout.split())  # rich wraps long lines
    recovered = assert_consistent_log(recovered_path)
    assert recovered.status == "interrupted" and log_summary(recovered_path)["status"] == \
        "recovered"
    assert flushed <= len(recovered) < 60_000
    # Every recovered sample is the one the run computed (the run is deterministic).
    again = [*LONG_RUN, f"duration={len(recovered) * PERIOD!r}"]
    assert same_bits(recovered, simulate(load_scenario(PAPER / "cgf_60.yaml", again)))


# ------------------------------------------------------------------ output problems


def _refuse_probe(monkeypatch: pytest.MonkeyPatch, out: Path) -> None:
    # As root chmod does not stop writes: make the CLI's write probe fail as it would.
    def refuse(path: Path, mode: str = "wb") -> IO[bytes]:
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))

    monkeypatch.setattr(fsmc_io, "open_for_writing", refuse)


def _chmod_readonly(monkeypatch: pytest.MonkeyPatch, out: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root writes into a 0o500 directory: the probe variant covers it")
    out.chmod(0o500)  # pytest's tmp_path cleanup restores the mode to delete it


def _create_fails(monkeypatch: pytest.MonkeyPatch, out: Path) -> None:
    # The probe passes but the log cannot be created (the disk filled up in between).
    def create(*args: Any, **kwargs: Any) -> tuple[Path, IO[bytes]]:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(mcap_log, "create_part", create)


UNWRITABLE = {
    "chmod 0o500": (_chmod_readonly, "not writable: Permission denied"),
    "write probe refused": (_refuse_probe, "not writable: Permission denied"),
    "log creation fails": (_create_fails, "No space left on device"),
}


@pytest.mark.parametrize("where", UNWRITABLE)
def test_an_unwritable_output_directory_is_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str) -> None:
    make_unwritable, message = UNWRITABLE[where]
    make_unwritable(monkeypatch, tmp_path)
    code, _, err = cli("run", CDF, "--out", tmp_path, *sets(SHORT))
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("what", "message"), [
    ("a_file", "a_file: is a file, not a directory"),
    ("a_file/nested", "a_file/nested: cannot create the directory: a parent is a file"),
])
def test_a_file_where_the_output_directory_goes_is_one_line(tmp_path: Path, what: str,
                                                             message: str) -> None:
    (tmp_path / "a_file").write_text("not a directory\n")
    code, _, err = cli("run", CDF, "--out", tmp_path / what, *sets(SHORT))
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # nothing created


class FullDisk:
    """A log file on a disk that fills up after ``limit`` bytes: a write past it fails with
    ENOSPC. ``synced`` holds the size at each flush, i.e. what the OS certainly has."""

    def __init__(self, file: IO[bytes], limit: float) -> None:
        self._file, self._limit = file, limit
        self.written = 0
        self.synced: list[int] = []

    def write(self, data: bytes) -> int:
        if self.written + len(data) > self._limit:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.written += len(data)
        return self._file.write(data)

    def flush(self) -> None:
        self.synced.append(self.written)
        self._file.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._file, name)


THREE = [PAPER / f"cdf_{n}.yaml" for n in (50, 100, 200)]
# 4500 samples: flushes at 2000 and 4000 samples, the last 500 written by finish.
THREE_SETS = ["controller.kind=pd", "duration=4.5", "metrics.steady_state_from=0.2"]


@contextlib.contextmanager
def full_disk_for(monkeypatch: pytest.MonkeyPatch, prefix: str, limit: float
                  ) -> Iterator[list[FullDisk]]:
    """Logs whose name starts with ``prefix`` go to a `FullDisk` of ``limit`` bytes."""
    create = mcap_log.create_part
    disks: list[FullDisk] = []

    def create_on_a_full_disk(*args: Any, **kwargs: Any) -> tuple[Path, Any]:
        final, file = create(*args, **kwargs)
        if not final.name.startswith(prefix):
            return final, file
        disks.append(FullDisk(file, limit))
        return final, disks[-1]

    monkeypatch.setattr(mcap_log, "create_part", create_on_a_full_disk)
    yield disks
    monkeypatch.setattr(mcap_log, "create_part", create)


@pytest.fixture(scope="module")
def third_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunResult, list[int]]:
    """The third run of `THREE` as it should be, and its log's size at each flush."""
    recorder = McapRecorder(tmp_path_factory.mktemp("reference"))
    with pytest.MonkeyPatch.context() as mp, full_disk_for(mp, "cdf_200", float("inf")) as disks:
        result = simulate(load_scenario(THREE[2], THREE_SETS), recorders=[recorder])
    # start, 2000 and 4000 samples, the last 500 (finish), the summary (commit)
    assert len(disks[0].synced) == 5
    return result, disks[0].synced


# when the disk fills up -> (bytes it holds, from the flush offsets; samples flushed by then)
FULL_AT: dict[str, tuple[Callable[[list[int]], int], int]] = {
    "start": (lambda synced: synced[0] // 2, 0),
    "mid-run": (lambda synced: (synced[1] + synced[2]) // 2, 2000),
    "finish": (lambda synced: synced[-1] - 100, 4000),
}


@pytest.mark.parametrize("when", FULL_AT)
def test_a_full_disk_is_one_line_and_keeps_the_logs_before(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        third_run: tuple[RunResult, list[int]], when: str) -> None:
    reference, synced = third_run
    limit, flushed = FULL_AT[when][0](synced), FULL_AT[when][1]
    with full_disk_for(monkeypatch, "cdf_200", limit) as disks:
        # With a Rerun recording beside each log: the failure must not leave its .part.
        code, _, err = cli("run", *THREE, "--out", tmp_path, "--rerun", "save",
                           *sets(THREE_SETS))
    assert code == 2 and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "'cdf_200'" in lines[0] and "No space left on device" in lines[0]
    disks[0].close()  # as the process's exit would: what the OS was given reaches the file

    # The runs before are finished, whole and valid.
    finished = logs(tmp_path)
    assert {p.name.split("-")[0] for p in finished} == {"cdf_50", "cdf_100"}
    assert sorted(tmp_path.glob("*.rrd")) == [p.with_suffix(".rrd") for p in finished]
    for path in finished:
        loaded = assert_consistent_log(path)
        assert loaded.status == "ok" and len(loaded) == len(reference)
    # The third never appears under a final name. A start that failed leaves nothing;
    # after that, the .part holds every flushed sample, as computed.
    if when == "start":
        assert parts(tmp_path) == [] and "recover" not in lines[0]
        return
    (part,) = parts(tmp_path)
    assert "(the .part is kept for `fsmc-mj recover`)" in lines[0]
    rescued = load_log(recover(part))
    assert flushed <= len(rescued) <= len(reference)
    assert same_bits(rescued, reference.window(0, len(rescued)))


def _forked_children(proc: subprocess.Popen[str]) -> list[str]:
    """The children of ``proc`` that are forks of it (its process pool's workers), not
    the programs it runs (git): a fork that is still one 0.3 s later (a program's fork
    carries the parent's command line only until its exec)."""
    own = Path(f"/proc/{proc.pid}/cmdline").read_bytes()

    def forks() -> set[str]:
        kids = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        with contextlib.suppress(OSError):  # a child that ended meanwhile
            return {k for k in kids if Path(f"/proc/{k}/cmdline").read_bytes() == own}
        return set()

    first = forks()
    if not first:
        return []
    time.sleep(0.3)
    return sorted(first & forks())


def test_a_signal_before_the_command_starts_is_one_line(monkeypatch, capsys) -> None:
    from fsmc_mj import cli as cli_mod

    def interrupted(**_kwargs):  # as a SIGTERM while typer builds the command
        raise interrupts.Interrupted(signal.SIGTERM)

    monkeypatch.setattr(cli_mod, "app", interrupted)
    monkeypatch.setattr(interrupts, "_last", None)  # restored after: the signal is this test's
    with pytest.raises(SystemExit) as info:
        cli_mod.main(["calibrate"])
    assert info.value.code == 143
    assert capsys.readouterr().err == "fsmc-mj: interrupted\n"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_sigterm_ends_a_calibration_in_one_line_without_a_profile(tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    profile = tmp_path / "calibrated.yaml"
    with fsmc_mj_process("calibrate", "--trials", 30, "--workers", 2, "--out",
                         profile) as proc:
        deadline = time.monotonic() + 60
        while not _forked_children(proc):  # the first trial's pool: a trial is under way
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.02)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.splitlines() == [f"fsmc-mj: interrupted: no profile written to {profile}"]
    assert list(tmp_path.iterdir()) == []
