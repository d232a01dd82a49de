"""The all-ROS 2 flavour of the MCAP log (``--ros2``): every channel ROS 2 CDR, read by
rosbags with no type registered by hand, and by `load_log` bit for bit."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.highlevel import AnyReader, AnyReaderError

from fsmc_mj import paper
from fsmc_mj.cli import main
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import load_scenario
from fsmc_mj.core.sim import simulate
from fsmc_mj.recorders import log_time_ns, mcap_log, ros2
from fsmc_mj.recorders.mcap_log import (
    FAULT_TOPIC,
    FLAT_TOPICS,
    McapRecorder,
    convert_log,
    load_log,
    log_summary,
    recover,
)
from fsmc_mj.recorders.urdf import FramePoses, urdf_from_model
from fsmc_mj.sweep import run_sweep
from tests.conftest import PAPER_JOINTS, SCENARIOS, base_scenario

PAPER = SCENARIOS / "paper"
#: cgf_40 with its two faults acting in windows; 2.5 s make two chunks of 2000 samples.
SCENARIO = PAPER / "cgf_40.yaml"
SHORT = ["duration=2.5", "metrics.steady_state_from=1.0", "faults.0.start=1.0",
         "faults.1.end=2.0"]
RNG = np.random.default_rng(5)
SAMPLE_CHANNELS = {"/joint_states", "/tf", *FLAT_TOPICS}
FLAT_MESSAGES = mcap_log.flat_messages(PAPER_JOINTS)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunResult, Path, Path]:
    """One run recorded in both flavours: its result, the default log, the ROS 2 log."""
    out = tmp_path_factory.mktemp("ros2")
    default, flavoured = McapRecorder(out / "default"), McapRecorder(out / "ros2", ros2=True)
    result = simulate(load_scenario(SCENARIO, SHORT), recorders=[default, flavoured])
    assert default.path is not None and flavoured.path is not None
    return result, default.path, flavoured.path


def same_bits(a: RunResult, b: RunResult) -> bool:
    return all(x.dtype == y.dtype and x.tobytes() == y.tobytes()
               for x, y in zip(a.arrays().values(), b.arrays().values(), strict=True))


def rosbags_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of every channel as rosbags decodes it: (log time, message)."""
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:
        for connection, timestamp, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((timestamp, message))
    return out


def profile(path: Path) -> str:
    with open(path, "rb") as f:
        return make_reader(f).get_header().profile


# ----------------------------------------------------------------- the encoders


def _encoder(type_name: str, msgdef: str):
    return serialize_dynamic(type_name, msgdef)[type_name]


def _stamp(ns: int) -> dict[str, int]:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


def test_tf_messages_are_mcap_ros2_cdr() -> None:
    n, frames = 50, 3
    stamps = np.concatenate(([0, 999_999_999], RNG.integers(0, 10**12, n - 2)))
    positions = RNG.standard_normal((n, frames, 3))
    quats = RNG.standard_normal((n, frames, 4))
    parents, children = ["world", "link1", "a_long_frame_name"], ["link1", "l2", "tip"]
    encoded = ros2.tf_message(stamps, parents, children, positions, quats).strings()
    encode = _encoder("tf2_msgs/msg/TFMessage", ros2.TF_MESSAGE_MSGDEF)
    for k, raw in enumerate(encoded):
        transforms = [{
            "header": {"stamp": _stamp(stamps[k]), "frame_id": parents[i]},
            "child_frame_id": children[i],
            "transform": {
                "translation": dict(zip("xyz", positions[k, i].tolist(), strict=True)),
                "rotation": dict(zip("wxyz", quats[k, i].tolist(), strict=True)),
            },
        } for i in range(frames)]
        assert raw == encode({"transforms": transforms})


@pytest.mark.parametrize("flags", [0, 3])
@pytest.mark.parametrize("message", list(FLAT_MESSAGES))
def test_signal_messages_are_mcap_ros2_cdr(message: str, flags: int) -> None:
    fields = ("t", *FLAT_MESSAGES[message])
    n = 40
    stamps = RNG.integers(0, 10**11, n)
    values = RNG.standard_normal((n, len(fields)))
    values[0, :3] = [-0.0, np.inf, 5e-324]
    active = RNG.random((n, flags)) < 0.5
    with_flags = message == "Fault"
    rows, at = ros2.signal(stamps, values, active if with_flags else None)
    encode = _encoder(f"fsmc_mj_msgs/msg/{message}", mcap_log._signal_msgdef(message, PAPER_JOINTS))
    for k, raw in enumerate(rows.strings()):
        body = {ros2.field_name(f): float(v) for f, v in zip(fields, values[k], strict=True)}
        if with_flags:
            body["active"] = active[k].tolist()
        expected = encode({"header": {"stamp": _stamp(stamps[k]), "frame_id": ""}, **body})
        assert raw == expected
        assert np.frombuffer(raw, "<f8", len(fields), at).tobytes() == values[k].tobytes()


