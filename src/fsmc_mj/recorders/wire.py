"""Wire encodings of a whole block of messages at once: protobuf, ROS 2 CDR, MCAP records.

A 10 s run at 1 kHz logs ten messages a sample, 100 000 in all. Built one by one
through ``protobuf``, ``mcap_ros2`` and ``mcap.Writer`` they cost about 80 µs a
sample, more than the physics (50 µs). The messages of one log have fixed schemas,
so each field of a block of N messages is one column, and a block is encoded with a
few NumPy operations per field.

`Rows` holds N byte strings as a list of fields, each a padded matrix with the length
of each row's bytes; concatenating fields joins lists, and the encoded block is
gathered once. What the encoders produce, tests hold against the libraries they stand
in for: mcap_ros2's CDR byte for byte (`Cdr`); protobuf messages parse to the same values
(and are byte-identical to protobuf's own serialization but for one thing: doubles
equal to 0.0 are written, not left out, see `pb_doubles`); MCAP Message records and
message indexes read back through ``mcap``'s readers.
"""

from __future__ import annotations

import functools
import itertools
import struct

import numpy as np

__all__ = [
    "CDR_HEADER",
    "MESSAGE_INDEX_HEAD",
    "MESSAGE_PAYLOAD_AT",
    "Cdr",
    "Rows",
    "concat",
    "constant",
    "little_endian",
    "mcap_message_records",
    "pb_doubles",
    "pb_doubles_size",
    "pb_doubles_values",
    "pb_message",
    "pb_packed_bools",
    "pb_tag",
    "pb_varint",
    "varint",
]

#: Fewest rows per run of equal layout, on average, for `Rows.array` to copy run by run.
_ROWS_PER_RUN = 16


class Rows:
    """N byte strings, kept as the list of fields they are made of.

    Each part is a padded matrix ``data`` (uint8, shape (N, W)) and how many of its
    leading bytes each row keeps, ``size`` (shape (N,); None: all W). Concatenating
    strings joins the lists without copying; the bytes are gathered once, by `joined`.
    """

    __slots__ = ("n", "parts")

    def __init__(self, n: int, parts: tuple[tuple[np.ndarray, np.ndarray | None], ...]) -> None:
        for data, size in parts:
            if data.ndim != 2 or data.shape[0] != n or (size is not None and size.shape != (n,)):
                raise ValueError(f"a part of shape {data.shape} does not fit {n} rows")
        self.n, self.parts = n, parts

    def __len__(self) -> int:
        return self.n

    @property
    def lengths(self) -> np.ndarray:
        """Length of each string, shape (N,)."""
        total = np.full(self.n, sum(d.shape[1] for d, size in self.parts if size is None))
        for _, size in self.parts:
            if size is not None:
                total += size
        return total

    def _gathered(self) -> tuple[np.ndarray, np.ndarray | None]:
        if not self.parts:
            return np.empty((self.n, 0), np.uint8), None
        data = np.hstack([d for d, _ in self.parts])
        mask = None
        column = 0
        for d, size in self.parts:
            width = d.shape[1]
            if size is not None:  # only the parts of varying length need a mask
                if mask is None:
                    mask = np.ones(data.shape, dtype=bool)
                mask[:, column : column + width] = np.arange(width) < size[:, None]
            column += width
        return data, mask

    def array(self) -> np.ndarray:
        """Every string, in order, as one contiguous uint8 array (a buffer for zstd and
        the CRC, without the copy into a ``bytes``).

        Consecutive rows whose varying parts have the same sizes are one dense
        matrix: each such run is copied straight into the result. At a fixed sample
        rate the only varying parts, a timestamp's varints, change width a few times a
        block, so most blocks need no byte mask (a mask costs as much as the copy).
        """
        varying = [size for _, size in self.parts if size is not None]
        if not varying:
            data, _ = self._gathered()
            return data.reshape(-1)
        sizes = np.column_stack(varying)
        starts = np.flatnonzero(np.any(sizes[1:] != sizes[:-1], axis=1)) + 1
        if len(starts) > self.n // _ROWS_PER_RUN:
            data, mask = self._gathered()
            return data[mask]
        lengths = self.lengths
        out = np.empty(int(lengths.sum()), dtype=np.uint8)
        bounds = [0, *starts.tolist(), self.n]
        offset = 0
        for a, b in itertools.pairwise(bounds):
            width = int(lengths[a])
            run = out[offset : offset + (b - a) * width].reshape(b - a, width)
            np.concatenate(
                [d[a:b] if size is None else d[a:b, : size[a]] for d, size in self.parts],
                axis=1, out=run,
            )
            offset += (b - a) * width
        return out

    def joined(self) -> bytes:
        """Every string, in order, as one byte string."""
        return self.array().tobytes()

    def strings(self) -> list[bytes]:
        """The N strings (for tests and small blocks)."""
        data, mask = self._gathered()
        if mask is None:
            return [row.tobytes() for row in data]
        return [row[m].tobytes() for row, m in zip(data, mask, strict=True)]


