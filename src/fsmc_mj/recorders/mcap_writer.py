"""An MCAP writer that takes a whole block of samples per call.

``mcap.Writer`` adds one message per call (about 8 µs each in Python, with its chunk
builder and indexes). `BlockWriter` writes the same file structure — header, schemas
and channels, attachments and metadata in the data section, zstd chunks each followed
by its message indexes, and a summary with schemas, channels, statistics and chunk,
attachment and metadata indexes — but a chunk's Message records and message indexes
come from arrays (`fsmc_mj.recorders.wire`). Every record but those two is built and
serialized by ``mcap.records``, and ``mcap``'s readers check the result (tests read
back every message, with CRCs validated).
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import IO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

from fsmc_mj.recorders.wire import MESSAGE_INDEX_HEAD, Rows, mcap_message_records

__all__ = ["BlockWriter"]



class BlockWriter:
    """Writes one MCAP file to ``stream``, a chunk per `add_block` call.

    Parameters
    ----------
    stream : binary file
        Written sequentially; `add_block` leaves every chunk complete in it, so a
        reader of a cut file finds every chunk before the cut.
    profile, library : str
        The Header record's fields.
    level : int, default 1
        zstd compression level of the chunks.
    """

    def __init__(self, stream: IO[bytes], *, profile: str, library: str, level: int = 1) -> None:
        self._stream = stream
        self._offset = 0
        self._compressor = zstandard.ZstdCompressor(level=level)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._stats = Statistics(
            attachment_count=0,
            channel_count=0,
            channel_message_counts=defaultdict(int),
            chunk_count=0,
            message_count=0,
            metadata_count=0,
            message_start_time=0,
            message_end_time=0,
            schema_count=0,
        )
        self._emit(MCAP0_MAGIC)
        self._write_record(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Write a Schema record; returns its id (1, 2, …)."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._stats.schema_count += 1
        self._write_record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """Write a Channel record; returns its id (1, 2, …)."""
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels.append(channel)
        self._stats.channel_count += 1
        self._write_record(channel)
        return channel.id

    def add_attachment(self, name: str, media_type: str, data: bytes) -> None:
        """Write an Attachment record with create and log time 0 (reruns stay identical)."""
        record = Attachment(create_time=0, log_time=0, name=name, media_type=media_type,
                            data=data)
        offset, length = self._write_record(record)
        self._attachment_indexes.append(
            AttachmentIndex(offset=offset, length=length, create_time=0, log_time=0,
                            data_size=len(data), name=name, media_type=media_type)
        )
        self._stats.attachment_count += 1

    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        """Write a Metadata record."""
        offset, length = self._write_record(Metadata(name=name, metadata=dict(metadata)))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._stats.metadata_count += 1

    def add_block(
        self, channel_ids: list[int], log_time: np.ndarray, sequence: np.ndarray,
        payloads: list[Rows]
    ) -> None:
        """Write one chunk holding N samples, each a message on every channel.

        Parameters
        ----------
        channel_ids : list of int
            Channels of each sample's messages, in the order they are written.
        log_time : ndarray of int, shape (N,)
            Log (and publish) time of each sample, ns; non-decreasing.
        sequence : ndarray of int, shape (N,)
            Message sequence number of each sample.
        payloads : list of Rows
            One per channel, N rows each.
        """
        n = len(log_time)
        if n == 0:
            return
        log_time = np.asarray(log_time, dtype=np.uint64)
        records, lengths = mcap_message_records(channel_ids, sequence, log_time, payloads)
        uncompressed = records.array()
        # Offset of each record in the chunk: records run sample by sample.
        ends = np.cumsum(lengths.ravel()).reshape(lengths.shape)
        starts = ends - lengths
        start_time, end_time = int(log_time[0]), int(log_time[-1])
        compressed = self._compressor.compress(uncompressed)
        chunk_start, chunk_length = self._write_record(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=start_time,
                message_end_time=end_time,
                uncompressed_crc=zlib.crc32(uncompressed),
                uncompressed_size=len(uncompressed),
            )
        )
        index_start = self._offset
        index_offsets: dict[int, int] = {}
        for column, channel in enumerate(channel_ids):
            # MessageIndex: (log_time, offset in the chunk) pairs, as little-endian u64.
            pairs = np.column_stack((log_time, starts[:, column])).astype("<u8").tobytes()
            index_offsets[channel] = self._offset
            head = MESSAGE_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(pairs), channel,
                                            len(pairs))
            self._emit(head + pairs)
            self._stats.channel_message_counts[channel] += n
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start_time,
                message_end_time=end_time,
                chunk_start_offset=chunk_start,
                chunk_length=chunk_length,
                message_index_offsets=index_offsets,
                message_index_length=self._offset - index_start,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(uncompressed),
            )
        )
        stats = self._stats
        if stats.message_count == 0:
            stats.message_start_time = start_time
        stats.message_start_time = min(stats.message_start_time, start_time)
        stats.message_end_time = max(stats.message_end_time, end_time)
        stats.message_count += n * len(channel_ids)
        stats.chunk_count += 1

    def finish(self) -> None:
        """Write the data end, the summary, the footer and the closing magic."""
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._offset
        builder = RecordBuilder()
        groups: list[tuple[Opcode, list[McapRecord]]] = [
            (Opcode.SCHEMA, list(self._schemas)),
            (Opcode.CHANNEL, list(self._channels)),
            (Opcode.STATISTICS, [self._stats]),
            (Opcode.CHUNK_INDEX, list(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, list(self._attachment_indexes)),
            (Opcode.METADATA_INDEX, list(self._metadata_indexes)),
        ]
        offsets = []
        for opcode, records in groups:
            group_start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        # The footer's CRC covers the summary and the footer's fields before the CRC.
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                  summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._emit(summary)
        self._write_record(Footer(summary_start=summary_start,
                                  summary_offset_start=summary_offset_start, summary_crc=crc))
        self._emit(MCAP0_MAGIC)

    def _write_record(self, record: McapRecord) -> tuple[int, int]:
        """Serialize ``record`` with ``mcap.records``; returns its (offset, length)."""
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        offset = self._offset
        self._emit(data)
        return offset, len(data)

    def _emit(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)
