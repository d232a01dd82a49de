"""MCAP run logs that Foxglove and Rerun open as they are, and that rebuild a `RunResult`.

One file per run, profile ``""``, zstd chunks, two message encodings:

* ROS 2 CDR: ``/joint_states`` (``sensor_msgs/msg/JointState``, the true state), in
  the log of a run with a sensor fault also ``/joint_states_measured`` (the same type,
  the state the controller measured), and ``/robot_description`` (``std_msgs/msg/String``
  holding a URDF);
* protobuf: ``/tf`` (``foxglove.FrameTransforms``), ``/scene``
  (``foxglove.SceneUpdate``) and one flat message of doubles per controller signal
  (`FLAT_TOPICS`, package ``fsmc_mj``), a field per joint of the plant
  (`flat_messages`); in the log of a controller that reports signals
  (`RunInfo.signals`, e.g. an observer's estimate) also one ``JointPair`` channel per
  signal, ``/controller/NAME`` (`signal_topic`), and for a run with ``diagnosis:`` the
  channels ``/diagnosis/residual``, ``/diagnosis/alarm``, ``/diagnosis/rho_hat`` and
  ``/diagnosis/offset_hat`` in the same message.

Every message is stamped with the simulation time (``log_time = publish_time =
round(t * 1e9)``) and no payload holds wall-clock time, so one scenario run twice
gives byte-identical messages. The float ``t`` of each sample is stored as the
``t`` double of every flat message, which makes `load_log` an exact inverse.

``McapRecorder(..., ros2=True)`` writes the same run as an all-ROS 2 log instead
(profile ``ros2``, every channel CDR: ``/tf`` and ``/tf_static`` as
``tf2_msgs/msg/TFMessage``, the flat signals as ``fsmc_mj_msgs`` types whose ``.msg``
text is in the schemas, no ``/scene``), for ROS 2 tools such as rosbags. Both
flavours go through one writer and one reader; `load_log`, `log_summary` and
`recover` read either.

Crash safety: the recorder writes ``NAME.mcap.part``, one complete chunk every
``flush_every`` samples handed to the operating system at once (a killed process loses
none of it), and fsyncs and renames the file to ``NAME.mcap`` only in
`McapRecorder.finish`. A killed run leaves the ``.part``; `recover` rewrites its
complete chunks into a valid file. `McapRecorder.abort` fsyncs what it wrote.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import struct
import xml.etree.ElementTree as ET
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import mujoco
import numpy as np
import zstandard
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC, Writer
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_protobuf.schema import register_schema as register_protobuf_schema
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from fsmc_mj.core.arm import joint_names
from fsmc_mj.core.diagnosed import DIAGNOSIS_SIGNALS
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import PART, commit, create_part, discard, open_for_reading, open_for_writing
from fsmc_mj.core.metrics import flatten_metrics
from fsmc_mj.core.provenance import version as package_version
from fsmc_mj.core.recording import RunInfo
from fsmc_mj.core.result import JOINT_ARRAYS, RunResult
from fsmc_mj.recorders import Pending, log_time_ns, ros2
from fsmc_mj.recorders.mcap_reader import channel_payloads
from fsmc_mj.recorders.mcap_writer import BlockWriter
from fsmc_mj.recorders.urdf import (
    FramePoses,
    Mesh,
    Primitive,
    body_joint,
    body_meshes,
    body_primitives,
    link_name,
    model_name,
    urdf_from_model,
)
from fsmc_mj.recorders.wire import (
    Rows,
    concat,
    constant,
    pb_doubles,
    pb_doubles_size,
    pb_doubles_values,
    pb_message,
    pb_packed_bools,
    pb_tag,
    pb_varint,
)

__all__ = [
    "FLAT_TOPICS",
    "METRICS_METADATA",
    "RUN_METADATA",
    "RUN_START_METADATA",
    "McapRecorder",
    "check_joint_names",
    "convert_log",
    "fault_active_number",
    "flat_messages",
    "flat_types",
    "load_log",
    "log_summary",
    "mjcf_attachment",
    "recover",
    "run_info",
    "signal_name",
    "signal_topic",
]

#: Metadata record describing the run and how it ended, written by `McapRecorder.finish`
#: (and by `recover`).
RUN_METADATA = "fsmc_mj.run"
#: The same description with status ``running``, written at start so that a ``.part``
#: still says what it was. A separate name: Rerun merges same-named records and warns.
RUN_START_METADATA = "fsmc_mj.run_start"
#: Metadata record with the flattened metrics (dotted keys, JSON values).
METRICS_METADATA = "fsmc_mj.core.metrics"
#: Attachments: the scenario file as given, the resolved scenario and the MJCF (the one
#: attachment of `MJCF_MEDIA_TYPE`, named by `mjcf_attachment`).
SCENARIO_ATTACHMENT = "scenario.yaml"
RESOLVED_ATTACHMENT = "scenario.resolved.yaml"
MJCF_MEDIA_TYPE = "application/xml"
#: Status `recover` writes; `load_log` reports it as ``interrupted``.
RECOVERED = "recovered"
RECOVERED_REASON = "recovered from truncated log"

JOINT_STATES = "/joint_states"
#: The measured state q̂, q̂̇ (`RunResult.q_measured`, ``qdot_measured``) as a JointState
#: without effort, one message per sample after the others: only in the log of a run
#: with a sensor fault (`RunInfo.measured`), so that other logs keep their channels.
JOINT_STATES_MEASURED = "/joint_states_measured"
TF = "/tf"
ROBOT_DESCRIPTION = "/robot_description"
SCENE = "/scene"
#: The fixed frames of the ROS 2 flavour, written once (its ``/tf`` holds the moving ones).
TF_STATIC = "/tf_static"
FAULT_TOPIC = "/fault"

JOINT_STATE_MSGDEF = ros2.JOINT_STATE_MSGDEF

#: ``Fault`` also has ``repeated bool active`` after its doubles: one flag per entry of
#: the scenario's ``faults:`` list, true while that entry acts (channel metadata
#: ``faults`` names the entries). RunResult field: ``fault_active``.
FAULT_ACTIVE_FIELD = "active"
#: Flat channels: topic -> (message, the (N, n) arrays whose columns fill its fields in
#: order). ``lyapunov`` (N, 2) is derived from ``s``; every other source is a `RunResult`
#: array.
FLAT_TOPICS: dict[str, tuple[str, tuple[str, ...]]] = {
    "/reference": ("Reference", ("q_ref", "qdot_ref", "qddot_ref")),
    "/tracking_error": ("TrackingError", ("e", "edot")),
    "/torque/commanded": ("JointPair", ("tau_cmd",)),
    "/torque/applied": ("JointPair", ("tau_applied",)),
    "/sliding_surface": ("JointPair", ("s",)),
    "/lyapunov": ("Lyapunov", ("lyapunov",)),
    FAULT_TOPIC: ("Fault", ("fault_gain", "fault_offset")),
    "/disturbance": ("JointPair", ("disturbance",)),
}
#: The flat channel whose ``t`` field `load_log` takes the sample times from.
TIME_TOPIC = "/reference"
#: Channels with one message per sample in every log, in the order each sample is
#: written (`sample_topics`: with the measured state's).
SAMPLE_TOPICS: tuple[str, ...] = (JOINT_STATES, TF, *FLAT_TOPICS)


#: A controller's signal NAME (`RunResult.signals`) is logged on ``/controller/NAME`` as
#: a ``JointPair``, one message per sample after the others: only in the log of a
#: controller that reports it (`RunInfo.signals`), so that other logs keep their channels.
SIGNAL_PREFIX = "/controller/"
#: The signals of a ``diagnosis:`` run (`fsmc_mj.core.diagnosed.DIAGNOSIS_SIGNALS`) are
#: logged on ``/diagnosis/NAME`` instead, in the same message.
DIAGNOSIS_PREFIX = "/diagnosis/"
#: The flat message of a signal's channel.
SIGNAL_MESSAGE = "JointPair"


def signal_topic(name: str) -> str:
    """The channel of the controller's signal ``name``: ``/diagnosis/NAME`` for a
    diagnosis signal, else ``/controller/NAME``."""
    return (DIAGNOSIS_PREFIX if name in DIAGNOSIS_SIGNALS else SIGNAL_PREFIX) + name


def signal_name(topic: str) -> str | None:
    """The signal a channel carries (`signal_topic`'s inverse), None for another channel."""
    for prefix in (SIGNAL_PREFIX, DIAGNOSIS_PREFIX):
        if topic.startswith(prefix) and signal_topic(topic[len(prefix):]) == topic:
            return topic[len(prefix):]
    return None


def sample_topics(topics: Iterable[str]) -> tuple[str, ...]:
    """The channels with one message per sample of a log whose channels are ``topics``
    (in their order): `SAMPLE_TOPICS`, then `JOINT_STATES_MEASURED` if it is one of them,
    then the controller's signals (`signal_topic`)."""
    topics = list(topics)
    return (*SAMPLE_TOPICS, *((JOINT_STATES_MEASURED,) if JOINT_STATES_MEASURED in topics
                              else ()),
            *(topic for topic in topics if signal_name(topic) is not None))


def _message(topic: str) -> str:
    """The flat message of a flat or signal channel."""
    return FLAT_TOPICS[topic][0] if topic in FLAT_TOPICS else SIGNAL_MESSAGE


def flat_messages(joints: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """Flat protobuf messages of package ``fsmc_mj`` for an arm with ``joints`` (in the
    order of its columns): name -> double fields after ``t``.

    ``Reference`` numbers its fields by joint (``q1``, ``q2``, ...); the others name
    them after the joints (``joint1``, ``joint1_rate``, ``gain_joint1``, ...).
    """
    numbers = range(1, len(joints) + 1)
    return {
        "Reference": tuple(f"{kind}{i}" for kind in ("q", "qdot", "qddot") for i in numbers),
        "TrackingError": (*joints, *(f"{j}_rate" for j in joints)),
        "JointPair": joints,
        "Lyapunov": ("V", "V_dot"),
        "Fault": (*(f"gain_{j}" for j in joints), *(f"offset_{j}" for j in joints)),
    }


#: What a field of a flat message may be called: a protobuf identifier that is also a
#: ROS 2 field name once lower-cased (`ros2.field_name`).
_FIELD_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def check_joint_names(joints: tuple[str, ...]) -> None:
    """A `UserError` unless every field `flat_messages` makes of ``joints`` is a valid
    field name, distinct in its message (in either flavour: ROS 2 lower-cases them).

    Raises
    ------
    UserError
        Naming the joint name that cannot be logged.
    """
    if None in joints:
        raise UserError("every joint of the arm needs a name: the log's fields are named "
                        "after them")
    for message, fields in flat_messages(joints).items():
        seen = {"t"}
        for name in fields:
            if not _FIELD_NAME.fullmatch(name) or ros2.field_name(name) in seen:
                raise UserError(f"joints {', '.join(joints)}: the log's {message} message "
                                f"cannot have a field {name!r} (joint names are letters, "
                                "digits and _, from a letter, distinct in lower case, not t)")
            seen.add(ros2.field_name(name))


@functools.lru_cache(maxsize=16)
def flat_types(joints: tuple[str, ...]) -> dict[str, type]:
    """Protobuf classes of `flat_messages`, from a programmatic file descriptor."""
    messages = flat_messages(joints)
    proto = descriptor_pb2.FileDescriptorProto(
        name="fsmc_mj/signals.proto", package="fsmc_mj", syntax="proto3"
    )
    for name, fields in messages.items():
        message = proto.message_type.add(name=name)
        for number, field in enumerate(("t", *fields), start=1):
            message.field.add(
                name=field,
                number=number,
                type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
            )
        if name == "Fault":
            message.field.add(
                name=FAULT_ACTIVE_FIELD,
                number=fault_active_number(joints),
                type=descriptor_pb2.FieldDescriptorProto.TYPE_BOOL,
                label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED,
            )
    # A private pool per joint set: the same message names, other fields.
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    return {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"fsmc_mj.{name}"))
        for name in messages
    }