def test_a_string_message_is_mcap_ros2_cdr() -> None:
    text = "<robot name='é'>" + "x" * 5000
    encode = _encoder("std_msgs/msg/String", ros2.STRING_MSGDEF)
    assert ros2.string_message(text) == encode({"data": text})


# ----------------------------------------------------------------- the log


def test_every_channel_is_ros2_cdr(runs: tuple[RunResult, Path, Path]) -> None:
    _, default, path = runs
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/robot_description", "/tf_static", *SAMPLE_CHANNELS}
    assert {c.message_encoding for c in channels.values()} == {"cdr"}
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    types = {topic: summary.schemas[c.schema_id].name for topic, c in channels.items()}
    assert types["/joint_states"] == "sensor_msgs/msg/JointState"
    assert types["/tf"] == types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert types["/robot_description"] == "std_msgs/msg/String"
    assert types["/fault"] == "fsmc_mj_msgs/msg/Fault"
    # The default log is what it was: rosbags refuses it.
    assert profile(default) == ""
    with pytest.raises(AnyReaderError, match="Profile is not ros2"), AnyReader([default]):
        pass


def test_rosbags_reads_every_channel_with_load_logs_values(
    runs: tuple[RunResult, Path, Path],
) -> None:
    result, default, path = runs
    loaded = load_log(path)
    messages = rosbags_messages(path)
    assert set(messages) == {"/robot_description", "/tf_static", *SAMPLE_CHANNELS}
    n = len(loaded)
    assert all(len(messages[topic]) == n for topic in SAMPLE_CHANNELS)
    stamps = log_time_ns(loaded.t)

    def stamp_ns(message: object) -> int:
        return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec

    for topic in SAMPLE_CHANNELS:
        assert [t for t, _ in messages[topic]] == stamps.tolist()
        headers = ([tr for tr in m.transforms] if topic == "/tf" else [m]
                   for _, m in messages[topic])
        assert [{stamp_ns(h) for h in group} for group in headers] == [{s} for s in stamps]

    states = [m for _, m in messages["/joint_states"]]
    assert all(list(m.name) == ["joint1", "joint2"] for m in states)
    for field, array in (("position", loaded.q), ("velocity", loaded.qdot),
                         ("effort", loaded.tau_applied)):
        np.testing.assert_array_equal(np.array([getattr(m, field) for m in states]), array)

    # /tf moves the frames a joint moves; /tf_static holds the fixed one, at t = 0.
    info_model = mcap_log.run_info(path)[0].model
    poses = FramePoses(info_model)
    positions, quats = poses.local(loaded.q)
    moving = [poses.frames.index(f) for f in ("link1", "link2")]
    for k, (_, message) in enumerate(messages["/tf"]):
        pairs = [(tr.header.frame_id, tr.child_frame_id) for tr in message.transforms]
        assert pairs == [("world", "link1"), ("link1", "link2")]
        got = np.array([[tr.transform.translation.x, tr.transform.translation.y,
                         tr.transform.translation.z, tr.transform.rotation.w,
                         tr.transform.rotation.x, tr.transform.rotation.y,
                         tr.transform.rotation.z] for tr in message.transforms])
        np.testing.assert_array_equal(got[:, :3], positions[k, moving])
        np.testing.assert_array_equal(got[:, 3:], quats[k, moving])
    ((time_ns, static),) = messages["/tf_static"]
    (fixed,) = static.transforms
    assert time_ns == 0 and (fixed.header.frame_id, fixed.child_frame_id) == ("link2", "tip")
    tip = poses.frames.index("tip")
    np.testing.assert_array_equal(
        [fixed.transform.translation.x, fixed.transform.translation.y,
         fixed.transform.translation.z], positions[0, tip])
    ((_, description),) = messages["/robot_description"]
    assert description.data == urdf_from_model(info_model)

    # The signals: t and every field, as load_log returns them (and /lyapunov, which
    # load_log does not return, as the default log has it).
    arrays = {**loaded.arrays(), "lyapunov": _default_lyapunov(default)}
    for topic, (message, sources) in FLAT_TOPICS.items():
        fields = ("t", *(ros2.field_name(f) for f in FLAT_MESSAGES[message]))
        got = np.array([[getattr(m, f) for f in fields] for _, m in messages[topic]])
        expected = np.column_stack([loaded.t, *(arrays[s] for s in sources)])
        assert got.tobytes() == expected.tobytes(), topic
    active = np.array([m.active for _, m in messages[FAULT_TOPIC]])
    np.testing.assert_array_equal(active, loaded.fault_active)
    assert loaded.fault_active.any() and not loaded.fault_active.all()
    assert same_bits(loaded, result)


