"""Vectorised wire encodings and the block MCAP writer, held against the libraries they
stand in for: mcap_ros2's CDR, protobuf, mcap's records, writer and readers."""

from __future__ import annotations

import io

import mujoco
import numpy as np
import pytest
import zstandard
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from google.protobuf.internal.encoder import _VarintBytes
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer
from mcap_ros2._dynamic import serialize_dynamic

from fsmc_mj.recorders import mcap_log
from fsmc_mj.recorders.mcap_writer import BlockWriter
from fsmc_mj.recorders.urdf import FramePoses
from fsmc_mj.recorders.wire import (
    Rows,
    concat,
    constant,
    little_endian,
    mcap_message_records,
    pb_doubles,
    pb_doubles_size,
    pb_doubles_values,
    pb_message,
    pb_packed_bools,
    pb_tag,
    pb_varint,
    varint,
)
from tests.conftest import MODEL_PATH, PAPER_JOINTS, quat_matrix

RNG = np.random.default_rng(11)
N = 257


def test_varints_are_protobufs() -> None:
    edges = [0, 1, 127, 128, 300, 16383, 16384, 2**31 - 1, 2**32, 2**63 - 1, 2**64 - 1]
    values = np.array(edges + RNG.integers(0, 2**40, 50).tolist(), dtype=np.uint64)
    assert varint(values).strings() == [_VarintBytes(int(v)) for v in values]
    small = np.arange(128)  # one byte each: the unmasked path
    assert varint(small).strings() == [_VarintBytes(int(v)) for v in small]


def test_rows_concatenate_row_by_row() -> None:
    a = varint(np.array([1, 300, 70000]))
    b = constant(3, b"xy")
    c = little_endian(np.array([[1, 2], [3, 4], [5, 6]]), "<u2")
    rows = concat(a, b, c)
    expected = [x + y + z for x, y, z in zip(a.strings(), b.strings(), c.strings(), strict=True)]
    assert rows.strings() == expected
    assert rows.joined() == b"".join(expected)
    np.testing.assert_array_equal(rows.lengths, [len(x) for x in expected])
    with pytest.raises(ValueError, match="does not fit 3 rows"):
        Rows(3, ((np.zeros((2, 4), np.uint8), None),))


@pytest.mark.parametrize("stamps", ["1 kHz", "random"])
def test_rows_gather_run_by_run_or_by_mask_alike(stamps: str) -> None:
    # At 1 kHz a timestamp's varints change width a few times a block: copied run by
    # run. Random stamps change it every row: gathered through a byte mask.
    n = 3000
    ns = (np.arange(n) * 1_000_000 if stamps == "1 kHz"
          else RNG.integers(0, 10**11, n))
    seconds, nanos = np.divmod(ns, 1_000_000_000)
    rows = concat(constant(n, b"ab"), pb_varint(1, seconds), little_endian(ns, "<u8"),
                  pb_message(2, pb_varint(2, nanos)), constant(n, b"z"))
    runs = np.count_nonzero(np.diff(rows.lengths)) + 1
    assert (runs < n // 16) == (stamps == "1 kHz")
    assert rows.joined() == b"".join(rows.strings())


def test_flat_messages_parse_to_the_values_and_match_protobuf_without_zeros() -> None:
    cls = mcap_log.flat_types(PAPER_JOINTS)["Reference"]
    fields = ("t", *mcap_log.flat_messages(PAPER_JOINTS)["Reference"])
    columns = RNG.standard_normal((N, len(fields)))
    columns[:3] = [[-0.0] * 7, [np.inf, -np.inf, np.nan, 5e-324, 1e308, -1e-308, 2.0], [0.0] * 7]
    encoded = pb_doubles(columns).strings()
    for row, raw in zip(columns, encoded, strict=True):
        parsed = cls.FromString(raw)
        got = np.array([getattr(parsed, f) for f in fields])
        assert got.tobytes() == row.tobytes()  # every bit, NaN and -0.0 included
    # Protobuf leaves +0.0 out; anywhere else the bytes are its own.
    for row, raw in zip(columns[3:], encoded[3:], strict=True):
        assert raw == cls(**dict(zip(fields, row.tolist(), strict=True))).SerializeToString()


def test_fault_messages_carry_the_active_flags() -> None:
    cls = mcap_log.flat_types(PAPER_JOINTS)["Fault"]
    columns = RNG.standard_normal((N, 5)) + 3.0
    for k in (0, 1, 4):
        active = RNG.random((N, k)) < 0.5
        rows = concat(pb_doubles(columns),
                      pb_packed_bools(mcap_log.fault_active_number(PAPER_JOINTS), active)).strings()
        for raw, flags, row in zip(rows, active, columns, strict=True):
            expected = cls(t=row[0], gain_joint1=row[1], gain_joint2=row[2],
                           offset_joint1=row[3], offset_joint2=row[4], active=flags.tolist())
            assert raw == expected.SerializeToString()


def test_joint_states_are_mcap_ros2_cdr() -> None:
    stamps = np.concatenate(([0, 999_999_999, 1_000_000_000, 2**31 * 10**9 - 1],
                             RNG.integers(0, 10**12, N)))
    q, qdot, effort = (RNG.standard_normal((len(stamps), 2)) for _ in range(3))
    encoded = mcap_log._joint_states(stamps, PAPER_JOINTS, q, qdot, effort).strings()
    encode = serialize_dynamic("sensor_msgs/msg/JointState", mcap_log.JOINT_STATE_MSGDEF)[
        "sensor_msgs/msg/JointState"]
    for k, raw in enumerate(encoded):
        sec, nanosec = divmod(int(stamps[k]), 1_000_000_000)
        message = {
            "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": ""},
            "name": ["joint1", "joint2"],
            "position": q[k].tolist(),
            "velocity": qdot[k].tolist(),
            "effort": effort[k].tolist(),
        }
        assert raw == encode(message)


