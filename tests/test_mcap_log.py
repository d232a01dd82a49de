"""MCAP logs: exact round trip, crash safety and recovery, the channel contract, and
what Foxglove/Rerun decoders make of the file."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import create_part
from fsmc_mj.core.recording import RunInfo
from fsmc_mj.core.result import JOINT_ARRAYS, RunResult
from fsmc_mj.recorders import mcap_log
from fsmc_mj.recorders.mcap_log import (
    FLAT_TOPICS,
    METRICS_METADATA,
    RUN_METADATA,
    RUN_START_METADATA,
    McapRecorder,
    load_log,
    log_summary,
    recover,
)
from fsmc_mj.recorders.urdf import FramePoses, urdf_from_model
from tests.conftest import PAPER_JOINTS, make_run_info, quat_matrix

# Stand-in with the same names, used until models/two_link.xml exists.
N = 3000


FAULT_LABELS = ("0: gain joint1 [1, 2) s", "1: offset joint2 [0, ∞) s", "2: noise joint1 [0, ∞) s")


@pytest.fixture(scope="module")
def info() -> RunInfo:
    return make_run_info(FAULT_LABELS, host="ci")


@pytest.fixture(scope="module")
def result() -> RunResult:
    rng = np.random.default_rng(20240607)
    arrays = {name: rng.standard_normal((N, 2)) for name in JOINT_ARRAYS}
    # Values a lossy path would not keep bit for bit.
    arrays["disturbance"][:4] = [[-0.0, np.inf], [-np.inf, 5e-324], [1e308, -1e-308], [np.nan, 0]]
    arrays["tau_applied"][0] = [-0.0, 5e-324]
    # Irregular times: t must survive as doubles, not be rebuilt from nanoseconds.
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, N))
    return RunResult(
        t=t,
        **arrays,
        fault_active=rng.random((N, len(FAULT_LABELS))) < 0.5,
        status="diverged",
        status_time=float(t[-1]),
        status_reason="|q| exceeded 100 rad",
        metrics={
            "joint1": {"rmse": 0.125, "settling_time": math.inf},
            "joint2": {"rmse": 1 / 3},
            "energy": 12.5,
        },
        scenario_name="unit test",
    )


def record(
    out_dir: Path, info: RunInfo, result: RunResult, *, block: int = 700, flush_every: int = 1000
) -> Path:
    """Feed ``result`` to a recorder in blocks of ``block`` samples, as `simulate` does."""
    rec = McapRecorder(out_dir, flush_every=flush_every)
    rec.start(info)
    for start in range(0, len(result), block):
        rec.write(result.window(start, start + block))
    rec.finish(result)
    assert rec.path is not None
    return rec.path


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory, info: RunInfo, result: RunResult) -> Path:
    return record(tmp_path_factory.mktemp("log"), info, result)


def bit_identical(a: RunResult, b: RunResult) -> bool:
    return all(
        x.dtype == y.dtype and x.tobytes() == y.tobytes()
        for x, y in zip(a.arrays().values(), b.arrays().values(), strict=True)
    )


def raw_messages(path: Path) -> dict[str, list[tuple[int, int, bytes]]]:
    """(log_time, publish_time, data) of every message, per topic, in file order."""
    out: dict[str, list[tuple[int, int, bytes]]] = {}
    with open(path, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((msg.log_time, msg.publish_time, msg.data))
    return out


def metadata_records(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


@pytest.mark.parametrize("reader", ["message indexes", "mcap's decoders"])
def test_round_trip_is_exact(log: Path, result: RunResult, reader: str,
                             monkeypatch: pytest.MonkeyPatch) -> None:
    def unused(*args: object) -> None:
        raise AssertionError("the log was not read through its message indexes")

    if reader == "mcap's decoders":
        monkeypatch.setattr(mcap_log, "channel_payloads", lambda *args: None)
    else:  # a log of McapRecorder's never needs the decoders
        monkeypatch.setattr(mcap_log, "_arrays_from_messages", unused)
    loaded = load_log(log)
    assert len(loaded) == N
    assert bit_identical(loaded, result)
    assert (loaded.status, loaded.status_time, loaded.status_reason) == (
        result.status,
        result.status_time,
        result.status_reason,
    )
    assert loaded.metrics == result.metrics
    assert loaded.scenario_name == result.scenario_name


def test_a_log_written_message_by_message_loads_through_mcaps_decoders(
    tmp_path: Path, log: Path, result: RunResult
) -> None:
    # The same messages through mcap.Writer, the flat ones re-serialised by protobuf
    # (which leaves zero doubles out): the channels' messages differ in length, so the
    # array reader declines and load_log decodes message by message.
    other = tmp_path / "other.mcap"
    with open(log, "rb") as src, open(other, "wb") as dst:
        reader = make_reader(src)
        writer = Writer(dst)
        writer.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                                schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    dict(channel.metadata))
            data = message.data
            if channel.topic in FLAT_TOPICS:
                cls = mcap_log.flat_types(PAPER_JOINTS)[FLAT_TOPICS[channel.topic][0]]
                data = cls.FromString(data).SerializeToString()
            writer.add_message(channels[channel.id], message.log_time, data,
                               message.publish_time, message.sequence)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, dict(record.metadata))
        writer.finish()
    with open(other, "rb") as f:
        summary = make_reader(f).get_summary()
        assert mcap_log.channel_payloads(f, summary, list(FLAT_TOPICS)) is None
    assert bit_identical(load_log(other), result)


def test_final_file_appears_only_after_finish(
    tmp_path: Path, info: RunInfo, result: RunResult
) -> None:
    rec = McapRecorder(tmp_path)
    rec.start(info)
    assert rec.path is not None
    assert re.fullmatch(r"unit_test-\d{8}T\d{6}_\d{6}\.mcap", rec.path.name)
    part = rec.path.with_name(rec.path.name + ".part")
    rec.write(result.window(0, 500))
    assert part.exists() and not rec.path.exists()
    rec.finish(result)
    assert rec.path.exists()
    assert list(tmp_path.glob("*.part")) == []
    assert len(load_log(rec.path)) == N  # finish wrote the samples never passed to write


def test_log_names_never_collide(tmp_path: Path) -> None:
    (tmp_path / "run.mcap").touch()
    first, f1 = create_part(tmp_path, "run", ".mcap")
    second, f2 = create_part(tmp_path, "run", ".mcap")
    f1.close()
    f2.close()
    assert (first.name, second.name) == ("run-1.mcap", "run-2.mcap")


def test_abort_leaves_a_recoverable_part(tmp_path: Path, info: RunInfo, result: RunResult) -> None:
    rec = McapRecorder(tmp_path, flush_every=10_000)
    rec.start(info)
    rec.write(result.window(0, 1234))
    rec.abort()
    assert rec.path is not None and not rec.path.exists()
    part = rec.path.with_name(rec.path.name + ".part")
    with pytest.raises(UserError, match="recover"):
        log_summary(part)
    # abort flushed the open chunk: nothing written is lost.
    loaded = load_log(recover(part))
    assert bit_identical(loaded, result.window(0, 1234))
    assert part.exists()


def test_truncated_part_is_recovered(tmp_path: Path, info: RunInfo, result: RunResult) -> None:
    flush_every = 250
    rec = McapRecorder(tmp_path / "run", flush_every=flush_every)
    rec.start(info)
    assert rec.path is not None
    part = rec.path.with_name(rec.path.name + ".part")
    flushed: list[tuple[int, int]] = []  # (bytes on disk, samples they hold) after each flush
    for start in range(0, N, flush_every):
        rec.write(result.window(start, start + flush_every))
        flushed.append((part.stat().st_size, start + flush_every))
    # What a SIGKILL leaves: a prefix of the .part, here cut inside a chunk.
    data = part.read_bytes()
    cut = int(0.7 * len(data))
    crashed = tmp_path / "crashed.mcap.part"
    crashed.write_bytes(data[:cut])
    rec.finish(result)

    recovered = recover(crashed)
    assert recovered == tmp_path / "crashed.mcap"
    assert list(tmp_path.glob("*.recover.part")) == []
    with open(recovered, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
    assert summary is not None and summary.statistics is not None
    assert len(messages) == summary.statistics.message_count
    expected = max((samples for size, samples in flushed if size <= cut), default=0)
    loaded = load_log(recovered)
    assert expected <= len(loaded) < expected + flush_every
    assert bit_identical(loaded, result.window(0, len(loaded)))
    assert loaded.status == "interrupted"
    assert loaded.status_reason == "recovered from truncated log"
    assert loaded.status_time == loaded.t[-1]
    run = metadata_records(recovered)[RUN_METADATA]
    assert run["status"] == "recovered" and run["sample_count"] == str(len(loaded))
    assert run["scenario_name"] == "unit test"
    with open(recovered, "rb") as f:
        assert {a.name for a in make_reader(f).iter_attachments()} >= {"two_link.xml"}


def test_recover_rejects_a_file_without_messages(tmp_path: Path, log: Path) -> None:
    cut = tmp_path / "empty.mcap.part"
    cut.write_bytes(log.read_bytes()[:200])  # header and metadata, no chunk
    with pytest.raises(UserError, match="no complete message"):
        recover(cut)
    garbage = tmp_path / "garbage.mcap.part"
    garbage.write_bytes(b"not an mcap file at all")
    with pytest.raises(UserError, match="not an MCAP file"):
        recover(garbage)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.mcap.part", "garbage.mcap.part"]


def test_payloads_are_deterministic(
    tmp_path: Path, log: Path, info: RunInfo, result: RunResult
) -> None:
    # Another recorder, other blocks and flushes: V_dot must continue across blocks too.
    again = record(tmp_path, info, result, block=1000, flush_every=300)
    assert raw_messages(again) == raw_messages(log)


def test_channels_schemas_and_encodings(log: Path) -> None:
    with open(log, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert header.profile == ""
    assert summary is not None
    contract = {
        "/joint_states": ("sensor_msgs/msg/JointState", "ros2msg", "cdr"),
        "/robot_description": ("std_msgs/msg/String", "ros2msg", "cdr"),
        "/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
        "/scene": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
        "/reference": ("fsmc_mj.Reference", "protobuf", "protobuf"),
        "/tracking_error": ("fsmc_mj.TrackingError", "protobuf", "protobuf"),
        "/torque/commanded": ("fsmc_mj.JointPair", "protobuf", "protobuf"),
        "/torque/applied": ("fsmc_mj.JointPair", "protobuf", "protobuf"),
        "/sliding_surface": ("fsmc_mj.JointPair", "protobuf", "protobuf"),
        "/lyapunov": ("fsmc_mj.Lyapunov", "protobuf", "protobuf"),
        "/fault": ("fsmc_mj.Fault", "protobuf", "protobuf"),
        "/disturbance": ("fsmc_mj.JointPair", "protobuf", "protobuf"),
    }
    found = {
        ch.topic: (
            summary.schemas[ch.schema_id].name,
            summary.schemas[ch.schema_id].encoding,
            ch.message_encoding,
        )
        for ch in summary.channels.values()
    }
    assert found == contract
    assert {index.compression for index in summary.chunk_indexes} == {"zstd"}
    counts = summary.statistics.channel_message_counts
    per_topic = {summary.channels[cid].topic: n for cid, n in counts.items()}
    assert per_topic == {
        topic: 1 if topic in ("/robot_description", "/scene") else N for topic in contract
    }


def test_flat_messages_decode_by_field_name(log: Path, result: RunResult) -> None:
    fields: dict[str, list] = {}
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory()])
        for _, channel, msg, decoded in reader.iter_decoded_messages(list(FLAT_TOPICS)):
            assert msg.log_time == msg.publish_time == round(decoded.t * 1e9)
            fields.setdefault(channel.topic, []).append(decoded)
    ref = fields["/reference"]
    assert [m.qddot2 for m in ref] == result.qddot_ref[:, 1].tolist()
    assert [m.joint2_rate for m in fields["/tracking_error"]] == result.edot[:, 1].tolist()
    assert [m.offset_joint1 for m in fields["/fault"]] == result.fault_offset[:, 0].tolist()
    # Which faults act, per sample, and their names in the channel metadata.
    assert [list(m.active) for m in fields["/fault"]] == result.fault_active.tolist()
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    (fault,) = (c for c in summary.channels.values() if c.topic == "/fault")
    assert json.loads(fault.metadata["faults"]) == list(FAULT_LABELS)
    v = np.array([m.V for m in fields["/lyapunov"]])
    v_dot = np.array([m.V_dot for m in fields["/lyapunov"]])
    np.testing.assert_allclose(v, 0.5 * np.sum(result.s**2, axis=1), rtol=1e-15)
    assert v_dot[0] == 0.0
    np.testing.assert_allclose(v_dot[1:], np.diff(v) / np.diff(result.t), rtol=1e-12)


def test_metadata_and_attachments(log: Path, info: RunInfo) -> None:
    records = metadata_records(log)
    run = records[RUN_METADATA]
    for key in (
        "scenario_name",
        "fsmc_mj_version",
        "mujoco_version",
        "numpy_version",
        "git_commit",
        "seed",
        "status",
        "status_time",
        "status_reason",
        "duration_s",
        "sample_count",
        "host",
    ):
        assert key in run, key
    assert run["scenario_name"] == "unit test" and run["seed"] == "42"
    assert run["git_commit"] == "0123abc" and run["mujoco_version"] == mujoco.__version__
    assert run["status"] == "diverged" and run["sample_count"] == str(N)
    assert records[RUN_START_METADATA]["status"] == "running"
    metrics = records[METRICS_METADATA]
    assert metrics["joint1.rmse"] == "0.125" and json.loads(metrics["joint2.rmse"]) == 1 / 3
    assert metrics["energy"] == "12.5" and metrics["joint1.settling_time"] == "Infinity"
    with open(log, "rb") as f:
        attachments = {a.name: a for a in make_reader(f).iter_attachments()}
    assert set(attachments) == {"scenario.yaml", "scenario.resolved.yaml", "two_link.xml"}
    assert attachments["two_link.xml"].media_type == "application/xml"
    assert attachments["two_link.xml"].data.decode() == info.mjcf_xml
    assert attachments["scenario.resolved.yaml"].data.decode() == info.resolved_yaml


def test_joint_states_and_tf_match_mujoco(log: Path, info: RunInfo, result: RunResult) -> None:
    model = info.model
    data = mujoco.MjData(model)
    picks = (0, 1234, N - 1)
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2DecoderFactory(), ProtobufDecoderFactory()])
        decoded = {}
        for _, channel, _, msg in reader.iter_decoded_messages(["/joint_states", "/tf"]):
            decoded.setdefault(channel.topic, []).append(msg)
    for k in picks:
        state = decoded["/joint_states"][k]
        assert list(state.name) == ["joint1", "joint2"]
        assert list(state.position) == result.q[k].tolist()
        assert list(state.velocity) == result.qdot[k].tolist()
        assert state.header.stamp.sec * 10**9 + state.header.stamp.nanosec == round(
            result.t[k] * 1e9
        )
        for j, name in enumerate(("joint1", "joint2")):
            data.qpos[model.joint(name).qposadr[0]] = result.q[k, j]
        mujoco.mj_forward(model, data)
        transforms = {tr.child_frame_id: tr for tr in decoded["/tf"][k].transforms}
        assert {"link1", "link2", "tip"} <= set(transforms)
        # The world pose of a frame is its chain of parent → child transforms.
        tip_pos, tip_mat = _world_pose(transforms, "tip")
        np.testing.assert_allclose(tip_pos, data.site("tip").xpos, atol=1e-12)
        np.testing.assert_allclose(tip_mat.ravel(), data.site("tip").xmat, atol=1e-12)
        link2_pos, link2_mat = _world_pose(transforms, "link2")
        np.testing.assert_allclose(link2_pos, data.body("link2").xpos, atol=1e-12)
        np.testing.assert_allclose(link2_mat.ravel(), data.body("link2").xmat, atol=1e-12)


def _world_pose(transforms: dict, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation matrix of ``frame`` in ``world``, following its parents."""
    pos, mat = np.zeros(3), np.eye(3)
    while frame != "world":
        tr = transforms[frame]
        r = tr.rotation
        local = quat_matrix([r.w, r.x, r.y, r.z])
        offset = np.array([tr.translation.x, tr.translation.y, tr.translation.z])
        pos, mat = local @ pos + offset, local @ mat
        frame = tr.parent_frame_id
    return pos, mat