def fault_active_number(joints: tuple[str, ...]) -> int:
    """Field number of ``Fault``'s flags: after ``t`` and its doubles."""
    return len(flat_messages(joints)["Fault"]) + 2


# A cut file fails in one of these ways at its first incomplete record.
_TRUNCATION_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError)


def _joint_states(stamps: np.ndarray, joints: tuple[str, ...], q: np.ndarray,
                  qdot: np.ndarray, effort: np.ndarray) -> Rows:
    """``/joint_states`` payloads, one row per sample (the bytes of mcap_ros2's encoder);
    an ``effort`` of shape (N, 0) is an empty array (`JOINT_STATES_MEASURED`)."""
    return ros2.joint_states(stamps, joints, q, qdot, effort)[0]


@functools.lru_cache(maxsize=16)
def _joint_state_layout(joints: tuple[str, ...], efforts: int) -> tuple[int, list[int]]:
    """Length of a JointState payload naming ``joints`` (empty ``frame_id``) with
    ``efforts`` efforts and the offsets of its three arrays of doubles: every other byte
    is fixed but the stamp."""
    n = len(joints)
    empty, offsets = ros2.joint_states(np.zeros(1, np.int64), joints, np.zeros((1, n)),
                                       np.zeros((1, n)), np.zeros((1, efforts)))
    return int(empty.lengths[0]), offsets


def _read_joint_states(stamps: np.ndarray, states: np.ndarray, joints: tuple[str, ...],
                       efforts: int) -> list[np.ndarray] | None:
    """Position, velocity and effort (N, ``efforts``) of a JointState channel's payload
    matrix, read at their fixed places; None unless encoding them again gives back
    every byte."""
    length, offsets = _joint_state_layout(joints, efforts)
    if states.shape[1] != length:
        return None
    widths = (len(joints), len(joints), efforts)
    arrays = [states[:, at : at + 8 * k].copy().view("<f8").reshape(len(states), k)
              for at, k in zip(offsets, widths, strict=True)]
    if not np.array_equal(_joint_states(stamps, joints, *arrays).array(), states.ravel()):
        return None
    return arrays


def mjcf_attachment(model: mujoco.MjModel) -> str:
    """Name of the MJCF attachment: the model's name (``two_link.xml``), made a safe file
    name, ``model.xml`` for a model without one."""
    return f"{re.sub(r'[^A-Za-z0-9._-]+', '_', model_name(model)) or 'model'}.xml"