def test_frame_transforms_parse_to_the_poses() -> None:
    model = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    q = RNG.uniform(-4, 4, (N, 2))
    stamps = np.concatenate(([0, 5, 1_000_000_000], RNG.integers(0, 10**11, N - 3)))
    encoded = mcap_log._Poses(model).payloads(q, stamps).strings()
    poses = FramePoses(model)
    positions, quats = poses.local(q)
    for k, raw in enumerate(encoded):
        expected = FrameTransforms()
        seconds, nanos = divmod(int(stamps[k]), 1_000_000_000)
        for i, (parent, name) in enumerate(zip(poses.parents, poses.frames, strict=True)):
            tr = expected.transforms.add(parent_frame_id=parent, child_frame_id=name)
            tr.timestamp.seconds, tr.timestamp.nanos = seconds, nanos
            x, y, z = positions[k, i]
            tr.translation.x, tr.translation.y, tr.translation.z = x, y, z
            w, x, y, z = quats[k, i]
            tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = x, y, z, w
        assert FrameTransforms.FromString(raw) == expected


def test_submessages_and_varint_fields() -> None:
    values = np.array([0, 1, 200, 10**10])
    inner = concat(pb_varint(1, values), pb_varint(2, values[::-1]))
    rows = pb_message(3, inner).strings()
    for raw, a, b in zip(rows, values, values[::-1], strict=True):
        body = b""
        if a:
            body += b"\x08" + _VarintBytes(int(a))
        if b:
            body += b"\x10" + _VarintBytes(int(b))
        assert raw == b"\x1a" + _VarintBytes(len(body)) + body
    # Field 16 on has a two-byte tag.
    assert pb_varint(16, values).strings()[1] == _VarintBytes(16 << 3) + b"\x01"
    with pytest.raises(ValueError, match="start at 1"):
        pb_varint(0, values)


