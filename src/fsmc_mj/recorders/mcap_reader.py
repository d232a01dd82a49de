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

from typing import IO

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex
from mcap.stream_reader import get_chunk_data_stream
from mcap.summary import Summary

from fsmc_mj.recorders.wire import MESSAGE_INDEX_HEAD, MESSAGE_PAYLOAD_AT

__all__ = ["channel_payloads"]

_RECORD_HEAD = 1 + 8  # every record starts with its opcode and its length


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
    """The uncompressed records of one chunk, CRC checked (by ``mcap``); None if the
    chunk cannot be read."""
    stream.seek(index.chunk_start_offset)
    data = ReadDataStream(stream)
    try:
        if data.read1() != Opcode.CHUNK:
            return None
        data.read8()  # the record's length
        records, size = get_chunk_data_stream(Chunk.read(data), validate_crc=True)
        return np.frombuffer(records.read(size), dtype=np.uint8)
    except (McapError, zstandard.ZstdError):
        return None


def _message_index(stream: IO[bytes], offset: int, channel: int) -> np.ndarray | None:
    """A MessageIndex record's (log_time, offset in the chunk) pairs, (N, 2) uint64."""
    stream.seek(offset)
    head = stream.read(MESSAGE_INDEX_HEAD.size)
    if len(head) < MESSAGE_INDEX_HEAD.size:
        return None
    opcode, _, record_channel, length = MESSAGE_INDEX_HEAD.unpack(head)
    if opcode != Opcode.MESSAGE_INDEX or record_channel != channel or length % 16:
        return None
    pairs = np.frombuffer(stream.read(length), dtype="<u8")
    return pairs.reshape(-1, 2) if len(pairs) * 8 == length else None


def _payloads(records: np.ndarray, starts: np.ndarray) -> np.ndarray | None:
    """The payloads of the Message records at ``starts``, if all have one length."""
    starts = starts.astype(np.int64)
    if len(starts) == 0 or starts.max() + MESSAGE_PAYLOAD_AT > len(records):
        return None
    heads = records[starts[:, None] + np.arange(_RECORD_HEAD)]
    if np.any(heads[:, 0] != Opcode.MESSAGE):
        return None
    # A Message record's length counts the fields after it, then the payload.
    lengths = heads[:, 1:].copy().view("<u8").ravel()
    fields = MESSAGE_PAYLOAD_AT - _RECORD_HEAD
    if np.any(lengths != lengths[0]) or lengths[0] < fields:
        return None
    width = int(lengths[0]) - fields
    if starts.max() + MESSAGE_PAYLOAD_AT + width > len(records):
        return None
    return records[starts[:, None] + MESSAGE_PAYLOAD_AT + np.arange(width)]
