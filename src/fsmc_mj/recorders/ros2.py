"""ROS 2 message definitions and their CDR payloads, a whole block of messages at once.

The ``ros2msg`` schema of a channel is its type's ``.msg`` text followed by the
text of every type it uses, each after a line of 80 ``=`` and ``MSG: pkg/Type``, as
``ros2 bag record`` writes it; readers (``rosbags``, ``mcap_ros2``, Foxglove) build the
types from it, so the testbench's own types need no ROS package to be read.

Every payload is built by `fsmc_mj.recorders.wire.Cdr`; the encoders return, with
the payloads, the offsets at which the values they were given sit, so that a reader
takes the values from there and checks them by encoding them again.
"""

from __future__ import annotations

import numpy as np

from fsmc_mj.recorders.wire import Cdr, Rows

__all__ = [
    "JOINT_STATE_MSGDEF",
    "SIGNALS_PACKAGE",
    "STRING_MSGDEF",
    "TF_MESSAGE_MSGDEF",
    "TIME_MSGDEF",
    "field_name",
    "joint_states",
    "msgdef",
    "signal",
    "signal_msgdef",
    "string_message",
    "tf_message",
]

#: The package of the testbench's own message types (``fsmc_mj_msgs/msg/Reference``).
SIGNALS_PACKAGE = "fsmc_mj_msgs"
_SEPARATOR = "=" * 80

TIME_MSGDEF = "int32 sec\nuint32 nanosec\n"
_HEADER_MSGDEF = "builtin_interfaces/Time stamp\nstring frame_id\n"
STRING_MSGDEF = "string data\n"
_HEADER_DEPS = (("std_msgs/Header", _HEADER_MSGDEF), ("builtin_interfaces/Time", TIME_MSGDEF))


def msgdef(text: str, *dependencies: tuple[str, str]) -> str:
    """A ``ros2msg`` schema: ``text``, then each ``(pkg/Type, text)`` it depends on."""
    return text + "".join(f"{_SEPARATOR}\nMSG: {name}\n{body}" for name, body in dependencies)


JOINT_STATE_MSGDEF = msgdef(
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
    "float64[] effort\n",
    *_HEADER_DEPS,
)


TF_MESSAGE_MSGDEF = msgdef(
    "geometry_msgs/TransformStamped[] transforms\n",
    ("geometry_msgs/TransformStamped",
     "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"),
    *_HEADER_DEPS,
    ("geometry_msgs/Transform",
     "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
)


def field_name(name: str) -> str:
    """A ROS 2 field name (lower case, as rosidl requires) for one of ours (``V_dot``)."""
    return name.lower()


def signal_msgdef(fields: tuple[str, ...], flags: str | None = None) -> str:
    """Schema of a testbench signal: a header stamped with the sample time, the exact
    float sample time ``t``, a ``float64`` per field and optionally ``bool[] flags``."""
    lines = ["std_msgs/Header header", "float64 t", *(f"float64 {field_name(f)}" for f in fields)]
    if flags is not None:
        lines.append(f"bool[] {flags}")
    return msgdef("\n".join(lines) + "\n", *_HEADER_DEPS)


def _header(cdr: Cdr, stamps: np.ndarray, frame_id: str) -> None:
    cdr.time(stamps)
    cdr.string(frame_id)


def joint_states(stamps: np.ndarray, names: tuple[str, ...], position: np.ndarray,
                 velocity: np.ndarray, effort: np.ndarray) -> tuple[Rows, list[int]]:
    """``sensor_msgs/msg/JointState`` payloads (empty ``frame_id``) and the offsets of
    ``position``, ``velocity`` and ``effort`` (each (N, len(names)), or (N, 0): an empty
    array)."""
    cdr = Cdr(len(stamps))
    _header(cdr, stamps, "")
    cdr.count(len(names))
    for name in names:
        cdr.string(name)
    offsets = []
    for values in (position, velocity, effort):
        cdr.count(values.shape[1])
        offsets.append(cdr.values(values, "<f8"))
    return cdr.rows(), offsets


def tf_message(stamps: np.ndarray, parents: list[str], children: list[str],
               positions: np.ndarray, quats_wxyz: np.ndarray) -> Rows:
    """``tf2_msgs/msg/TFMessage`` payloads: per message, one transform per frame.

    Parameters
    ----------
    stamps : ndarray, shape (N,)
        Time of each message, ns (every transform's stamp).
    parents, children : list of str
        Frame ids of each transform.
    positions : ndarray, shape (N, frames, 3)
    quats_wxyz : ndarray, shape (N, frames, 4)
        Each frame's pose in its parent's; MuJoCo's w, x, y, z order (ROS's is x, y, z, w).
    """
    cdr = Cdr(len(stamps))
    cdr.count(len(children))
    for i, (parent, child) in enumerate(zip(parents, children, strict=True)):
        _header(cdr, stamps, parent)
        cdr.string(child)
        cdr.values(positions[:, i], "<f8")
        cdr.values(quats_wxyz[:, i][:, [1, 2, 3, 0]], "<f8")
    return cdr.rows()


def signal(stamps: np.ndarray, values: np.ndarray,
           flags: np.ndarray | None = None) -> tuple[Rows, int]:
    """Payloads of a `signal_msgdef` type: ``values`` (N, 1 + fields) are ``t`` and the
    fields, ``flags`` (N, k) the ``bool[]``; returns them and the offset of ``t``."""
    cdr = Cdr(len(stamps))
    _header(cdr, stamps, "")
    at = cdr.values(values, "<f8")
    if flags is not None:
        cdr.count(flags.shape[1])
        if flags.shape[1]:
            cdr.values(np.asarray(flags, dtype=bool).view(np.uint8), "<u1")
    return cdr.rows(), at


def string_message(text: str) -> bytes:
    """A ``std_msgs/msg/String`` payload."""
    cdr = Cdr(1)
    cdr.string(text)
    return cdr.rows().joined()
