"""The messages of an MCAP file as arrays, read through its chunk and message indexes.

``mcap``'s readers decode one record at a time in Python (about 5 µs a message: half
a second for a 10 s run at 1 kHz, before any payload is parsed). A log that
`BlockWriter` wrote has a summary with chunk indexes, and after each chunk a message
index per channel giving every message's offset; in such a file all the messages of
one channel have the same length. `channel_payloads` takes the payloads of a channel
as one (N, L) byte matrix from those offsets, a few NumPy operations per chunk, and
gives up (returns None) on any file it cannot read that way, so that the caller falls
back to ``mcap``'s readers.
"""

from __future__ import annotations

import struct
import zlib
from typing import IO

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.records import ChunkIndex
from mcap.summary import Summary

__all__ = ["channel_payloads"]

_U64 = struct.Struct("<Q")
# A Chunk record: opcode, length, then start and end time, uncompressed size and CRC.
_CHUNK_HEAD = struct.Struct("<BQQQQI")
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, bytes
# A Message record's payload follows opcode u8, length u64, channel u16, sequence u32,
# log_time u64 and publish_time u64.
_PAYLOAD_AT = 1 + 8 + 2 + 4 + 8 + 8


def channel_payloads(
    stream: IO[bytes], summary: Summary | None, topics: list[str]
) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Log times and payloads of every message of each of ``topics``.

    Parameters
    ----------
    stream : binary file
        The MCAP file, seekable.
    summary : mcap.records.Summary or None
        Its summary (``make_reader(stream).get_summary()``).
    topics : list of str
        Channels to read.

    Returns
    -------
    dict or None
        ``{topic: (log_time, payloads)}``: log times in ns (N,) uint64, in file order,
        and the payloads as an (N, L) uint8 matrix. None when the file is not one this
        reader handles: no summary or chunk indexes, a chunk without message indexes,
        a compression other than zstd or none, a bad chunk CRC, or a channel whose
        messages differ in length.
    """
    if summary is None or not summary.chunk_indexes:
        return None
    ids = {c.topic: c.id for c in summary.channels.values() if c.topic in topics}
    if set(ids) != set(topics):
        return None
    parts: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {i: [] for i in ids.values()}
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        records = _chunk_records(stream, index)
        if records is None:
            return None
        for channel in ids.values():
            offset = index.message_index_offsets.get(channel)
            if offset is None:
                continue  # no message of this channel in the chunk
            pairs = _message_index(stream, offset, channel)
            if pairs is None:
                return None
            payloads = _payloads(records, pairs[:, 1])
            if payloads is None:
                return None
            parts[channel].append((pairs[:, 0], payloads))
    out = {}
    for topic, channel in ids.items():
        blocks = parts[channel]
        if not blocks or len({p.shape[1] for _, p in blocks}) != 1:
            return None
        out[topic] = (np.concatenate([t for t, _ in blocks]),
                      np.concatenate([p for _, p in blocks]))
    return out


def _chunk_records(stream: IO[bytes], index: ChunkIndex) -> np.ndarray | None:
    """The uncompressed records of one chunk, CRC checked; None if unreadable here."""
    stream.seek(index.chunk_start_offset)
    raw = stream.read(index.chunk_length)
    if len(raw) < _CHUNK_HEAD.size or raw[0] != Opcode.CHUNK:
        return None
    _, _, _, _, size, crc = _CHUNK_HEAD.unpack_from(raw)
    at = _CHUNK_HEAD.size
    name_length = int.from_bytes(raw[at : at + 4], "little")
    compression = raw[at + 4 : at + 4 + name_length].decode()
    at += 4 + name_length
    (length,) = _U64.unpack_from(raw, at)
    data = raw[at + 8 : at + 8 + length]
    if compression == "zstd":
        data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression != "":
        return None
    if len(data) != size or (crc != 0 and zlib.crc32(data) != crc):
        return None
    return np.frombuffer(data, dtype=np.uint8)


def _message_index(stream: IO[bytes], offset: int, channel: int) -> np.ndarray | None:
    """A MessageIndex record's (log_time, offset in the chunk) pairs, (N, 2) uint64."""
    stream.seek(offset)
    head = stream.read(_MESSAGE_INDEX_HEAD.size)
    if len(head) < _MESSAGE_INDEX_HEAD.size:
        return None
    opcode, _, record_channel, length = _MESSAGE_INDEX_HEAD.unpack(head)
    if opcode != Opcode.MESSAGE_INDEX or record_channel != channel or length % 16:
        return None
    pairs = np.frombuffer(stream.read(length), dtype="<u8")
    return pairs.reshape(-1, 2) if len(pairs) * 8 == length else None


def _payloads(records: np.ndarray, starts: np.ndarray) -> np.ndarray | None:
    """The payloads of the Message records at ``starts``, if all have one length."""
    starts = starts.astype(np.int64)
    if len(starts) == 0 or starts.max() + _PAYLOAD_AT > len(records):
        return None
    heads = records[starts[:, None] + np.arange(9)]
    if np.any(heads[:, 0] != Opcode.MESSAGE):
        return None
    lengths = heads[:, 1:].copy().view("<u8").ravel()
    if np.any(lengths != lengths[0]) or lengths[0] < _PAYLOAD_AT - 9:
        return None
    width = int(lengths[0]) - (_PAYLOAD_AT - 9)
    if starts.max() + _PAYLOAD_AT + width > len(records):
        return None
    return records[starts[:, None] + _PAYLOAD_AT + np.arange(width)]