def test_messages_of_more_than_15_fields_are_protobuf_s_own() -> None:
    # A six-joint arm: Reference has t and 18 doubles, Fault 13 and its flags at field 14;
    # a nine-joint arm's Fault puts its flags at field 20.
    for joints in (tuple(f"joint_{i}" for i in range(1, 7)),
                   tuple(f"joint_{i}" for i in range(1, 10))):
        for message in ("Reference", "Fault"):
            cls = mcap_log.flat_types(joints)[message]
            fields = ("t", *mcap_log.flat_messages(joints)[message])
            columns = RNG.standard_normal((N, len(fields))) + 3.0
            rows = pb_doubles(columns)
            active = RNG.random((N, 2)) < 0.5
            if message == "Fault":
                rows = concat(rows, pb_packed_bools(mcap_log.fault_active_number(joints),
                                                    active))
            strings = rows.strings()
            # The flags: their tag, their count (one byte) and one byte each.
            flags = len(pb_tag(mcap_log.fault_active_number(joints), 2)) + 1 + 2
            assert len(strings[0]) == pb_doubles_size(len(fields)) + (
                0 if message == "Reference" else flags)
            matrix = np.frombuffer(b"".join(strings), np.uint8).reshape(N, -1)
            np.testing.assert_array_equal(pb_doubles_values(matrix, len(fields)), columns)
            for raw, row, flags in zip(strings, columns, active, strict=True):
                kwargs = dict(zip(fields, row.tolist(), strict=True))
                if message == "Fault":
                    kwargs["active"] = flags.tolist()
                assert raw == cls(**kwargs).SerializeToString()


def test_message_records_are_mcap_records() -> None:
    payloads = [varint(RNG.integers(0, 10**6, N)), constant(N, b"abc")]
    log_time = np.sort(RNG.integers(0, 10**12, N)).astype(np.uint64)
    sequence = np.arange(N) + 2**32 - 5  # wraps: the recorder masks it to u32
    records, lengths = mcap_message_records([3, 7], sequence & 0xFFFFFFFF, log_time, payloads)
    expected = []
    for k in range(N):
        for channel, payload in zip((3, 7), payloads, strict=True):
            builder = RecordBuilder()
            Message(channel_id=channel, sequence=int(sequence[k]) & 0xFFFFFFFF,
                    log_time=int(log_time[k]), publish_time=int(log_time[k]),
                    data=payload.strings()[k]).write(builder)
            expected.append(builder.end())
    assert records.joined() == b"".join(expected)
    assert lengths.ravel().tolist() == [len(r) for r in expected]


def _write_both(writer_kind: str) -> bytes:
    """The same file content through mcap's Writer and through BlockWriter."""
    stream = io.BytesIO()
    n, rng = 1200, np.random.default_rng(3)
    payloads = [[rng.bytes(int(rng.integers(0, 40))) for _ in range(n)] for _ in range(2)]
    times = np.sort(rng.integers(0, 10**10, n))
    if writer_kind == "mcap":
        writer = Writer(stream)
        writer.start(profile="", library="test")
    else:
        writer = BlockWriter(stream, profile="", library="test")
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channels = [writer.register_channel(f"/c{i}", "json", schema, {"i": str(i)}) for i in (0, 1)]
    if writer_kind == "mcap":
        writer.add_attachment(0, 0, "a.txt", "text/plain", b"hello")
        writer.add_metadata("m", {"k": "v"})
        for k in range(n):
            for channel, payload in zip(channels, payloads, strict=True):
                writer.add_message(channel, int(times[k]), payload[k], int(times[k]), k)
    else:
        writer.add_attachment("a.txt", "text/plain", b"hello")
        writer.add_metadata("m", {"k": "v"})
        for start in (0, 500):  # two chunks
            stop = 500 if start == 0 else n
            rows = [_rows(payload[start:stop]) for payload in payloads]
            writer.add_block(channels, times[start:stop], np.arange(start, stop), rows)
    writer.finish()
    return stream.getvalue()


def _rows(strings: list[bytes]) -> Rows:
    width = max(len(s) for s in strings)
    data = np.array([np.frombuffer(s.ljust(width, b"\0"), np.uint8) for s in strings])
    return Rows(len(strings), ((data, np.array([len(s) for s in strings])),))