def _unflatten(flat: Mapping[str, str]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, leaf = key.split(".")
        node = tree
        for parent in parents:
            node = node.setdefault(parent, {})
        node[leaf] = json.loads(value)
    return tree


#: The keys of a run record that `_with_status` sets: how the run ended, what the log holds.
#: Keys of the run record that name the run (from `RunInfo`) and that describe how it
#: ended and what the log holds (from the result).
_IDENTITY_KEYS = ("scenario_name", "seed")
_END_KEYS = ("status", "status_time", "status_reason", "sample_count", "duration_s")


def _with_status(
    run: Mapping[str, str],
    status: str,
    status_time: float | None,
    reason: str,
    count: int,
    first_t: float,
    last_t: float,
) -> dict[str, str]:
    """``run`` with the keys that describe how the run ended and what the log holds."""
    values = (
        status,
        "" if status_time is None else repr(float(status_time)),
        reason,
        str(count),
        repr(float(last_t - first_t)) if count else "0.0",
    )
    return {**run, **dict(zip(_END_KEYS, values, strict=True))}


def _xyzw(quat_wxyz: np.ndarray) -> Quaternion:
    w, x, y, z = (float(v) for v in quat_wxyz)
    return Quaternion(x=x, y=y, z=z, w=w)


def _vector(values: np.ndarray) -> Vector3:
    x, y, z = (float(v) for v in values)
    return Vector3(x=x, y=y, z=z)


#: `Primitive` kind -> (foxglove primitive, `SceneEntity` field).
_SCENE_PRIMITIVES: dict[str, tuple[type, str]] = {
    "cylinder": (CylinderPrimitive, "cylinders"),
    "sphere": (SpherePrimitive, "spheres"),
    "box": (CubePrimitive, "cubes"),
}


def _color(rgba: np.ndarray) -> Color:
    r, g, b, a = (float(v) for v in rgba)
    return Color(r=r, g=g, b=b, a=a)


def _triangles(mesh: Mesh) -> TriangleListPrimitive:
    """A mesh as an indexed triangle list in the geom's pose: its vertices (as doubles
    of their float32 values), their indices, one colour."""
    return TriangleListPrimitive(
        pose=Pose(position=_vector(mesh.pos), orientation=_xyzw(mesh.quat)),
        points=[Point3(x=x, y=y, z=z) for x, y, z in mesh.vertices.astype(float).tolist()],
        color=_color(mesh.rgba),
        indices=mesh.faces.ravel().tolist(),
    )


def _scene(model: mujoco.MjModel) -> SceneUpdate:
    """One entity per link with geometry (the world's static geoms included), locked to
    the link frame that ``/tf`` moves: its primitives, and a triangle list per mesh."""
    scene = SceneUpdate()
    for b in range(model.nbody):
        shapes: list[Primitive] = body_primitives(model, b)
        meshes = body_meshes(model, b)
        if not shapes and not meshes:
            continue
        name = link_name(model, b)
        entity = scene.entities.add(id=name, frame_id=name, frame_locked=True)
        entity.triangles.extend(_triangles(mesh) for mesh in meshes)
        for shape in shapes:
            primitive_type, field = _SCENE_PRIMITIVES[shape.kind]
            primitive = primitive_type(
                pose=Pose(position=_vector(shape.pos), orientation=_xyzw(shape.quat)),
                size=_vector(shape.size),
                color=_color(shape.rgba),
            )
            if shape.kind == "cylinder":
                primitive.bottom_scale = primitive.top_scale = 1.0
            getattr(entity, field).append(primitive)
    return scene


class _Poses:
    """The pose of every body (but the world) and every site of a model in its URDF
    parent's frame, encoded as ``foxglove.FrameTransforms`` (field numbers of its
    .proto).

    Parent and child are the URDF joint's, as ROS's ``robot_state_publisher`` logs
    them: Foxglove's URDF layer adds these same parent → child transforms (at the
    joint's zero), and its transform tree re-parents a frame to whatever parent the
    latest transform names, so world-parented poses would fight with the URDF's.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self._poses = FramePoses(model)
        self._names = [
            (_protobuf_string(2, parent), _protobuf_string(3, child))
            for parent, child in zip(self._poses.parents, self._poses.frames, strict=True)
        ]

    def payloads(self, q: np.ndarray, stamps: np.ndarray) -> Rows:
        positions, quats = self._poses.local(q)
        seconds, nanos = np.divmod(stamps, 1_000_000_000)
        timestamp = pb_message(1, concat(pb_varint(1, seconds), pb_varint(2, nanos)))
        n = len(stamps)
        transforms = []
        for i, (parent, child) in enumerate(self._names):
            w, x, y, z = quats[:, i].T
            transform = concat(
                timestamp,
                constant(n, parent),
                constant(n, child),
                pb_message(4, pb_doubles(positions[:, i])),
                pb_message(5, pb_doubles(np.column_stack((x, y, z, w)))),
            )
            transforms.append(pb_message(1, transform))
        return concat(*transforms)


def _protobuf_string(field: int, text: str) -> bytes:
    """A protobuf string field (shorter than 128 bytes: one-byte length)."""
    raw = text.encode()
    if len(raw) > 127:
        raise ValueError(f"frame name longer than 127 bytes: {text!r}")
    return bytes([field << 3 | 2, len(raw)]) + raw


class _Flavour(ABC):
    """The channels of one flavour of the log, written and read through the same
    `BlockWriter`, chunk layout and `channel_payloads` reader.

    The two flavours hold the same samples on the same `SAMPLE_TOPICS`; they differ in
    the Header's profile, the static channels written at t = 0 and the encoding of
    ``/tf`` and of the flat signals. `prepare` takes the model before any file
    exists (what can fail on it fails there), `register` writes the schemas and
    channels.
    """

    #: The Header record's profile.
    profile: str

    def __init__(self, joints: tuple[str, ...] = ()) -> None:
        #: The arm's joints in the order of its columns, which name the fields of the
        #: flat signals: `prepare` takes them from the model, a reader from the log.
        self.joints = joints

    def prepare(self, model: mujoco.MjModel) -> None:
        """Build the static payloads and the frame poses of ``model``."""
        self.joints = joint_names(model)
        check_joint_names(self.joints)

    @abstractmethod
    def register(self, writer: BlockWriter, fault_labels: tuple[str, ...], measured: bool,
                 signals: tuple[str, ...] = ()) -> tuple[dict[str, int],
                                                        list[tuple[int, bytes]]]:
        """Write schemas and channels (`JOINT_STATES_MEASURED` if ``measured``, then a
        channel per controller signal of ``signals``, last); returns the id of each
        `sample_topics` channel and the messages written once at t = 0, as (channel id,
        payload)."""

    @abstractmethod
    def frames(self, q: np.ndarray, stamps: np.ndarray) -> Rows:
        """``/tf`` payloads."""

    @abstractmethod
    def signal(self, topic: str, stamps: np.ndarray, values: np.ndarray,
               active: np.ndarray | None) -> Rows:
        """Payloads of a flat channel: ``values`` (N, 1 + fields) are ``t`` and the
        fields, ``active`` the ``/fault`` flags (None on other topics)."""

    @abstractmethod
    def read_signal(self, topic: str, stamps: np.ndarray, matrix: np.ndarray,
                    n_faults: int) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The ``values`` and ``active`` a flat channel's payload matrix (one row per
        message) was encoded from, read at their fixed places; None unless encoding
        them again gives back every byte."""

    @abstractmethod
    def fields(self, message: str) -> tuple[str, ...]:
        """The field names of a flat message, ``t`` first (for mcap's decoders)."""

    @abstractmethod
    def time_of(self, payload: bytes) -> float:
        """``t`` of one `TIME_TOPIC` payload."""


class _ProtobufFlavour(_Flavour):
    """The default log: ``/tf``, ``/scene`` and the flat signals in protobuf (Foxglove's
    schemas and package ``fsmc_mj``), the rest ROS 2 CDR; profile ``""``."""

    profile = ""

    def prepare(self, model: mujoco.MjModel) -> None:
        super().prepare(model)
        self._statics = [
            ros2.string_message(urdf_from_model(model)),
            _scene(model).SerializeToString(deterministic=True),
        ]
        self._poses = _Poses(model)

    def register(self, writer: BlockWriter, fault_labels: tuple[str, ...], measured: bool,
                 signals: tuple[str, ...] = ()) -> tuple[dict[str, int],
                                                        list[tuple[int, bytes]]]:
        def ros2_schema(name: str, msgdef: str) -> int:
            return writer.register_schema(name, SchemaEncoding.ROS2, msgdef.encode())

        string_schema = ros2_schema("std_msgs/msg/String", ros2.STRING_MSGDEF)
        joint_state_schema = ros2_schema("sensor_msgs/msg/JointState", JOINT_STATE_MSGDEF)
        scene_schema = register_protobuf_schema(writer, SceneUpdate)
        tf_schema = register_protobuf_schema(writer, FrameTransforms)
        flat_schemas = {
            name: register_protobuf_schema(writer, cls)
            for name, cls in flat_types(self.joints).items()
        }
        cdr, protobuf = MessageEncoding.CDR, MessageEncoding.Protobuf
        description_channel = writer.register_channel(ROBOT_DESCRIPTION, cdr, string_schema)
        scene_channel = writer.register_channel(SCENE, protobuf, scene_schema)
        metadata = _channel_metadata(fault_labels)
        channels = {
            JOINT_STATES: writer.register_channel(JOINT_STATES, cdr, joint_state_schema),
            TF: writer.register_channel(TF, protobuf, tf_schema),
            **{
                topic: writer.register_channel(
                    topic, protobuf, flat_schemas[message], metadata.get(topic)
                )
                for topic, (message, _) in FLAT_TOPICS.items()
            },
        }
        if measured:
            channels[JOINT_STATES_MEASURED] = writer.register_channel(
                JOINT_STATES_MEASURED, cdr, joint_state_schema)
        for name in signals:
            channels[signal_topic(name)] = writer.register_channel(
                signal_topic(name), protobuf, flat_schemas[SIGNAL_MESSAGE])
        return channels, list(zip((description_channel, scene_channel), self._statics,
                                  strict=True))

    def frames(self, q: np.ndarray, stamps: np.ndarray) -> Rows:
        return self._poses.payloads(q, stamps)

    def signal(self, topic: str, stamps: np.ndarray, values: np.ndarray,
               active: np.ndarray | None) -> Rows:
        flat = pb_doubles(values)
        return flat if active is None else concat(
            flat, pb_packed_bools(fault_active_number(self.joints), active))

    def read_signal(self, topic: str, stamps: np.ndarray, matrix: np.ndarray,
                    n_faults: int) -> tuple[np.ndarray, np.ndarray | None] | None:
        k = 1 + len(flat_messages(self.joints)[_message(topic)])
        size = pb_doubles_size(k)
        if matrix.shape[1] < size:
            return None
        values = pb_doubles_values(matrix, k)
        active = None
        if topic == FAULT_TOPIC:
            # The packed field's tag and length (fewer than 128 flags: one byte).
            flags = len(pb_tag(fault_active_number(self.joints), 2)) + 1
            head = size + (0 if n_faults == 0 else flags)
            active = matrix[:, head:].astype(bool)
            if active.shape[1] != n_faults:
                return None
        encoded = self.signal(topic, stamps, values, active)
        return (values, active) if np.array_equal(encoded.array(), matrix.ravel()) else None

    def fields(self, message: str) -> tuple[str, ...]:
        return ("t", *flat_messages(self.joints)[message])

    def time_of(self, payload: bytes) -> float:
        # ``t`` is field 1 whatever the joints: the type of any joint set parses it.
        return flat_types(self.joints)[FLAT_TOPICS[TIME_TOPIC][0]].FromString(payload).t


class _Ros2Flavour(_Flavour):
    """The all-ROS 2 log: profile ``ros2``, every channel a ROS 2 message in CDR.

    ``/tf`` (``tf2_msgs/msg/TFMessage``) holds the frames a joint moves and
    ``/tf_static`` the fixed ones, once, as ``robot_state_publisher`` splits them; the
    flat signals are `SIGNALS_PACKAGE` types (`ros2.signal_msgdef`). ``/scene`` has
    no counterpart: ROS 2 tools draw the arm from ``/robot_description``.
    """

    profile = "ros2"

    def prepare(self, model: mujoco.MjModel) -> None:
        super().prepare(model)
        self._poses = FramePoses(model)
        # Frames are bodies (but the world) then sites; a site never moves in its body.
        moving = [body_joint(model, b) is not None for b in range(1, model.nbody)]
        self._moving = np.array(moving + [False] * model.nsite)
        names = np.array(self._poses.parents), np.array(self._poses.frames)
        self._tf = [list(a[self._moving]) for a in names]
        static = [list(a[~self._moving]) for a in names]
        positions, quats = self._poses.local(np.zeros((1, len(self.joints))))
        self._statics = [
            ros2.string_message(urdf_from_model(model)),
            ros2.tf_message(np.zeros(1, np.int64), *static, positions[:, ~self._moving],
                            quats[:, ~self._moving]).joined(),
        ]

    def register(self, writer: BlockWriter, fault_labels: tuple[str, ...], measured: bool,
                 signals: tuple[str, ...] = ()) -> tuple[dict[str, int],
                                                        list[tuple[int, bytes]]]:
        def channel(topic: str, type_name: str, msgdef: str,
                    metadata: dict[str, str] | None = None) -> int:
            schema = schemas.get(type_name)
            if schema is None:
                schema = schemas[type_name] = writer.register_schema(
                    type_name, SchemaEncoding.ROS2, msgdef.encode())
            return writer.register_channel(topic, MessageEncoding.CDR, schema, metadata)

        schemas: dict[str, int] = {}
        tf_type = "tf2_msgs/msg/TFMessage"
        statics = [
            channel(ROBOT_DESCRIPTION, "std_msgs/msg/String", ros2.STRING_MSGDEF, _LATCHED),
            channel(TF_STATIC, tf_type, ros2.TF_MESSAGE_MSGDEF, _LATCHED),
        ]
        metadata = _channel_metadata(fault_labels)
        channels = {
            JOINT_STATES: channel(JOINT_STATES, "sensor_msgs/msg/JointState", JOINT_STATE_MSGDEF),
            TF: channel(TF, tf_type, ros2.TF_MESSAGE_MSGDEF),
            **{
                topic: channel(topic, f"{ros2.SIGNALS_PACKAGE}/msg/{message}",
                               _signal_msgdef(message, self.joints), metadata.get(topic))
                for topic, (message, _) in FLAT_TOPICS.items()
            },
        }
        if measured:
            channels[JOINT_STATES_MEASURED] = channel(
                JOINT_STATES_MEASURED, "sensor_msgs/msg/JointState", JOINT_STATE_MSGDEF)
        for name in signals:
            channels[signal_topic(name)] = channel(
                signal_topic(name), f"{ros2.SIGNALS_PACKAGE}/msg/{SIGNAL_MESSAGE}",
                _signal_msgdef(SIGNAL_MESSAGE, self.joints))
        return channels, list(zip(statics, self._statics, strict=True))

    def frames(self, q: np.ndarray, stamps: np.ndarray) -> Rows:
        positions, quats = self._poses.local(q)
        return ros2.tf_message(stamps, *self._tf, positions[:, self._moving],
                               quats[:, self._moving])

    def signal(self, topic: str, stamps: np.ndarray, values: np.ndarray,
               active: np.ndarray | None) -> Rows:
        return ros2.signal(stamps, values, active)[0]

    def read_signal(self, topic: str, stamps: np.ndarray, matrix: np.ndarray,
                    n_faults: int) -> tuple[np.ndarray, np.ndarray | None] | None:
        k = 1 + len(flat_messages(self.joints)[_message(topic)])
        flags = np.zeros((1, n_faults), bool) if topic == FAULT_TOPIC else None
        empty, at = ros2.signal(np.zeros(1, np.int64), np.zeros((1, k)), flags)
        if matrix.shape[1] != int(empty.lengths[0]):
            return None
        values = matrix[:, at : at + 8 * k].copy().view("<f8")
        active = None if flags is None else matrix[:, matrix.shape[1] - n_faults :].astype(bool)
        encoded = self.signal(topic, stamps, values, active)
        return (values, active) if np.array_equal(encoded.array(), matrix.ravel()) else None

    def fields(self, message: str) -> tuple[str, ...]:
        return tuple(ros2.field_name(f) for f in ("t", *flat_messages(self.joints)[message]))

    def time_of(self, payload: bytes) -> float:
        return struct.unpack_from("<d", payload, _SIGNAL_T_AT)[0]


def _signal_msgdef(message: str, joints: tuple[str, ...]) -> str:
    """The ``.msg`` schema of a flat message in the ROS 2 flavour."""
    return ros2.signal_msgdef(flat_messages(joints)[message],
                              FAULT_ACTIVE_FIELD if message == "Fault" else None)


#: Where a signal's ``t`` sits in its CDR payload (after the header).
_SIGNAL_T_AT = ros2.signal(np.zeros(1, np.int64), np.zeros((1, 1)))[1]
#: The channel metadata ``ros2 bag record`` writes for a latched topic (transient local
#: durability, so that a late subscriber of a replay gets the one message).
_LATCHED = {"offered_qos_profiles": (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  avoid_ros_namespace_conventions: false\n"
)}


def _channel_metadata(fault_labels: tuple[str, ...]) -> dict[str, dict[str, str]]:
    """Channel metadata by topic: the ``/fault`` channel names the ``faults:`` entries."""
    return {FAULT_TOPIC: {"faults": json.dumps(list(fault_labels))}}


def _flavour(profile: str, joints: tuple[str, ...] = ()) -> _Flavour:
    """The flavour of a log, from its Header's profile, for an arm with ``joints``."""
    flavour = _Ros2Flavour if profile == _Ros2Flavour.profile else _ProtobufFlavour
    return flavour(joints)


class McapRecorder:
    """`Recorder` that writes a run to one crash-safe MCAP file.

    Parameters
    ----------
    out_dir : Path
        Directory of the log; created if missing.
    flush_every : int, default 2000
        Samples per chunk: each is written and flushed to the operating system as
        soon as it is complete, so a killed process loses at most this many samples.
    ros2 : bool, default False
        Write the all-ROS 2 flavour (profile ``ros2``, every channel ROS 2 CDR, see
        docs/logging.md) instead of the default one.
    path : Path, optional
        Write the log to exactly this file (replacing it when it exists) instead of a
        new name in ``out_dir``.

    Attributes
    ----------
    path : Path or None
        Final path of the log, set by `start`; the file exists under this name only
        after `finish` (``path`` + ``.part`` until then).

    Notes
    -----
    `abort` leaves the ``.part`` file in place (its complete chunks flushed) so that
    `recover` can rescue the samples written before the failure.
    """

    def __init__(self, out_dir: Path, *, flush_every: int = 2000, ros2: bool = False,
                 path: Path | None = None) -> None:
        if flush_every < 1:
            raise ValueError(f"flush_every must be >= 1, got {flush_every}")
        self.out_dir = Path(out_dir)
        self.flush_every = flush_every
        self._flavour = _Ros2Flavour() if ros2 else _ProtobufFlavour()
        self._target = None if path is None else Path(path)
        self.path: Path | None = None
        self._file: IO[bytes] | None = None
        self._writer: BlockWriter | None = None

    def start(self, info: RunInfo) -> None:
        """Create ``NAME.mcap.part``; write schemas, channels, run metadata, attachments
        and the static messages (``/robot_description``, and ``/scene`` or
        ``/tf_static``), then flush."""
        if self._writer is not None:
            raise RuntimeError("McapRecorder.start called twice")
        # What can fail on a model the URDF cannot describe runs before any file exists.
        self._flavour.prepare(info.model)
        if self._target is not None:
            self._target.parent.mkdir(parents=True, exist_ok=True)
            self.path = self._target
            # Open until finish or abort, like the part of create_part.
            self._file = open_for_writing(self._target.with_name(self._target.name + PART))
        else:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S_%f")
            safe_name = re.sub(r"[^A-Za-z0-9._-]+", "_", info.scenario_name) or "run"
            self.path, self._file = create_part(self.out_dir, f"{safe_name}-{stamp}", ".mcap")
        try:
            self._start_file(info)
        except BaseException:
            # No sample is in the file yet (a full disk, say): leave no useless .part behind.
            discard(self._file)
            self._file = self._writer = None
            raise

    def _start_file(self, info: RunInfo) -> None:
        """The part of `start` that writes: everything before the first sample."""
        assert self._file is not None
        writer = self._writer = BlockWriter(
            self._file, profile=self._flavour.profile,
            library=f"fsmc_mj/{package_version()} {LIBRARY_IDENTIFIER}",
        )
        self._channels, statics = self._flavour.register(writer, info.fault_labels,
                                                         info.measured, info.signals)
        self._pending = Pending(len(info.fault_labels))  # samples not yet in a chunk

        # The versions of this process unless the run says otherwise (a converted log
        # keeps those of the run it holds).
        self._run = {
            "fsmc_mj_version": package_version(),
            "mujoco_version": mujoco.__version__,
            "numpy_version": np.__version__,
            **info.metadata,
            "scenario_name": info.scenario_name,
            "git_commit": info.metadata.get("git_commit", "unknown"),
            "seed": str(info.seed),
        }
        start_record = _with_status(self._run, "running", None, "", 0, 0, 0)
        writer.add_metadata(RUN_START_METADATA, start_record)
        attachments = [
            (SCENARIO_ATTACHMENT, "application/yaml", info.scenario_text),
            (RESOLVED_ATTACHMENT, "application/yaml", info.resolved_yaml),
            (mjcf_attachment(info.model), MJCF_MEDIA_TYPE, info.mjcf_xml),
        ]
        for name, media_type, text in attachments:
            if text is not None:
                # Times are 0, not wall clock, so that reruns give identical files.
                writer.add_attachment(name, media_type, text.encode())
        writer.add_block(
            [channel for channel, _ in statics],
            np.zeros(1, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
            [constant(1, payload) for _, payload in statics],
        )

        self._written = 0
        self._first_t = self._last_t = 0.0
        self._last_v_t: tuple[float, float] | None = None  # (V, t) of the last sample
        self._flush()

    def write(self, chunk: RunResult) -> None:
        """Take the samples of ``chunk``; each time `flush_every` samples have come, write
        them as one chunk (every channel's messages, sample by sample) and flush it."""
        self._require_writer()
        self._pending.add(chunk)
        while self._pending.count >= self.flush_every:
            self._write_block(self.flush_every)

    def _write_block(self, count: int | None = None) -> None:
        """Write the first ``count`` pending samples (all when None) as one chunk, flush."""
        writer = self._require_writer()
        block = self._pending.take(count)
        if block is None:
            return
        n = len(block)
        stamps = log_time_ns(block.t)
        payloads = [
            _joint_states(stamps, self._flavour.joints, block.q, block.qdot, block.tau_applied),
            self._flavour.frames(block.q, stamps),
        ]
        sources = {**block.arrays(), "lyapunov": self._lyapunov(block.t, block.s)}
        for topic, (_, arrays) in FLAT_TOPICS.items():
            values = np.column_stack([block.t, *(sources[a] for a in arrays)])
            active = block.fault_active if topic == FAULT_TOPIC else None
            payloads.append(self._flavour.signal(topic, stamps, values, active))
        if JOINT_STATES_MEASURED in self._channels:
            payloads.append(_joint_states(stamps, self._flavour.joints, block.q_measured,
                                          block.qdot_measured, np.zeros((n, 0))))
        for topic in sample_topics(self._channels):
            if (name := signal_name(topic)) is not None:
                values = np.column_stack([block.t, block.signals[name]])
                payloads.append(self._flavour.signal(topic, stamps, values, None))
        sequence = (self._written + np.arange(n)) & 0xFFFFFFFF
        channels = [self._channels[topic] for topic in sample_topics(self._channels)]
        writer.add_block(channels, stamps, sequence, payloads)
        self._flush()
        if self._written == 0:
            self._first_t = float(block.t[0])
        self._last_t = float(block.t[-1])
        self._written += n

    def finish(self, result: RunResult) -> None:
        """Write samples of ``result`` not yet written, the final run and metrics
        metadata and the summary; fsync and rename ``.part`` to `path`."""
        writer = self._require_writer()
        self._pending.add_rest(result, self._written)
        self._write_block()
        run = _with_status(
            self._run,
            result.status,
            result.status_time,
            result.status_reason,
            self._written,
            self._first_t,
            self._last_t,
        )
        writer.add_metadata(RUN_METADATA, run)
        writer.add_metadata(METRICS_METADATA, flatten_metrics(result.metrics))
        writer.finish()
        assert self._file is not None and self.path is not None
        file, self._file, self._writer = self._file, None, None
        commit(file, self.path)

    def abort(self) -> None:
        """Write the samples taken, close the file and leave ``path.part`` for `recover`."""
        if self._writer is None or self._file is None:
            return
        try:
            self._write_block()
            self._flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
            self._file = self._writer = None

    def _require_writer(self) -> BlockWriter:
        if self._writer is None:
            raise RuntimeError("McapRecorder is not started (or already finished)")
        return self._writer

    def _flush(self) -> None:
        # A chunk is complete once written: handed to the OS, it outlives this process.
        # fsync (durability against a power cut) costs ~3 ms here, so only commit
        # and abort pay it.
        assert self._file is not None
        self._file.flush()

    def _lyapunov(self, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``[V, V_dot]`` per sample: V = ½ sᵀs, V_dot a backward difference that
        continues across chunks and is 0 at the first sample."""
        # A diverging run may overflow to inf and inf - inf: nan is the honest value.
        with np.errstate(over="ignore", invalid="ignore"):
            v = 0.5 * (s * s).sum(axis=1)
            prev_v, prev_t = self._last_v_t if self._last_v_t is not None else (v[0], t[0])
            dv = np.diff(v, prepend=prev_v)
            dt = np.diff(t, prepend=prev_t)
            v_dot = np.divide(dv, dt, out=np.zeros_like(dv), where=dt != 0)
        self._last_v_t = (float(v[-1]), float(t[-1]))
        return np.column_stack((v, v_dot))


def _fault_labels(channels: Iterable[Channel]) -> list[str]:
    """The label of each ``faults:`` entry, from the ``/fault`` channel's metadata."""
    for channel in channels:
        if channel.topic == FAULT_TOPIC:
            return json.loads(channel.metadata.get("faults", "[]"))
    return []


def _read_metadata(reader: McapReader) -> tuple[dict[str, str], dict[str, Any]]:
    """The `RUN_METADATA` record and the decoded metrics of a log."""
    run: dict[str, str] = {}
    metrics: dict[str, Any] = {}
    for record in reader.iter_metadata():
        if record.name == RUN_METADATA:
            run = dict(record.metadata)
        elif record.name == METRICS_METADATA:
            metrics = _unflatten(record.metadata)
    return run, metrics


def load_log(path: Path) -> RunResult:
    """Rebuild the `RunResult` of a log written by `McapRecorder` (or `recover`).

    Every array is bit-identical to the one recorded. A recovered log whose last
    chunk was cut mid-sample is trimmed to the samples every channel holds; its
    status is ``interrupted`` at its last sample.

    Parameters
    ----------
    path : Path
        A finished ``.mcap`` log.

    Returns
    -------
    RunResult
        Arrays, status, metrics and scenario name of the run.

    Raises
    ------
    UserError
        If ``path`` is not a finished fsmc-mj log (see `log_summary`).
    """
    # Fresh factories per file: the protobuf one caches classes by schema id.
    factories = [Ros2DecoderFactory(), ProtobufDecoderFactory()]
    with _open_log(path, factories) as (f, reader, summary, run, metrics):
        labels = _fault_labels(summary.channels.values())
        topics = [topic for topic in sample_topics(c.topic for c in summary.channels.values())
                  if topic != TF]
        try:
            flavour = _flavour(reader.get_header().profile, _log_joints(reader))
            arrays = _arrays_from_payloads(channel_payloads(f, summary, topics), len(labels),
                                           flavour)
            if arrays is None:  # not a file of `BlockWriter`'s shape: mcap's decoders
                arrays = _arrays_from_messages(reader, topics, len(labels), flavour)
        except (*_TRUNCATION_ERRORS, KeyError, AttributeError, ET.ParseError) as exc:
            raise UserError(f"corrupt MCAP log: {exc}", file=str(path)) from None
    if run.get("status") == RECOVERED:
        status, reason = "interrupted", RECOVERED_REASON
        status_time = float(arrays["t"][-1]) if len(arrays["t"]) else None
    else:
        status, reason = run.get("status", "ok"), run.get("status_reason", "")
        status_time = float(run["status_time"]) if run.get("status_time") else None
    return RunResult(
        t=arrays["t"],
        **{name: arrays[name] for name in JOINT_ARRAYS},
        fault_active=arrays["fault_active"],
        q_measured=arrays.get("q_measured"),
        qdot_measured=arrays.get("qdot_measured"),
        signals={name: arrays[topic] for topic in topics
                 if (name := signal_name(topic)) is not None},
        status=status,
        status_time=status_time,
        status_reason=reason,
        metrics=metrics,
        scenario_name=run.get("scenario_name", ""),
    )


def _log_joints(reader: McapReader) -> tuple[str, ...]:
    """The joints of a log's arm: the names of its first ``/joint_states`` message; in a
    log of no sample, the moving joints of its URDF (``/robot_description``), which
    `urdf_from_model` writes in the same order."""
    for _, _, _, state in reader.iter_decoded_messages([JOINT_STATES], log_time_order=False):
        return tuple(state.name)
    for _, _, _, description in reader.iter_decoded_messages([ROBOT_DESCRIPTION]):
        robot = ET.fromstring(description.data)
        return tuple(j.get("name") for j in robot.iter("joint") if j.get("type") != "fixed")
    return ()


#: The JointState channels: topic, whether it has efforts, the `RunResult` arrays of its
#: positions and velocities.
_STATE_ARRAYS = ((JOINT_STATES, True, ("q", "qdot")),
                 (JOINT_STATES_MEASURED, False, ("q_measured", "qdot_measured")))


def _split_flat(arrays: dict[str, np.ndarray], topic: str, values: np.ndarray,
                n: int) -> None:
    """Put the ``t`` and double columns of a flat channel's (N, fields) values of an arm
    of ``n`` joints where `RunResult` has them (``lyapunov`` is derived, not kept)."""
    if topic == TIME_TOPIC:
        arrays["t"] = values[:, 0].copy()
    for i, name in enumerate(FLAT_TOPICS[topic][1]):
        if name in JOINT_ARRAYS:
            arrays[name] = values[:, 1 + n * i : 1 + n * (i + 1)].copy()


def _arrays_from_payloads(payloads: dict[str, tuple[np.ndarray, np.ndarray]] | None,
                          n_faults: int, flavour: _Flavour) -> dict[str, np.ndarray] | None:
    """`RunResult` arrays from each channel's payload matrix (`channel_payloads`), or
    None if a payload is not what `McapRecorder` writes.

    The values are read at their fixed places, then encoded again with the writer's
    own encoders: only if that gives back every byte are they taken, so the result is
    the one mcap's decoders give, bit for bit.
    """
    if payloads is None:
        return None
    n = min(len(times) for times, _ in payloads.values())
    stamps = payloads[JOINT_STATES][0][:n].astype(np.int64)
    joints = flavour.joints
    arrays: dict[str, np.ndarray] = {}
    for topic, efforts, names in _STATE_ARRAYS:
        if topic not in payloads:
            continue
        state = _read_joint_states(stamps, payloads[topic][1][:n], joints,
                                   len(joints) if efforts else 0)
        if state is None:
            return None
        arrays.update(zip(names, state[:2], strict=True))
    for topic in FLAT_TOPICS:
        times, matrix = payloads[topic]
        read = flavour.read_signal(topic, times[:n].astype(np.int64), matrix[:n], n_faults)
        if read is None:
            return None
        values, active = read
        if active is not None:
            arrays["fault_active"] = active
        _split_flat(arrays, topic, values, len(joints))
    for topic in payloads:
        if signal_name(topic) is not None:
            times, matrix = payloads[topic]
            read = flavour.read_signal(topic, times[:n].astype(np.int64), matrix[:n], n_faults)
            if read is None:
                return None
            arrays[topic] = read[0][:, 1:].copy()  # a signal's channel: its name's values
    return arrays


def _arrays_from_messages(reader: McapReader, topics: list[str], n_faults: int,
                          flavour: _Flavour) -> dict[str, np.ndarray]:
    """`RunResult` arrays from messages decoded one by one by mcap's decoders."""
    rows: dict[str, list[Any]] = {topic: [] for topic in topics}
    for _, channel, _, decoded in reader.iter_decoded_messages(topics, log_time_order=False):
        rows[channel.topic].append(decoded)
    n = min(len(msgs) for msgs in rows.values())
    joints = len(flavour.joints)
    arrays: dict[str, np.ndarray] = {}
    for topic, _, (position, velocity) in _STATE_ARRAYS:
        if topic in rows:
            states = rows[topic][:n]
            arrays[position] = np.array([m.position for m in states], float).reshape(n, joints)
            arrays[velocity] = np.array([m.velocity for m in states], float).reshape(n, joints)
    for topic, (message, _) in FLAT_TOPICS.items():
        fields = flavour.fields(message)
        values = np.array([[getattr(m, f) for f in fields] for m in rows[topic][:n]], dtype=float)
        _split_flat(arrays, topic, values.reshape(n, len(fields)), joints)
    fields = flavour.fields(SIGNAL_MESSAGE)[1:]
    for topic in rows:
        if signal_name(topic) is not None:
            values = np.array([[getattr(m, f) for f in fields] for m in rows[topic][:n]], float)
            arrays[topic] = values.reshape(n, joints)
    active = [list(getattr(m, FAULT_ACTIVE_FIELD)) for m in rows[FAULT_TOPIC][:n]]
    arrays["fault_active"] = np.array(active, dtype=bool).reshape(n, n_faults)
    return arrays


def _complete_records(stream: IO[bytes]) -> Iterator[McapRecord]:
    """Records of a possibly truncated MCAP stream, chunks expanded, up to the first
    incomplete or corrupt record (a chunk counts only if its CRC matches)."""
    records = StreamReader(stream, emit_chunks=True).records
    while True:
        try:
            record = next(records)
            expanded = (
                breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            )
        except (StopIteration, *_TRUNCATION_ERRORS):
            return  # the end, or the cut: every complete record is out
        yield from expanded


def recover(part_path: Path) -> Path:
    """Rewrite the complete part of a truncated log into a valid ``NAME.mcap``.

    Every message of every complete chunk up to the last sample that every per-sample
    channel holds, every attachment and metadata record are copied unchanged; a
    `RUN_METADATA` record (taken from `RUN_START_METADATA` unless the cut came after
    `McapRecorder.finish` wrote one) is added with status
    ``recovered`` and the sample count, duration and time of the last complete sample. The
    output is written to ``NAME.mcap.recover.part`` and renamed; ``part_path`` is
    left untouched. An existing ``NAME.mcap`` is never overwritten (a counter
    suffix is added); a log already recovered from this part is not written again.

    Parameters
    ----------
    part_path : Path
        The ``NAME.mcap.part`` of a run that did not finish.

    Returns
    -------
    Path
        The recovered log.

    Raises
    ------
    UserError
        If ``part_path`` is not an unfinished fsmc-mj log (a finished one included: it
        is refused, nothing is written), holds no complete message, or was recovered
        already (naming that log).
    """
    part_path = Path(part_path)
    with open_for_reading(part_path) as src:
        records = list(_complete_records(src))
    _check_part(records, part_path)
    stem = part_path.name.removesuffix(PART).removesuffix(".mcap")
    done = _recovered_log(records, part_path.parent, stem)
    if done is not None:
        raise UserError(f"already recovered into {done.name}", file=str(part_path))
    final, out = create_part(part_path.parent, stem, ".mcap", ".recover" + PART)
    try:
        _copy_records(records, Writer(out))
        commit(out, final)
    except BaseException:
        discard(out)
        raise
    return final


def _recovered_log(records: list[McapRecord], directory: Path, stem: str) -> Path | None:
    """The log `recover` already wrote from the part of ``records``, if any: a
    ``stem[-k].mcap`` in ``directory`` with status ``recovered`` and the part's
    `RUN_START_METADATA` record."""
    start = next(dict(r.metadata) for r in records
                 if isinstance(r, Metadata) and r.name == RUN_START_METADATA)
    name = re.compile(rf"{re.escape(stem)}(-\d+)?\.mcap")
    for path in sorted(p for p in directory.iterdir() if name.fullmatch(p.name)):
        try:
            with open_for_reading(path) as f:
                meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
        except (OSError, McapError):
            continue  # not a log recover wrote
        if (meta.get(RUN_METADATA, {}).get("status") == RECOVERED
                and meta.get(RUN_START_METADATA) == start):
            return path
    return None


def _check_part(records: list[McapRecord], path: Path) -> None:
    """A `UserError` unless ``records`` (`_complete_records`) are those of an unfinished
    log of `McapRecorder` with at least one complete message."""
    if not records or not isinstance(records[0], Header):
        raise UserError(_not_mcap(path), file=str(path))
    ours = any(isinstance(r, Metadata) and r.name == RUN_START_METADATA for r in records)
    finished = any(isinstance(r, Footer) for r in records)
    if ours and finished:
        raise UserError("a finished log: nothing to recover", file=str(path))
    if not any(isinstance(r, Message) for r in records) and not finished:
        raise UserError("no complete message (truncated before its first chunk)",
                        file=str(path))
    if not ours:
        raise UserError("not an fsmc-mj log (no fsmc_mj.run_start record)", file=str(path))


def _copy_records(records: list[McapRecord], writer: Writer) -> None:
    """Copy ``records`` (checked by `_check_part`) into ``writer`` and finish it with a
    ``recovered`` run record.

    A chunk may end between the channels of one sample; messages past the last sample
    that every per-sample channel holds are dropped, so the recovered log is consistent.
    """
    header, records = records[0], records[1:]
    topic_of = {r.id: r.topic for r in records if isinstance(r, Channel)}
    per_sample = sample_topics(topic_of.values())
    held = dict.fromkeys(per_sample, 0)
    for r in records:
        if isinstance(r, Message) and topic_of.get(r.channel_id) in held:
            held[topic_of[r.channel_id]] += 1
    complete = min(held.values())
    writer.start(profile=header.profile, library=header.library)
    schema_ids: dict[int, int] = {}
    channels: dict[int, tuple[int, str]] = {}  # old id -> (new id, topic)
    counts = dict.fromkeys(per_sample, 0)
    times: list[bytes] = []  # TIME_TOPIC payloads, to find the last complete sample
    run: dict[str, str] = {}
    start: dict[str, str] = {}
    n_messages = 0
    for record in records:
        if isinstance(record, DataEnd):
            break  # what follows is the summary, which the writer rebuilds
        if isinstance(record, Schema):
            schema_ids[record.id] = writer.register_schema(
                record.name, record.encoding, record.data
            )
        elif isinstance(record, Channel):
            new_id = writer.register_channel(
                record.topic,
                record.message_encoding,
                schema_ids.get(record.schema_id, 0),
                record.metadata,
            )
            channels[record.id] = (new_id, record.topic)
        elif isinstance(record, Message):
            new_id, topic = channels[record.channel_id]
            if topic in counts and counts[topic] >= complete:
                continue  # part of a sample that the cut left incomplete
            writer.add_message(
                new_id, record.log_time, record.data, record.publish_time, record.sequence
            )
            n_messages += 1
            if topic in counts:
                counts[topic] += 1
            if topic == TIME_TOPIC:
                times.append(record.data)
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
        elif isinstance(record, Metadata):
            if record.name == RUN_METADATA:
                run = dict(record.metadata)  # replaced by the recovered one below
                continue
            if record.name == RUN_START_METADATA:
                start = dict(record.metadata)
            writer.add_metadata(record.name, record.metadata)
    n = min(counts.values())
    time_of = _flavour(header.profile).time_of
    first_t, last_t = (time_of(times[i]) for i in (0, n - 1)) if n else (0.0, 0.0)
    writer.add_metadata(
        RUN_METADATA,
        _with_status(
            run or start, RECOVERED, last_t if n else None, RECOVERED_REASON, n, first_t, last_t
        ),
    )
    writer.finish()


def log_summary(path: Path) -> dict[str, Any]:
    """What a log holds, read from its summary and metadata (and its joints from its first
    ``/joint_states`` message).

    Parameters
    ----------
    path : Path
        A finished ``.mcap`` log.

    Returns
    -------
    dict
        ``scenario``, ``status`` (as recorded: ``recovered`` stays ``recovered``),
        ``status_time``, ``status_reason``, ``channels`` (topic -> message count),
        ``sample_count``, ``duration`` (s), ``metrics``, ``attachments`` (names),
        ``faults`` (the label of each ``faults:`` entry), ``joints`` (the arm's joints, in
        the order of its columns; none for a log of no sample), ``run`` (the whole
        `RUN_METADATA` record) and ``profile`` (``""``, or ``"ros2"`` for the ROS 2
        flavour).

    Raises
    ------
    UserError
        If ``path`` is missing, a directory, not an MCAP file, not finished (an
        unfinished ``.part``: `recover` it), or an MCAP file another tool wrote.
    """
    with _open_log(path, [Ros2DecoderFactory()]) as (_, reader, summary, run, metrics):
        try:
            joints = _log_joints(reader)
        except (*_TRUNCATION_ERRORS, KeyError, AttributeError, ET.ParseError) as exc:
            raise UserError(f"corrupt MCAP log: {exc}", file=str(path)) from None
        counts = summary.statistics.channel_message_counts
        channels = {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}
        attachments = [index.name for index in summary.attachment_indexes]
        faults = _fault_labels(summary.channels.values())
        profile = reader.get_header().profile
    status_time = run.get("status_time")
    return {
        "scenario": run.get("scenario_name", ""),
        "status": run.get("status", ""),
        "status_time": float(status_time) if status_time else None,
        "status_reason": run.get("status_reason", ""),
        "channels": channels,
        "sample_count": min(channels.get(topic, 0) for topic in sample_topics(channels)),
        "duration": float(run.get("duration_s", "0")),
        "metrics": metrics,
        "attachments": attachments,
        "faults": faults,
        "joints": list(joints),
        "run": run,
        "profile": profile,
    }


#: The first bytes of a Rerun recording (``.rrd``), to name what was given instead.
_RRD_MAGIC = b"RRF2"


def _not_mcap(path: Path) -> str:
    with open_for_reading(path) as f:
        head = f.read(len(_RRD_MAGIC))
    what = "a Rerun recording" if head == _RRD_MAGIC else "empty" if not head else "other data"
    return f"not an MCAP file ({what})"


@contextlib.contextmanager
def _open_log(path: Path, decoder_factories: list | None = None
              ) -> Iterator[tuple[IO[bytes], McapReader, Any, dict[str, str], dict[str, Any]]]:
    """A finished fsmc-mj log: its file, reader, summary, `RUN_METADATA` and metrics.

    Raises
    ------
    UserError
        Naming ``path`` once: not an MCAP file, not finished, not written by fsmc-mj.
    """
    path = Path(path)
    with open_for_reading(path) as f:
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise UserError(_not_mcap(path), file=str(path))
        f.seek(0)
        reader = make_reader(f, decoder_factories=decoder_factories or [])
        try:
            summary = reader.get_summary()
            run, metrics = _read_metadata(reader)
        except (*_TRUNCATION_ERRORS, json.JSONDecodeError):
            raise UserError("not a finished MCAP log: `fsmc-mj recover` it", file=str(path)) \
                from None
        if summary is None or summary.statistics is None or not run:
            raise UserError("not an fsmc-mj log (an MCAP file without its fsmc_mj.run record)",
                            file=str(path))
        yield f, reader, summary, run, metrics


def run_info(path: Path) -> tuple[RunInfo, RunResult]:
    """The `RunInfo` a finished log describes and its `RunResult` (`load_log`).

    Scenario and MJCF come from the log's attachments (the MJCF is compiled, so it
    must be self-contained), name, seed and metadata from its `RUN_METADATA` record,
    the fault labels from the ``/fault`` channel.

    Raises
    ------
    UserError
        If ``path`` is not a finished fsmc-mj log or has no MJCF attachment.
    """
    summary = log_summary(path)
    run = summary["run"]
    result = load_log(path)
    try:
        with open_for_reading(path) as f:
            attachments = list(make_reader(f).iter_attachments())
        texts = {a.name: a.data.decode() for a in attachments}
        mjcf = next((a.data.decode() for a in attachments if a.media_type == MJCF_MEDIA_TYPE),
                    None)
        if mjcf is None:
            raise KeyError("MJCF attachment")
        info = RunInfo(
            scenario_name=run.get("scenario_name", result.scenario_name),
            scenario_text=texts.get(SCENARIO_ATTACHMENT),
            resolved_yaml=texts.get(RESOLVED_ATTACHMENT, ""),
            mjcf_xml=mjcf,
            model=mujoco.MjModel.from_xml_string(mjcf),
            seed=int(run["seed"]),
            # The record's own keys: the run's identity is in the fields above, and how
            # it ended is logged again by `finish`, from the result.
            metadata={k: v for k, v in run.items() if k not in (*_IDENTITY_KEYS, *_END_KEYS)},
            fault_labels=tuple(summary["faults"]),
            measured=JOINT_STATES_MEASURED in summary["channels"],
            signals=tuple(name for topic in summary["channels"]
                          if (name := signal_name(topic)) is not None),
        )
    except KeyError as exc:
        raise UserError(f"the log has no {exc.args[0]}", file=str(path)) from None
    except ValueError as exc:  # a bad MJCF, an attachment that is not UTF-8, a bad seed
        raise UserError(f"cannot read the run: {exc}", file=str(path)) from None
    return info, result


def convert_log(source: Path, target: Path, *, ros2: bool = True) -> Path:
    """Write the run of the finished log ``source`` again, as ``target``, in the ROS 2
    flavour (``ros2=False``: the default one).

    ``target`` is written as ``target.part`` and renamed (an existing file is
    replaced); if writing fails, the ``.part`` is removed. Every array, the metadata,
    metrics and attachments are carried over; `load_log` gives the same `RunResult`
    from both files (a recovered log's status reads ``interrupted`` in both).

    Returns
    -------
    Path
        ``target``.
    """
    info, result = run_info(source)
    recorder = McapRecorder(Path(target).parent, ros2=ros2, path=Path(target))
    recorder.start(info)
    try:
        recorder.write(result)
        recorder.finish(result)
    except BaseException:
        # The conversion has failed: whatever abort would keep is discarded, so a
        # second failure inside it (the same full disk) must not stop the clean-up.
        with contextlib.suppress(Exception):
            recorder.abort()
        with contextlib.suppress(OSError):
            os.unlink(f"{target}.part")
        raise
    return Path(target)