def test_tf_moves_the_urdf_joints_and_reparents_no_frame(log: Path, info: RunInfo) -> None:
    # Foxglove's URDF layer adds a parent → child transform per URDF joint (at zero),
    # and its transform tree re-parents a frame to the parent its latest transform
    # names: /tf must name the URDF's own parents, and equal its origins at q = 0.
    joints = {
        j.find("child").get("link"): j for j in ET.fromstring(urdf_from_model(info.model))
        .iter("joint")
    }
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory()])
        first = next(msg for *_, msg in reader.iter_decoded_messages(["/tf"]))
    assert {tr.child_frame_id for tr in first.transforms} == set(joints)
    for tr in first.transforms:
        assert tr.parent_frame_id == joints[tr.child_frame_id].find("parent").get("link")
    poses = FramePoses(info.model)
    zero = poses.local(np.zeros((1, 2)))
    for i, frame in enumerate(poses.frames):
        origin = joints[frame].find("origin")
        xyz = [float(v) for v in origin.get("xyz").split()]
        np.testing.assert_allclose(zero[0][0, i], xyz, atol=1e-15)
        roll, pitch, yaw = (float(v) for v in origin.get("rpy").split())
        np.testing.assert_allclose(
            _rpy_matrix(roll, pitch, yaw), quat_matrix(zero[1][0, i]), atol=1e-12
        )


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    x, y, z = np.eye(3)
    return _rotation(z, yaw) @ _rotation(y, pitch) @ _rotation(x, roll)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, axis, angle)
    return quat_matrix(quat)


