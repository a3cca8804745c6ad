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
Read what an ``.mcap`` file holds without changing it: from its summary, or record by record.

:func:`scan_file` describes a file.  A file whose writer died has no usable summary: its
data section is read record by record (:func:`scan_records`), every complete record kept,
a chunk torn by the crash rebuilt from the records wholly inside it, a stretch that does
not parse skipped to the next chunk whose CRC checks; :class:`DataSection` is what that
finds, all that :mod:`flapper_ros.bag.repair` needs to finish the file.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import io
from pathlib import Path
import struct
from typing import IO, Iterator
import zlib

from flapper_ros.bag.format import BagError, NEVER
from flapper_ros.bag.integrity import open_regular
from flapper_ros.bag.summary import McapScan, read_summary
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Header,
                          Message, MessageIndex, Metadata, Schema, Statistics)
from mcap.stream_reader import get_chunk_data_stream, StreamReader
from mcap.writer import MCAP0_MAGIC


_DATA_OPCODES = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK,
                           Opcode.MESSAGE_INDEX, Opcode.ATTACHMENT, Opcode.METADATA,
                           Opcode.DATA_END})
_RECORD_HEAD = struct.Struct('<BQ')


def scan_file(path: Path, *, verify: bool = False) -> McapScan:
    """
    Describe an ``.mcap`` file without changing it.

    Its summary is used only if its CRC and offsets check out; else its records are read.

    :param verify: also read every record of a file with a good summary, to check its
        message indexes against its chunks (a file whose indexes are damaged is then not
        ``complete``: a repair rebuilds them).
    :raises BagError: if the file cannot be read, is not a regular file or does not start
        like an MCAP file.
    """
    path = Path(path)
    try:
        with open_regular(path) as handle:
            scan, damage = read_summary(path, handle)
            if scan is None or verify:
                records = scan_records(path, handle, scan)
                if scan is None:
                    scan = records.to_scan()
                    scan.damage = damage or records.summary_lost()
                elif records.damaged_records:
                    scan.complete = False
                    scan.damage = (f'{records.damaged_records} chunk(s) have a damaged record '
                                   'length or message index (their data is intact)')
                    scan.bad_indexes = records.damaged_records
    except NoHeader:
        # The writer died before its header reached the disk: an empty, unfinished file.
        return McapScan(path=path, complete=False)
    except OSError as err:
        raise BagError(f'cannot read {path}: {err.strerror or err}') from err
    return scan


class NoHeader(BagError):
    """The file ends before its Header record does."""


@dataclass
class DataRecord:
    """A complete record of the data section, reduced to what the summary needs."""

    offset: int
    end: int
    schemas: list[Schema] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)
    start_time: int = NEVER
    end_time: int = 0
    chunk: ChunkIndex | None = None
    metadata: Metadata | None = None
    attachment: AttachmentIndex | None = None
    # A chunk's MessageIndex records, if those on disk are missing or torn.
    missing_indexes: list[MessageIndex] = field(default_factory=list)
    # The bytes of a torn chunk rebuilt from its complete records, to write at ``offset``.
    rewrite: bytes | None = None
    # A chunk's message indexes as its records give them, and as the file holds them.
    true_indexes: dict[int, MessageIndex] = field(default_factory=dict)
    disk_indexes: dict[int, list] = field(default_factory=dict)
    # Bytes after the chunk that should have been its message indexes but did not parse.
    damaged_indexes: bool = False
    # Message indexes rebuilt from the chunk, to write in place of the damaged ones.
    index_rewrite: bytes | None = None
    # A chunk with a bad CRC whose records do not parse: kept as it is, indexes and all.
    unreadable: bool = False