def test_block_writer_file_reads_like_mcaps_own() -> None:
    ours, theirs = (_write_both(kind) for kind in ("block", "mcap"))

    def content(raw: bytes) -> tuple:
        reader = make_reader(io.BytesIO(raw))
        summary = reader.get_summary()
        stats = summary.statistics
        messages = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
                    for _, c, m in reader.iter_messages()]
        return (
            messages,
            {c.topic: (c.message_encoding, c.metadata) for c in summary.channels.values()},
            (stats.message_count, dict(stats.channel_message_counts), stats.message_start_time,
             stats.message_end_time, stats.attachment_count, stats.metadata_count),
            [(a.name, a.data) for a in reader.iter_attachments()],
            [(m.name, m.metadata) for m in reader.iter_metadata()],
        )

    assert content(ours) == content(theirs)
    # Every chunk's CRC holds and every message index points at its message.
    records = list(StreamReader(io.BytesIO(ours), emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) == 2
    indexes = [r for r in records if isinstance(r, MessageIndex)]
    assert len(indexes) == 4
    for number, chunk in enumerate(chunks):
        list(breakup_chunk(chunk, validate_crc=True))
        raw = zstandard.ZstdDecompressor().decompress(chunk.data,
                                                      max_output_size=chunk.uncompressed_size)
        for index in indexes[2 * number : 2 * number + 2]:
            for log_time, offset in index.records:
                record = next(StreamReader(io.BytesIO(raw[offset:]), skip_magic=True).records)
                assert isinstance(record, Message)
                assert (record.channel_id, record.log_time) == (index.channel_id, log_time)


def _chain_model() -> mujoco.MjModel:
    """Rotated body offsets, a slide joint, a fixed body and a rotated site."""
    return mujoco.MjModel.from_xml_string("""
<mujoco>
  <worldbody>
    <body name="a" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <joint name="joint1" type="hinge" axis="0.3 0.4 0.866"/>
      <geom size="0.1" mass="1"/>
      <body name="b" pos="0.5 -0.1 0.2" euler="10 20 30">
        <joint name="joint2" type="slide" axis="1 1 0"/>
        <geom size="0.1" mass="1"/>
        <body name="c" pos="0 0 0.4" euler="0 45 0">
          <geom size="0.1" mass="1"/>
          <site name="s" pos="0.2 0.1 0" euler="30 0 60"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>""")


@pytest.mark.parametrize("model", [
    mujoco.MjModel.from_xml_path(str(MODEL_PATH)), _chain_model()
], ids=["two_link", "chain"])
def test_frame_poses_are_mujocos_kinematics(model: mujoco.MjModel) -> None:
    # Composed along the URDF parents, as the viewers do, the local poses are MuJoCo's.
    poses = FramePoses(model)
    q = RNG.uniform(-4, 4, (64, 2))
    positions, quats = poses.local(q)
    data = mujoco.MjData(model)
    for k in range(len(q)):
        data.qpos[:] = q[k]
        mujoco.mj_kinematics(model, data)
        world = {"world": (np.zeros(3), np.eye(3))}
        for i, (parent, frame) in enumerate(zip(poses.parents, poses.frames, strict=True)):
            at, turned = world[parent]  # parents come first: MuJoCo's body order
            world[frame] = (at + turned @ positions[k, i], turned @ quat_matrix(quats[k, i]))
        for b, name in enumerate(poses.bodies, start=1):
            np.testing.assert_allclose(world[name][0], data.xpos[b], atol=1e-12)
            np.testing.assert_allclose(world[name][1].ravel(), data.xmat[b], atol=1e-12)
        for s, name in enumerate(poses.sites):
            np.testing.assert_allclose(world[name][0], data.site_xpos[s], atol=1e-12)
            np.testing.assert_allclose(world[name][1].ravel(), data.site_xmat[s], atol=1e-12)


@pytest.mark.parametrize(("joint", "message"), [
    ('<joint name="joint2" type="hinge" pos="0.1 0 0"/>', "anchor must be at the body origin"),
    ('<joint name="joint2" type="hinge" ref="10"/>', "anchor must be at the body origin"),
    ('<joint name="joint2" type="ball"/>', "only one hinge or slide joint"),
])
def test_frame_poses_refuse_a_tree_they_cannot_describe(joint: str, message: str) -> None:
    # mj_kinematics handles these; the vectorised kinematics would be silently wrong.
    model = mujoco.MjModel.from_xml_string(f"""
<mujoco>
  <worldbody>
    <body name="a"><joint name="joint1" type="hinge"/><geom size="0.1" mass="1"/>
      <body name="b" pos="0 0 0.5">{joint}<geom size="0.1" mass="1"/></body>
    </body>
  </worldbody>
</mujoco>""")
    with pytest.raises(ValueError, match=message):
        FramePoses(model)