def _default_lyapunov(path: Path) -> np.ndarray:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory()])
        return np.array([[m.V, m.V_dot] for *_, m in reader.iter_decoded_messages(["/lyapunov"])])


@pytest.mark.parametrize("reader", ["message indexes", "mcap's decoders"])
def test_load_log_reads_the_ros2_log_exactly(
    runs: tuple[RunResult, Path, Path], reader: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    result, _, path = runs

    def unused(*args: object) -> None:
        raise AssertionError("the log was not read through its message indexes")

    if reader == "mcap's decoders":
        monkeypatch.setattr(mcap_log, "channel_payloads", lambda *args: None)
    else:
        monkeypatch.setattr(mcap_log, "_arrays_from_messages", unused)
    loaded = load_log(path)
    assert len(loaded) == len(result) == 2500
    assert same_bits(loaded, result)
    assert (loaded.status, loaded.status_time, loaded.status_reason, loaded.scenario_name) == (
        result.status, result.status_time, result.status_reason, result.scenario_name)
    assert json.dumps(loaded.metrics) == json.dumps(result.metrics)


def test_a_run_without_faults_loads_through_the_message_indexes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    recorder = McapRecorder(tmp_path, ros2=True)
    result = simulate(load_scenario(base_scenario()), recorders=[recorder])
    assert recorder.path is not None and result.fault_active.shape == (2000, 0)
    monkeypatch.setattr(mcap_log, "_arrays_from_messages", None)  # not called
    assert same_bits(load_log(recorder.path), result)
    assert all(len(m.active) == 0 for _, m in rosbags_messages(recorder.path)[FAULT_TOPIC])


def test_metadata_attachments_and_summary_are_the_default_logs(
    runs: tuple[RunResult, Path, Path],
) -> None:
    _, default, path = runs

    def records(log: Path) -> tuple[list, list]:
        with open(log, "rb") as f:
            reader = make_reader(f)
            return ([(m.name, m.metadata) for m in reader.iter_metadata()],
                    [(a.name, a.media_type, a.data) for a in reader.iter_attachments()])

    assert records(path) == records(default)
    a, b = log_summary(path), log_summary(default)
    assert a.pop("channels").keys() - b.pop("channels").keys() == {"/tf_static"}
    assert (a.pop("profile"), b.pop("profile")) == ("ros2", "")
    assert a == b and a["sample_count"] == 2500 and len(a["faults"]) == 2


def test_converting_a_log_gives_the_file_the_run_wrote(
    runs: tuple[RunResult, Path, Path], tmp_path: Path
) -> None:
    _, default, path = runs
    assert convert_log(default, tmp_path / "a" / "x.mcap").read_bytes() == path.read_bytes()
    back = convert_log(path, tmp_path / "y.mcap", ros2=False)
    assert back.read_bytes() == default.read_bytes()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "x.mcap", "y.mcap"]


# ----------------------------------------------------------------- entry points


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        main(list(argv))
    out, err = capsys.readouterr()
    return info.value.code, out, err