@dataclass
class DataSection:
    """The complete data-section records of a file that has no usable summary."""

    path: Path
    header: Header
    header_end: int
    parts: list[DataRecord]
    # The data section ended with a DataEnd record: the writer finished it.
    data_end_seen: bool = False
    # Chunks whose message indexes were damaged and are rewritten in place.
    index_repairs: int = 0
    # (offset, end) of stretches that did not parse and were skipped to the next chunk.
    skipped: list[tuple[int, int]] = field(default_factory=list)
    # The schemas and channels of a good summary (trusted over those a damaged chunk holds).
    known_schemas: dict[int, Schema] = field(default_factory=dict)
    known_channels: dict[int, Channel] = field(default_factory=dict)

    @property
    def damaged_records(self) -> int:
        """Count the records to write anew: damaged message indexes, chunk lengths."""
        return self.index_repairs + sum(1 for p in self.parts if p.rewrite is not None)

    def summary_lost(self) -> str:
        """Say which stretches of the data did not parse ('' if none)."""
        skipped = ''.join(f'; bytes {a} to {b} do not parse and were skipped'
                          for a, b in self.skipped)
        return skipped.lstrip('; ')

    @property
    def data_end(self) -> int:
        return self.parts[-1].end if self.parts else self.header_end

    def drop_last_chunk(self, handle: IO[bytes]) -> list[Schema | Channel | Message] | None:
        """
        Forget the newest chunk and everything after it; return the chunk's records.

        :return: its schemas, channels and messages in order (read from ``handle``); None if
            there is no chunk.
        """
        chunks = [i for i, part in enumerate(self.parts) if part.chunk is not None]
        if not chunks:
            return None
        part = self.parts[chunks[-1]]
        del self.parts[chunks[-1]:]
        raw = part.rewrite
        if raw is None:
            assert part.chunk is not None
            handle.seek(part.offset)
            raw = handle.read(part.chunk.chunk_length)
        try:
            chunk = next(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True,
                                      record_size_limit=None).records)
            assert isinstance(chunk, Chunk)
            return [r for _, r in chunk_records(chunk, validate_crc=False)
                    if isinstance(r, (Schema, Channel, Message))]
        except Exception:
            return []

    def schemas(self) -> dict[int, Schema]:
        found = {s.id: s for part in self.parts for s in part.schemas}
        return {**found, **self.known_schemas}

    def channels(self) -> dict[int, Channel]:
        found = {c.id: c for part in self.parts for c in part.channels}
        return {**found, **self.known_channels}

    def statistics(self, extra_metadata: int = 0) -> Statistics:
        counts: Counter[int] = Counter()
        for part in self.parts:
            counts.update(part.counts)
        timed = [p for p in self.parts if p.counts]
        return Statistics(
            message_count=sum(counts.values()),
            schema_count=len(self.schemas()),
            channel_count=len(self.channels()),
            attachment_count=sum(1 for p in self.parts if p.attachment),
            metadata_count=sum(1 for p in self.parts if p.metadata) + extra_metadata,
            chunk_count=sum(1 for p in self.parts if p.chunk),
            message_start_time=min((p.start_time for p in timed), default=0),
            message_end_time=max((p.end_time for p in timed), default=0),
            channel_message_counts=dict(sorted(counts.items())))

    def to_scan(self) -> McapScan:
        return McapScan(path=self.path, complete=False, profile=self.header.profile,
                        library=self.header.library, schemas=self.schemas(),
                        channels=self.channels(), statistics=self.statistics(),
                        metadata=[p.metadata for p in self.parts if p.metadata])


class _Skipped:
    """A stretch of the data section that does not parse, between two records that do."""


def _read_records(handle: IO[bytes]) -> Iterator[tuple[int, int, object]]:
    """
    Yield (offset, end, record) for each complete, valid record after the magic.

    A record that does not parse where more data follows (a flipped bit in a length) is
    skipped: after a chunk, over the room its message indexes take; elsewhere, to the next
    chunk whose CRC checks.  Each skipped stretch is yielded as ``(offset, end, _Skipped())``.
    """
    size = handle.seek(0, io.SEEK_END)
    offset = len(MCAP0_MAGIC)
    indexes_end = 0  # where the message indexes of the last chunk must end
    while offset + _RECORD_HEAD.size <= size:
        record = _record_at(handle, offset, size)
        if record is None:
            resume = _resume(handle, offset, indexes_end, size)
            if resume is None:
                return
            yield offset, resume, _Skipped()
            offset = resume
            continue
        end, item = record
        yield offset, end, item
        if isinstance(item, tuple) and item[1] is not None:
            counts = Counter(r.channel_id for _, r in item[1] if isinstance(r, Message))
            indexes_end = end + sum(15 + 16 * n for n in counts.values())
        if isinstance(item, DataEnd):
            return
        offset = end