def concat(*parts: Rows) -> Rows:
    """Row ``k`` of the result is row ``k`` of each part, one after the other."""
    return Rows(parts[0].n, tuple(p for rows in parts for p in rows.parts))


def constant(n: int, raw: bytes) -> Rows:
    """The same ``raw`` bytes in each of ``n`` rows."""
    return Rows(n, ((np.broadcast_to(np.frombuffer(raw, dtype=np.uint8), (n, len(raw))), None),))


def little_endian(values: np.ndarray, dtype: str) -> Rows:
    """Each row's values (shape (N,) or (N, k)) as little-endian ``dtype``, e.g. ``"<f8"``."""
    values = np.asarray(values)
    column = np.ascontiguousarray(values.reshape(len(values), -1), dtype=dtype)
    return Rows(len(values), ((column.view(np.uint8).reshape(len(values), -1), None),))


def varint(values: np.ndarray) -> Rows:
    """Base-128 varints (protobuf's, least significant group first) of values ≥ 0."""
    v = np.asarray(values).astype(np.uint64)
    largest = int(v.max(initial=0))
    if largest < 0x80:  # one byte each, most lengths of small messages: no mask needed
        return Rows(len(v), ((v.astype(np.uint8)[:, None], None),))
    width = (largest.bit_length() + 6) // 7
    groups = v[:, None] >> (7 * np.arange(width)).astype(np.uint64)
    count = np.maximum(1, (groups != 0).sum(axis=1))
    data = (groups & np.uint64(0x7F)).astype(np.uint8)
    data |= np.where(np.arange(width) < (count - 1)[:, None], 0x80, 0).astype(np.uint8)
    return Rows(len(v), ((data, None if count.min() == width else count),))


@functools.lru_cache(maxsize=256)
def pb_tag(field: int, wire_type: int) -> bytes:
    """A protobuf field's tag: the varint of ``field << 3 | wire_type`` (one byte for
    fields 1-15, two for 16-2047)."""
    if field < 1:
        raise ValueError(f"protobuf field numbers start at 1, got {field}")
    return varint(np.array([field << 3 | wire_type])).joined()


def _omit(rows: Rows, present: np.ndarray) -> Rows:
    """``rows`` where ``present``, empty strings elsewhere."""
    return Rows(rows.n, tuple(
        (data, np.where(present, data.shape[1] if size is None else size, 0))
        for data, size in rows.parts
    ))


def pb_doubles(columns: np.ndarray) -> Rows:
    """Protobuf ``double`` fields 1, 2, …, k from the columns of ``columns`` (N, k).

    Every field is written, 0.0 included: proto3's serializer leaves a zero out, but
    parsers read an explicit zero as the same value, and fields of fixed size make
    every message of a channel the same length (no mask to gather them).
    """
    columns = np.ascontiguousarray(columns, dtype="<f8")
    n, k = columns.shape
    raw = columns.view(np.uint8).reshape(n, k, 8)
    data = np.empty((n, pb_doubles_size(k)), dtype=np.uint8)
    for start, fields, tags in _doubles_layout(k):
        m, width = tags.shape
        view = data[:, start:start + m * (width + 8)].reshape(n, m, width + 8)
        view[:, :, :width] = tags
        view[:, :, width:] = raw[:, fields]
    return Rows(n, ((data, None),))


@functools.lru_cache(maxsize=64)
def _doubles_layout(k: int) -> tuple[tuple[int, slice, np.ndarray], ...]:
    """Per run of fields whose tags have one width (one byte to field 15, then two):
    its first byte in a `pb_doubles` message, its columns and its tags (m, width)."""
    runs, start = [], 0
    for width, group in itertools.groupby(range(k), key=lambda i: len(pb_tag(i + 1, 1))):
        fields = list(group)
        tags = np.frombuffer(b"".join(pb_tag(i + 1, 1) for i in fields), dtype=np.uint8)
        runs.append((start, slice(fields[0], fields[-1] + 1), tags.reshape(len(fields), width)))
        start += len(fields) * (width + 8)
    return tuple(runs)


def pb_doubles_size(k: int) -> int:
    """Bytes of one `pb_doubles` message of ``k`` fields."""
    return sum(tags.shape[0] * (tags.shape[1] + 8) for _, _, tags in _doubles_layout(k))


def pb_doubles_values(rows: np.ndarray, k: int) -> np.ndarray:
    """The (N, k) doubles of N `pb_doubles` messages of ``k`` fields, one per row of
    ``rows`` (N, at least `pb_doubles_size` bytes)."""
    # Each value follows its tag: byte start + j (width + 8) + width of field j of a run.
    at = np.concatenate([start + np.arange(len(tags)) * (tags.shape[1] + 8) + tags.shape[1]
                         for start, _, tags in _doubles_layout(k)])
    return rows[:, (at[:, None] + np.arange(8)).ravel()].copy().view("<f8").reshape(len(rows), k)