def test_run_info_and_replay_on_the_command_line(
    runs: tuple[RunResult, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _cli(capsys, "run", str(SCENARIO), "--out", str(tmp_path),
                          "--ros2", "--json", *(a for s in SHORT for a in ("--set", s)))
    assert code == 0, err
    log = Path(json.loads(out)[0]["log"])
    assert profile(log) == "ros2"
    assert same_bits(load_log(log), runs[0])
    code, out, err = _cli(capsys, "info", str(log))
    assert code == 0 and "samples:   2500" in out, err

    rrd = tmp_path / "ros2.rrd"
    code, out, err = _cli(capsys, "replay", str(log), "--save", str(rrd))
    assert code == 0 and rrd.stat().st_size > 0, err

    converted = tmp_path / "converted.mcap"
    code, out, err = _cli(capsys, "replay", str(runs[1]), "--ros2", str(converted))
    assert code == 0, err
    assert profile(converted) == "ros2" and same_bits(load_log(converted), runs[0])

    for target, problem in ((runs[1], "--ros2 would overwrite the log it reads"),
                            (tmp_path, "is a directory, not a file")):
        code, _, err = _cli(capsys, "replay", str(runs[1]), "--ros2", str(target))
        assert code == 2 and problem in err and len(err.strip().splitlines()) == 1, err
    code, _, err = _cli(capsys, "sweep", str(tmp_path / "none.yaml"), "--ros2")
    assert code == 2 and "--ros2" in err and "--logs" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("failing_flush", [1, 2, 3])
def test_a_full_disk_during_conversion_leaves_nothing(
    runs: tuple[RunResult, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch, failing_flush: int,
) -> None:
    """ENOSPC at the start, at a chunk or at the end: one line, exit 2, no file left."""
    calls = []
    flush = McapRecorder._flush

    def full(self: McapRecorder) -> None:
        calls.append(1)
        if len(calls) == failing_flush:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        flush(self)

    monkeypatch.setattr(McapRecorder, "_flush", full)
    out = tmp_path / "out.mcap"
    code, _, err = _cli(capsys, "replay", str(runs[1]), "--ros2", str(out))
    assert code == 2 and "No space left on device" in err and str(out) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_sweep_and_paper_write_ros2_logs(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(f"base: {SCENARIO}\noverrides: {{duration: 0.3, "
                     "metrics.steady_state_from: null}\n"
                     "axes: [{key: faults.0.value, values: [0.2, 0.6]}]\n")
    run_sweep(sweep, out_dir=tmp_path / "sweep", logs=True, ros2=True)
    logs = sorted((tmp_path / "sweep" / "mcap").glob("*.mcap"))
    assert len(logs) == 2 and {profile(p) for p in logs} == {"ros2"}

    short = paper.Profile(name="short", overrides={"all": {
        "duration": 0.3, "metrics.steady_state_from": 0.1}})
    (cell,) = paper.run_cells([paper.Cell("table1", "CGF60", "fsmc")], short, workers=1,
                              log_dir=tmp_path / "paper", ros2=True)
    assert cell.log is not None and profile(Path(cell.log)) == "ros2"
    assert same_bits(load_log(Path(cell.log)), cell.result)


def test_a_killed_ros2_run_is_recovered(tmp_path: Path) -> None:
    """A real SIGKILL of ``fsmc-mj run --ros2``: `recover` gives a ros2 log that rosbags
    reads, its samples those the run computed."""
    out = tmp_path / "out"
    out.mkdir()
    long_run = ["controller.kind=pd", "duration=60"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "fsmc_mj.cli", "run", str(PAPER / "cgf_60.yaml"), "--out",
         str(out), "--ros2", *(a for s in long_run for a in ("--set", s))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 90
        part = None
        while time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            found = list(out.glob("*.mcap.part"))
            if found and found[0].stat().st_size >= 2_000_000:
                part = found[0]
                break
            time.sleep(0.02)
        assert part is not None, "no .part of 2 MB"
        early = tmp_path / part.name
        shutil.copyfile(part, early)  # at least what the kill leaves
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL and not list(out.glob("*.mcap"))
    minimum = len(load_log(recover(early)))
    recovered = recover(part)
    assert profile(recovered) == "ros2" and log_summary(recovered)["status"] == "recovered"
    loaded = load_log(recovered)
    assert 2000 <= minimum <= len(loaded) < 60_000 and loaded.status == "interrupted"
    messages = rosbags_messages(recovered)
    assert all(len(messages[topic]) == len(loaded) for topic in SAMPLE_CHANNELS)
    ts = np.array([m.t for _, m in messages["/reference"]])
    assert ts.tobytes() == loaded.t.tobytes()
    again = [*long_run, f"duration={len(loaded) * 0.001!r}"]
    assert same_bits(loaded, simulate(load_scenario(PAPER / "cgf_60.yaml", again)))