def _record_at(handle: IO[bytes], offset: int, size: int) -> tuple[int, object] | None:
    """Return ``(end, record)`` for the record at ``offset``; None if none parses there."""
    handle.seek(offset)
    head = handle.read(_RECORD_HEAD.size)
    opcode, length = _RECORD_HEAD.unpack(head)
    end = offset + _RECORD_HEAD.size + length
    if offset > len(MCAP0_MAGIC) and opcode not in _DATA_OPCODES:
        return None
    if opcode == Opcode.CHUNK:
        # A chunk also says how long it is inside (its records' length): if that differs
        # from its record's length, a flipped bit changed one; the inner one is kept if the
        # chunk's CRC then checks out, and the record's length written anew.
        fixed = _chunk_by_extent(handle, offset, size)
        if fixed is not None and fixed[0] != end:
            return fixed
        handle.seek(offset + _RECORD_HEAD.size)
    if end > size:
        if opcode == Opcode.CHUNK:
            # The writer died inside this chunk: keep the complete records it holds.
            salvaged = _salvage_chunk(head + handle.read(size - offset - len(head)))
            if salvaged is not None:
                return offset + len(salvaged[2]), salvaged
        return None
    raw = head + handle.read(length)
    try:
        record: object = next(StreamReader(io.BytesIO(raw), skip_magic=True,
                                           emit_chunks=True,
                                           record_size_limit=None).records, None)
        if isinstance(record, Chunk):
            chunk = record
            try:
                record = (chunk, chunk_records(chunk))
            except Exception:
                # A bad CRC: the chunk is kept as it is (a reader then reports it), with the
                # records that still parse, or none: they are not lost by cutting it out.
                try:
                    record = (chunk, chunk_records(chunk, validate_crc=False))
                except Exception:
                    record = (chunk, None)
    except Exception:
        return None
    return None if record is None else (end, record)


def _chunk_by_extent(handle: IO[bytes], offset: int,
                     size: int) -> tuple[int, tuple[Chunk, list, bytes]] | None:
    """
    Read the chunk at ``offset`` by the length of its records rather than its record's.

    :return: ``(end, (chunk, records, its bytes with the record length set right))`` if that
        extent lies in the file and the chunk's CRC (which must be set) checks out; else None.
    """
    fixed = _RECORD_HEAD.size + 28
    handle.seek(offset)
    head = handle.read(fixed + 4)
    if len(head) < fixed + 4:
        return None
    name_length, = struct.unpack_from('<I', head, fixed)
    if name_length > 64:
        return None
    handle.seek(offset + fixed + 4 + name_length)
    tail = handle.read(8)
    if len(tail) < 8:
        return None
    total = fixed + 4 + name_length + 8 + struct.unpack('<Q', tail)[0]
    if total > size - offset:
        return None
    handle.seek(offset)
    raw = bytearray(handle.read(total))
    raw[1:9] = struct.pack('<Q', total - _RECORD_HEAD.size)
    try:
        chunk = next(StreamReader(io.BytesIO(bytes(raw)), skip_magic=True, emit_chunks=True,
                                  record_size_limit=None).records)
        if not isinstance(chunk, Chunk) or not chunk.uncompressed_crc:
            return None
        return offset + total, (chunk, chunk_records(chunk), bytes(raw))
    except Exception:
        return None


# How far (bytes) and how many candidates past a record that does not parse the next good
# chunk is looked for: bounds the time a badly damaged file takes.
_RESYNC_BYTES = 64 << 20
_RESYNC_TRIES = 20000


def _resume(handle: IO[bytes], offset: int, indexes_end: int, size: int) -> int | None:
    """Return where parsing can go on after a record at ``offset`` that does not parse."""
    if offset < indexes_end <= size - _RECORD_HEAD.size and _record_at(
            handle, indexes_end, size) is not None:
        return indexes_end  # the damage is in the last chunk's message indexes
    tries = 0
    at = offset + 1
    limit = min(size, offset + _RESYNC_BYTES)
    while at < limit and tries < _RESYNC_TRIES:
        handle.seek(at)
        block = handle.read(min(1 << 20, limit - at))
        found = block.find(bytes([Opcode.CHUNK]))
        while found >= 0 and tries < _RESYNC_TRIES:
            candidate = at + found
            tries += 1
            handle.seek(candidate + 1)
            length, = struct.unpack('<Q', handle.read(8).ljust(8, b'\xff'))
            if 40 <= length <= size - candidate - _RECORD_HEAD.size:
                record = _record_at(handle, candidate, size)
                if record is not None and isinstance(record[1], tuple) and len(
                        record[1]) == 2 and record[1][0].uncompressed_crc and _crc_ok(
                        record[1][0]):
                    return candidate
            found = block.find(bytes([Opcode.CHUNK]), found + 1)
        at += len(block) or 1
    return None


