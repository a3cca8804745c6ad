# Copyright 2026 flapper_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
An MCAP writer with ``mcap.writer.Writer``'s output and API, several times faster per message.

``Writer.add_message`` builds a ``Message`` record object and writes it field by field
through ``RecordBuilder`` (a ``struct.pack`` and a write per field, and a seek back for the
length), and each chunk's message index again field by field: about 15 us a message, most of
what the recorder spent.  :class:`ChunkWriter` packs a message's header in one
``struct.pack`` into the open chunk (a ``bytearray``) and keeps its index entries as a flat
list of integers, packed in one call when the chunk ends; the chunk and its indexes go out
in one write.  Everything else (header, metadata, schemas, channels, statistics, indexes,
summary offsets, footer) is written with mcap's own record classes, in the order and with
the options of ``Writer``'s defaults (chunked, every index, schemas and channels repeated in
the summary, chunk CRCs, no data-section CRC), so the files are the same.

:meth:`ChunkWriter.open_records` returns what the open chunk holds, which is in memory only:
after a failed write the bag writes as much of it as fits into the repaired file.
"""

from __future__ import annotations

from collections import OrderedDict
import io
import struct
from typing import Any, IO, Sequence
import zlib

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, Message, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.writer import CompressionType, MCAP0_MAGIC

# A Message record's opcode, length, channel id, sequence, log time and publish time.
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
# A Chunk record's opcode, length, start and end time, uncompressed size and CRC.
_CHUNK = struct.Struct('<BQQQQI')


class ChunkWriter:
    """
    Write an MCAP file to a binary stream, as ``mcap.writer.Writer(stream)`` would.

    :param stream: written with whole records per ``write`` call; ``tell`` gives its size.
    :param chunk_size: a chunk is written once its records exceed this many bytes.
    :param compression: chunk compression.
    """

    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1024 * 1024,
                 compression: CompressionType = CompressionType.ZSTD) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        if compression == CompressionType.ZSTD:
            import zstandard
            self._compress: Any = zstandard.compress
            self._compression = 'zstd'
        elif compression == CompressionType.LZ4:
            import lz4.frame
            self._compress = lz4.frame.compress
            self._compression = 'lz4'
        else:
            self._compress = None
            self._compression = ''
        self._schemas: OrderedDict[int, Schema] = OrderedDict()
        self._channels: OrderedDict[int, Channel] = OrderedDict()
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._metadata_count = 0
        self._start_time = 0
        self._end_time = 0
        # The open chunk: its records, and per channel its index as [time, offset, ...].
        self._chunk = bytearray()
        self._index: dict[int, list[int]] = {}
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0

    def start(self, profile: str = '', library: str = '') -> None:
        builder = RecordBuilder()
        Header(profile=profile, library=library).write(builder)
        self._stream.write(MCAP0_MAGIC + builder.end())

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (outside the open chunk, which stays in memory)."""
        builder = RecordBuilder()
        Metadata(name=name, metadata=data).write(builder)
        record = builder.end()
        offset = self._stream.tell()
        self._stream.write(record)
        self._metadata_count += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record),
                                                    name=name))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._add_record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self._channels[channel.id] = channel
        self._add_record(channel)
        return channel.id

    def _add_record(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._chunk += builder.end()
        if len(self._chunk) > self._chunk_size:
            self._finish_chunk()

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """Add a message to the open chunk; write the chunk out once it is full."""
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index += (log_time, len(chunk))
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id,
                               sequence, log_time, publish_time)
        chunk += data
        if self._chunk_messages:
            if log_time < self._chunk_start:
                self._chunk_start = log_time
            elif log_time > self._chunk_end:
                self._chunk_end = log_time
        else:
            self._chunk_start = self._chunk_end = log_time
        self._chunk_messages += 1
        self._channel_counts[channel_id] = self._channel_counts.get(channel_id, 0) + 1
        if len(chunk) > self._chunk_size:
            self._finish_chunk()

    def add_messages(self, channel_id: int,
                     messages: Sequence[tuple[bytes, int, int]]) -> tuple[int, int, int]:
        """
        Add ``(data, log_time, publish_time)`` messages of one channel, as add_message would.

        The recorder writes each topic's batch here: one call instead of one per message,
        the chunk's bookkeeping (start and end time, counts) once per batch (or per chunk it
        fills), the rest in local names.

        :return: the bytes of data added, the earliest and the latest log time.
        """
        if not messages:
            return 0, 0, 0
        pack = _MESSAGE.pack
        opcode = int(Opcode.MESSAGE)
        limit = self._chunk_size
        chunk = self._chunk
        index = self._index.setdefault(channel_id, [])
        total = 0
        earliest = latest = messages[0][1]
        low = high = earliest
        count = 0
        for data, log_time, publish_time in messages:
            size = len(data)
            index.append(log_time)
            index.append(len(chunk))
            chunk += pack(opcode, _MESSAGE_FIELDS + size, channel_id, 0, log_time,
                          publish_time)
            chunk += data
            total += size
            if log_time < low:
                low = log_time
            if log_time > high:
                high = log_time
            count += 1
            if len(chunk) > limit:
                self._count_messages(channel_id, count, low, high)
                earliest, latest = min(earliest, low), max(latest, high)
                self._finish_chunk()
                chunk = self._chunk
                index = self._index.setdefault(channel_id, [])
                count = 0
                # Beyond any time: the next message sets both.
                low, high = 1 << 64, -1
        if count:
            self._count_messages(channel_id, count, low, high)
            earliest, latest = min(earliest, low), max(latest, high)
        else:
            # The last message filled a chunk: no index for the channel in the next (yet).
            del self._index[channel_id]
        return total, earliest, latest

    def _count_messages(self, channel_id: int, count: int, low: int, high: int) -> None:
        """Count ``count`` messages added to the open chunk with log times in [low, high]."""
        if self._chunk_messages:
            self._chunk_start = min(self._chunk_start, low)
            self._chunk_end = max(self._chunk_end, high)
        else:
            self._chunk_start, self._chunk_end = low, high
        self._chunk_messages += count
        self._channel_counts[channel_id] = self._channel_counts.get(channel_id, 0) + count

    def flush(self) -> None:
        """Write the open chunk out (if it holds a message); nothing else is buffered."""
        self._finish_chunk()

    def open_records(self) -> list[Schema | Channel | Message]:
        """Return the records of the open chunk, which are not in the file yet."""
        records: list[Schema | Channel | Message] = []
        data = bytes(self._chunk)
        stream = ReadDataStream(io.BytesIO(data))
        while stream.count < len(data):
            opcode, length = stream.read1(), stream.read8()
            end = stream.count + length
            if opcode == Opcode.SCHEMA:
                records.append(Schema.read(stream))
            elif opcode == Opcode.CHANNEL:
                records.append(Channel.read(stream))
            elif opcode == Opcode.MESSAGE:
                records.append(Message.read(stream, length))
            stream.read(end - stream.count)
        return records

    def _finish_chunk(self) -> None:
        if not self._chunk_messages:
            return
        data = bytes(self._chunk)
        payload = self._compress(data) if self._compress is not None else data
        compression = self._compression.encode()
        offset = self._stream.tell()
        head = _CHUNK.pack(Opcode.CHUNK, 8 * 3 + 4 + 4 + len(compression) + 8 + len(payload),
                           self._chunk_start, self._chunk_end, len(data),
                           zlib.crc32(data))
        parts = [head, struct.pack('<I', len(compression)), compression,
                 struct.pack('<Q', len(payload)), payload]
        chunk_length = sum(len(p) for p in parts)
        index_start = offset + chunk_length
        offsets: dict[int, int] = {}
        position = index_start
        for channel_id, entries in self._index.items():
            offsets[channel_id] = position
            record = struct.pack(f'<BQHI{len(entries)}Q', Opcode.MESSAGE_INDEX,
                                 6 + 8 * len(entries), channel_id, 8 * len(entries), *entries)
            parts.append(record)
            position += len(record)
        # One write: a failure leaves the chunk whole in memory, and the file as it was.
        self._stream.write(b''.join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=offset, chunk_length=chunk_length,
            message_index_offsets=offsets, message_index_length=position - index_start,
            compression=self._compression, compressed_size=len(payload),
            uncompressed_size=len(data)))
        if self._message_count:
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
        else:
            self._start_time, self._end_time = self._chunk_start, self._chunk_end
        self._message_count += self._chunk_messages
        self._chunk = bytearray()
        self._index = {}
        self._chunk_messages = 0

    def finish(self) -> None:
        """Write the open chunk, the data end, the summary and the footer."""
        self._finish_chunk()
        builder = RecordBuilder()
        DataEnd(0).write(builder)
        self._stream.write(builder.end())
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[Any]) -> None:
            start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=summary.count - start))

        # As Writer.finish: schemas, channels, statistics, chunk, attachment and metadata
        # indexes, then the summary offsets.
        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0,
            metadata_count=self._metadata_count, chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_time, message_end_time=self._end_time,
            channel_message_counts=dict(self._channel_counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     offset_start), zlib.crc32(data))
        builder = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=offset_start,
               summary_crc=crc).write(builder)
        self._stream.write(data)
        self._stream.write(builder.end() + MCAP0_MAGIC)