def pb_varint(field: int, values: np.ndarray) -> Rows:
    """A protobuf varint field (``int32``/``int64``/``uint*`` ≥ 0), left out when 0."""
    values = np.asarray(values)
    rows = concat(constant(len(values), pb_tag(field, 0)), varint(values))
    return _omit(rows, values != 0)


def pb_message(field: int, inner: Rows) -> Rows:
    """A length-delimited field holding ``inner`` (a submessage, always present)."""
    return concat(constant(len(inner), pb_tag(field, 2)), varint(inner.lengths), inner)


def pb_packed_bools(field: int, values: np.ndarray) -> Rows:
    """A packed ``repeated bool`` field from (N, k) booleans; absent when k = 0."""
    values = np.asarray(values, dtype=bool)
    n, k = values.shape
    if k == 0:
        return Rows(n, ())
    head = pb_tag(field, 2) + varint(np.array([k])).joined()
    return concat(constant(n, head), Rows(n, ((values.view(np.uint8), None),)))


#: CDR encapsulation header of a ROS 2 message: little-endian plain CDR, no options.
CDR_HEADER = b"\x00\x01\x00\x00"


class Cdr:
    """The CDR payloads of N messages that share one layout, built field by field.

    ROS 2 serializes a message as the `CDR_HEADER`, then its fields in order, each
    primitive aligned to its own size counted from after that header; a string is a
    ``uint32`` length (terminating NUL included), its bytes and the NUL; a sequence is
    a ``uint32`` count, then its elements. When every string and every sequence
    length is the same in the N messages (frame names, joint names, a fixed number of
    flags), every field sits at the same offset in each, so a field of the block is
    one column and the offsets are known before any message is read.

    Parameters
    ----------
    n : int
        Messages in the block.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self._parts: list[Rows] = [constant(n, CDR_HEADER)]
        self._size = 0  # bytes after the header, what alignment counts from

    def _put(self, rows: Rows, width: int) -> None:
        self._parts.append(rows)
        self._size += width

    def _align(self, size: int) -> None:
        pad = -self._size % size
        if pad:
            self._put(constant(self.n, bytes(pad)), pad)

    def values(self, values: np.ndarray, dtype: str) -> int:
        """Each message's values (shape (N,) or (N, k)) as consecutive little-endian
        ``dtype`` primitives; returns their offset in the payload."""
        itemsize = np.dtype(dtype).itemsize
        self._align(itemsize)
        offset = len(CDR_HEADER) + self._size
        column = little_endian(values, dtype)
        self._put(column, column.parts[0][0].shape[1])
        return offset

    def raw(self, data: bytes, align: int) -> None:
        """The same ``data`` in every message, aligned to ``align`` bytes."""
        self._align(align)
        self._put(constant(self.n, data), len(data))

    def count(self, length: int) -> None:
        """A sequence's length (its elements follow)."""
        self.raw(struct.pack("<I", length), 4)

    def string(self, text: str) -> None:
        """The same string in every message."""
        raw = text.encode() + b"\x00"
        self.raw(struct.pack("<I", len(raw)) + raw, 4)

    def time(self, stamps: np.ndarray) -> None:
        """``builtin_interfaces/Time`` of each message from its time in ns."""
        sec, nanosec = np.divmod(np.asarray(stamps, dtype=np.int64), 1_000_000_000)
        self.values(sec, "<i4")
        self.values(nanosec, "<u4")

    def rows(self) -> Rows:
        """The N payloads."""
        return concat(*self._parts)


#: MCAP Message record: opcode, record length, then the fields before the payload.
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED = 2 + 4 + 8 + 8  # channel_id u16, sequence u32, log_time u64, publish_time u64
#: Where a Message record's payload starts: after the opcode, the length and those fields.
MESSAGE_PAYLOAD_AT = 1 + 8 + _MESSAGE_FIXED
#: A MessageIndex record's head: opcode, record length, channel id, bytes of its pairs.
MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")


def mcap_message_records(
    channel_ids: list[int], sequence: np.ndarray, log_time: np.ndarray, payloads: list[Rows]
) -> tuple[Rows, np.ndarray]:
    """MCAP Message records of N samples on several channels, sample after sample.

    Row ``k`` holds the records of sample ``k``: one per channel, in the order of
    ``channel_ids``, each with ``publish_time = log_time[k]``.

    Returns
    -------
    records : Rows
        One row per sample.
    lengths : ndarray, shape (N, channels)
        Length of each record, to place them in the chunk (message indexes).
    """
    n = len(log_time)
    stamps = little_endian(log_time, "<u8")
    seq = little_endian(sequence, "<u4")
    parts, lengths = [], []
    for channel, payload in zip(channel_ids, payloads, strict=True):
        size = payload.lengths
        parts += [
            constant(n, bytes([_MESSAGE_OPCODE])),
            little_endian(_MESSAGE_FIXED + size, "<u8"),
            constant(n, channel.to_bytes(2, "little")),
            seq,
            stamps,
            stamps,
            payload,
        ]
        lengths.append(MESSAGE_PAYLOAD_AT + size)
    return concat(*parts), np.column_stack(lengths)