def _crc_ok(chunk: Chunk) -> bool:
    try:
        get_chunk_data_stream(chunk, validate_crc=True)
    except Exception:
        return False
    return True


def scan_records(path: Path, handle: IO[bytes], known: McapScan | None = None) -> DataSection:
    """
    Read the complete records of the data section.

    :param known: what a good summary says: its schemas and channels are kept, as those of
        a damaged chunk (whose records no longer parse) may be lost with it.
    """
    handle.seek(0)
    if handle.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
        if handle.seek(0, io.SEEK_END) < len(MCAP0_MAGIC):
            raise NoHeader()
        raise BagError(f'{path} is not an MCAP file (it does not start with the MCAP magic)')
    records = _read_records(handle)
    first = next(records, None)
    if first is None:
        raise NoHeader()
    if not isinstance(first[2], Header):
        # More follows that parses: not a writer that died in its header, but a damaged one.
        raise BagError(f'{path}: its MCAP header is damaged; it cannot be repaired')
    result = DataSection(path=path, header=first[2], header_end=first[1], parts=[])
    if known is not None:
        result.known_schemas, result.known_channels = dict(known.schemas), dict(known.channels)
    for offset, end, record in records:
        if isinstance(record, DataEnd):
            result.data_end_seen = True
            break
        last = result.parts[-1] if result.parts else None
        if isinstance(record, _Skipped):
            if last is not None and last.chunk is not None and last.end == offset:
                # Where its message indexes should be: they are rebuilt from the chunk.
                last.damaged_indexes = True
                last.end = end
            else:
                result.skipped.append((offset, end))
            continue
        if isinstance(record, MessageIndex):
            if last is None or last.chunk is None or last.end != offset:
                continue
            last.disk_indexes[record.channel_id] = list(record.records)
            last.chunk.message_index_offsets[record.channel_id] = offset
            last.chunk.message_index_length += end - offset
            last.end = end
            continue
        part = DataRecord(offset=offset, end=end)
        indexes: dict[int, MessageIndex] = {}
        if isinstance(record, tuple):
            chunk, contents = record[:2]
            if len(record) == 3:
                # A torn chunk rebuilt from its complete records: written anew in its place.
                part.rewrite = record[2]
            part.chunk = ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time, chunk_start_offset=offset,
                chunk_length=end - offset, message_index_offsets={}, message_index_length=0,
                compression=chunk.compression, compressed_size=len(chunk.data),
                uncompressed_size=chunk.uncompressed_size)
            if contents is None:
                # Its records do not parse (and its CRC fails): its indexes on disk stand.
                part.unreadable = True
                contents = []
            for position, item in contents:
                if isinstance(item, Message):
                    indexes.setdefault(item.channel_id, MessageIndex(item.channel_id, []))
                    indexes[item.channel_id].records.append((item.log_time, position))
            contents = [item for _, item in contents]
            part.true_indexes = indexes
        else:
            contents = [record]
        for item in contents:
            if isinstance(item, Schema):
                part.schemas.append(item)
            elif isinstance(item, Channel):
                part.channels.append(item)
            elif isinstance(item, Message):
                part.counts[item.channel_id] += 1
                part.start_time = min(part.start_time, item.log_time)
                part.end_time = max(part.end_time, item.log_time)
            elif isinstance(item, Metadata):
                part.metadata = item
            elif isinstance(item, Attachment):
                part.attachment = AttachmentIndex(
                    offset=offset, length=end - offset, log_time=item.log_time,
                    create_time=item.create_time, data_size=len(item.data), name=item.name,
                    media_type=item.media_type)
        result.parts.append(part)
    defined = set(result.channels())
    for number, part in enumerate(result.parts):
        for channel in [c for c in part.counts if c not in defined]:
            # A message of no channel: a flipped bit in a chunk whose CRC then fails (kept for
            # the readers to report).  Neither indexed nor counted: no reader could place it.
            del part.counts[channel]
            part.true_indexes.pop(channel, None)
        if part.chunk is not None:
            _check_indexes(result, part, last=number == len(result.parts) - 1)
    return result