def _origin(element: ET.Element) -> np.ndarray:
    """4x4 transform of a URDF <origin> (rpy: R = Rz(y) Ry(p) Rx(r))."""
    xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
    r, p, y = (float(v) for v in element.get("rpy", "0 0 0").split())
    ex, ey, ez = np.eye(3)
    out = np.eye(4)
    out[:3, :3] = _rotation(ez, y) @ _rotation(ey, p) @ _rotation(ex, r)
    out[:3, 3] = xyz
    return out


# Off-axis frames, joint axes and geoms; the box is at gimbal lock (pitch 90°, with
# roll and yaw), where a naive rotation-matrix-to-rpy conversion returns garbage.
TILTED_MJCF = """
<mujoco model="tilted">
  <compiler angle="radian" eulerseq="zyx"/>
  <worldbody>
    <body name="link1" pos="0.1 0.2 0.3" euler="0.3 -0.4 0.5">
      <joint name="joint1" type="hinge" axis="0.2 1 0.1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0.2 0.4" size="0.05"/>
      <body name="link2" pos="0.5 0 0.1" euler="0.1 1.5707963267948966 0">
        <joint name="joint2" type="hinge" axis="0 0 1"/>
        <geom type="box" size="0.1 0.2 0.3" euler="0.4 1.5707963267948966 0.3"/>
        <site name="tip" pos="0.4 0.1 0" euler="0.5 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _urdf_poses(robot: ET.Element, q: dict[str, float]) -> dict[str, np.ndarray]:
    """World transform of every URDF link at joint positions ``q``."""
    joints = {j.find("child").get("link"): j for j in robot.iter("joint")}

    def pose(link: str) -> np.ndarray:
        if link not in joints:
            return np.eye(4)
        joint = joints[link]
        step = _origin(joint.find("origin"))
        if joint.get("type") == "revolute":
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            motion = np.eye(4)
            motion[:3, :3] = _rotation(axis, q[joint.get("name")])
            step = step @ motion
        return pose(joint.find("parent").get("link")) @ step

    return {link.get("name"): pose(link.get("name")) for link in robot.iter("link")}


@pytest.mark.parametrize("mjcf", ["project", "tilted"])
def test_urdf_reproduces_mujoco_kinematics(info: RunInfo, mjcf: str) -> None:
    model = info.model if mjcf == "project" else mujoco.MjModel.from_xml_string(TILTED_MJCF)
    robot = ET.fromstring(urdf_from_model(model))
    assert {"world", "link1", "link2", "tip"} <= {link.get("name") for link in robot.iter("link")}
    types = {j.get("name"): j.get("type") for j in robot.iter("joint")}
    assert (types["joint1"], types["joint2"], types["tip_fixed"]) == (
        "revolute",
        "revolute",
        "fixed",
    )
    q = {"joint1": 0.7, "joint2": -1.9}
    data = mujoco.MjData(model)
    for name, value in q.items():
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_forward(model, data)
    poses = _urdf_poses(robot, q)
    # Link frames are body frames, the tip link is the site frame...
    for body in ("link1", "link2"):
        np.testing.assert_allclose(poses[body][:3, 3], data.body(body).xpos, atol=1e-12)
        np.testing.assert_allclose(poses[body][:3, :3].ravel(), data.body(body).xmat, atol=1e-12)
    np.testing.assert_allclose(poses["tip"][:3, 3], data.site("tip").xpos, atol=1e-12)
    np.testing.assert_allclose(poses["tip"][:3, :3].ravel(), data.site("tip").xmat, atol=1e-12)
    # ... and the first visual of each link (its geom's cylinder or box) sits on the geom.
    for body in ("link1", "link2"):
        visual = robot.find(f"link[@name='{body}']/visual")
        placed = poses[body] @ _origin(visual.find("origin"))
        geom = data.geom(int(np.flatnonzero(model.geom_bodyid == model.body(body).id)[0]))
        np.testing.assert_allclose(placed[:3, 3], geom.xpos, atol=1e-12)
        np.testing.assert_allclose(placed[:3, :3].ravel(), geom.xmat, atol=1e-12)


def test_log_summary(log: Path) -> None:
    summary = log_summary(log)
    assert summary["scenario"] == "unit test" and summary["status"] == "diverged"
    assert summary["sample_count"] == N
    assert summary["channels"]["/joint_states"] == N and summary["channels"]["/scene"] == 1
    assert summary["metrics"]["joint1"]["rmse"] == 0.125
    assert summary["duration"] > 0


def test_rerun_converts_the_log(tmp_path: Path, log: Path) -> None:
    # The CLI ships in the rerun-sdk wheel, next to the interpreter of the virtualenv.
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is None:
        pytest.skip("rerun CLI not installed")

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [rerun, *args], capture_output=True, text=True, timeout=120, check=False
        )

    run("analytics", "disable")
    rrd = tmp_path / "log.rrd"
    converted = run("mcap", "convert", str(log), "-o", str(rrd))
    assert converted.returncode == 0, converted.stderr
    # An unreadable MCAP still gives exit 0 and an empty .rrd: check the content too.
    assert rrd.stat().st_size > 0
    verified = run("rrd", "verify", str(rrd))
    assert verified.returncode == 0, verified.stderr
    printed = run("rrd", "print", str(rrd))
    assert printed.returncode == 0, printed.stderr
    for entity in ("/joint_states/position", "/tf", "/two_link/visual_geometries/link2"):
        assert entity in printed.stdout, entity
    # Rerun takes /tf as a tree of named frames: link2 hangs from link1, not the world.
    table = run("rrd", "print", "-vvv", str(rrd)).stdout
    pairs = set(re.findall(r"\[(link1|link2|tip)\]\s*┆\s*\[(\w+)\]", table))
    assert pairs == {("link1", "world"), ("link2", "link1"), ("tip", "link2")}


def test_a_block_with_the_wrong_number_of_fault_columns_is_refused(
    tmp_path: Path, info: RunInfo, result: RunResult
) -> None:
    rec = McapRecorder(tmp_path)
    rec.start(info)
    block = result.window(0, 10)
    block.fault_active = block.fault_active[:, :1]  # the run has three entries
    with pytest.raises(ValueError, match="fault_active has 1 columns, the run has 3 faults"):
        rec.write(block)
    rec.abort()