def _check_indexes(result: DataSection, part: DataRecord, *, last: bool) -> None:
    """Compare a chunk's message indexes on disk with its records; plan their rebuilding."""
    assert part.chunk is not None
    chunk_end = part.offset + part.chunk.chunk_length
    if part.unreadable:
        # Nothing to check them against: what they say is counted, and they stay.
        for channel, entries in part.disk_indexes.items():
            part.counts[channel] += len(entries)
            times = [t for t, _ in entries]
            if times:
                part.start_time = min(part.start_time, *times)
                part.end_time = max(part.end_time, *times)
        return
    true = {c: sorted(i.records) for c, i in part.true_indexes.items()}
    if not part.damaged_indexes and true == {c: sorted(r) for c, r in
                                             part.disk_indexes.items()}:
        return
    room = part.end - chunk_end
    rebuilt = RecordBuilder()
    offsets = {}
    # In the order the chunk first holds each channel, as mcap's writers write them.
    for channel in part.true_indexes:
        offsets[channel] = chunk_end + rebuilt.count
        part.true_indexes[channel].write(rebuilt)
    data = rebuilt.end()
    if room and room == len(data):
        # The writer wrote exactly these, and some bits of them changed: write them anew in
        # their place, so the file reads as it was written.
        part.index_rewrite = data
        part.chunk.message_index_offsets = offsets
        part.chunk.message_index_length = len(data)
        result.index_repairs += 1
    elif room == 0 or last:
        # Missing (another writer writes none, or ours died before them): in the tail.
        part.missing_indexes = list(part.true_indexes.values())
        if last:
            part.end = chunk_end
    else:
        part.missing_indexes = list(part.true_indexes.values())
        result.index_repairs += 1


def _salvage_chunk(raw: bytes) -> tuple[Chunk, list[tuple[int, object]], bytes] | None:
    """
    Rebuild a torn chunk from its complete records: ``(chunk, records, its bytes)``.

    An uncompressed chunk keeps every record that is wholly on disk; a compressed one the
    records in the prefix its decompressor can decode (zstd and lz4 both stream).  None if
    no message survives.
    """
    head = _RECORD_HEAD.size + 28
    if len(raw) < head + 4:
        return None
    start_time, end_time, uncompressed_size, crc = struct.unpack_from('<QQQI', raw,
                                                                      _RECORD_HEAD.size)
    name_length, = struct.unpack_from('<I', raw, _RECORD_HEAD.size + 28)
    at = head + 4 + name_length
    compression = raw[head + 4:at].decode(errors='replace')
    data = raw[at + 8:]
    try:
        if compression == 'zstd':
            import zstandard

            data = zstandard.ZstdDecompressor().decompressobj().decompress(data)
        elif compression == 'lz4':
            import lz4.frame

            data = lz4.frame.LZ4FrameDecompressor().decompress(data)
        elif compression:
            return None
    except Exception:
        return None
    records: list[tuple[int, object]] = []
    stream = ReadDataStream(io.BytesIO(data))
    end = 0
    while end + _RECORD_HEAD.size <= len(data):
        opcode, size = _RECORD_HEAD.unpack_from(data, end)
        if end + _RECORD_HEAD.size + size > len(data):
            break
        stream = ReadDataStream(io.BytesIO(data[end + _RECORD_HEAD.size:
                                                end + _RECORD_HEAD.size + size]))
        try:
            record = _read_record(opcode, stream, size)
        except Exception:
            break
        if record is not None:
            records.append((end, record))
        end += _RECORD_HEAD.size + size
    times = [r.log_time for _, r in records if isinstance(r, Message)]
    if not times:
        return None
    kept = data[:end]
    chunk = Chunk(compression='', data=kept, message_start_time=min(times),
                  message_end_time=max(times), uncompressed_crc=zlib.crc32(kept),
                  uncompressed_size=len(kept))
    builder = RecordBuilder()
    chunk.write(builder)
    return chunk, records, builder.end()


def chunk_records(chunk: Chunk, validate_crc: bool = True) -> list[tuple[int, object]]:
    """Return the records in a chunk with their offsets in its uncompressed data."""
    stream, length = get_chunk_data_stream(chunk, validate_crc=validate_crc)
    records: list[tuple[int, object]] = []
    while stream.count < length:
        position = stream.count
        opcode, size = stream.read1(), stream.read8()
        record = _read_record(opcode, stream, size)
        if record is not None:
            records.append((position, record))
    return records


def _read_record(opcode: int, stream: ReadDataStream, size: int) -> object | None:
    """
    Read the body of one record that a chunk may hold: a message, schema or channel.

    Any other record's ``size`` bytes are skipped, and None returned.
    """
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, size)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    stream.read(size)
    return None
