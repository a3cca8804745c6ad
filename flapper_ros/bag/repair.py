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
Read what an MCAP file holds, and finish files whose writer died.

A writer killed with SIGKILL, or stopped by a full disk, leaves an ``.mcap`` without its
summary and footer.  :func:`repair_file` keeps every complete record of the data section,
cuts the file after the last one and appends what ``Writer.finish`` would have written: a
DataEnd, the summary (schemas, channels, statistics, chunk, attachment and metadata indexes,
summary offsets) and the footer.  A chunk torn by the crash is rebuilt, in its place, from
every record wholly inside it (for a compressed chunk, from the prefix its decompressor
decodes), so no complete message is dropped; a chunk with a bad CRC whose records still
parse is kept for the readers to report.  The file is changed in place (rewriting it with
``mcap.writer.Writer`` would need as much free space again, and a full disk is one of the
cases to repair); :func:`repair_bag` first keeps a copy ``NAME_N.mcap.orig`` unless told
``in_place``.  If even the summary does not fit, the newest chunk is given up, and the next
one, until it does.  A writer stopped by a full disk hands over the records it still held
(its open chunk): they are appended as chunks, halved until they fit, down to single
messages, so every message that fits with the summary is kept.
"""

from __future__ import annotations

from collections import Counter
import contextlib
from dataclasses import dataclass, field
import errno
import io
import os
from pathlib import Path
import shutil
import struct
from typing import IO, Iterator, Sequence
import zlib

from flapper_ros.bag.format import (BagError, BagMetadata, FileInfo, load_qos_profiles,
                                    METADATA_FILE, NEVER, PROFILE, read_metadata_yaml,
                                    ROSBAG2_RECORD, ROSBAG2_RECORD_KEY, storage_files, TopicInfo,
                                    write_metadata_yaml)
from flapper_ros.bag.integrity import index_damage, load_yaml, open_regular, summary_damage
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, McapRecord, Message, MessageIndex, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.stream_reader import get_chunk_data_stream, StreamReader
from mcap.writer import MCAP0_MAGIC, Writer

# Errors that mean "no room": the summary is retried with the newest chunk given up.
_NO_SPACE = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})
_DATA_OPCODES = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK,
                           Opcode.MESSAGE_INDEX, Opcode.ATTACHMENT, Opcode.METADATA,
                           Opcode.DATA_END})
_RECORD_HEAD = struct.Struct('<BQ')


@dataclass
class McapScan:
    """What one ``.mcap`` file holds, from its summary or, if it has none, from its records."""

    path: Path
    complete: bool
    profile: str = ''
    library: str = ''
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    metadata: list[Metadata] = field(default_factory=list)
    # Why its summary cannot be used although its data ended (a DataEnd, a footer): a bit
    # flipped in the summary, an offset outside the file, a damaged message index.  Empty
    # for a file that is complete, or merely unfinished.
    damage: str = ''
    # Chunks whose message indexes do not match their records (rebuilt by a repair).
    bad_indexes: int = 0

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic; topics of channels without messages count 0."""
        counts = dict.fromkeys((c.topic for c in self.channels.values()), 0)
        stats = self.statistics
        for channel_id, count in (stats.channel_message_counts if stats else {}).items():
            topic = self.channels[channel_id].topic if channel_id in self.channels else '?'
            counts[topic] = counts.get(topic, 0) + count
        return counts

    @property
    def message_count(self) -> int:
        return self.statistics.message_count if self.statistics else 0

    def last_metadata(self, name: str) -> Metadata | None:
        """Return the last Metadata record called ``name`` (rosbag2 also takes the last)."""
        return next((m for m in reversed(self.metadata) if m.name == name), None)


ORIGINAL_SUFFIX = '.orig'


def keep_original(path: Path, notes: list[str] | None = None) -> Path:
    """
    Copy ``path`` to ``path.orig`` before it is repaired; return the copy's path.

    The copy is written to a temporary name, synced and renamed, so a repair killed while
    making it leaves no ``.orig`` that looks complete.  An ``.orig`` that exists already is
    kept if it is a copy of the file as it is; one that is a strict prefix of it (left by an
    older repair that was killed while copying) is said to be incomplete and made anew.

    :param notes: what was found is appended here (an incomplete copy made anew).
    :raises BagError: if another copy exists or it cannot be made (say, the disk is full:
        ``--in-place`` then repairs without one).
    """
    copy = path.with_name(path.name + ORIGINAL_SUFFIX)
    if copy.exists() or copy.is_symlink():
        verdict = _compare(copy, path)
        if verdict == 'same':
            return copy
        if verdict != 'prefix':
            raise BagError(f'{copy} exists and is not a copy of {path.name} as it is now: an '
                           'earlier repair kept it; move it away to keep another, or repair '
                           'with --in-place (which keeps no copy)')
        if notes is not None:
            notes.append(f'{copy} was incomplete (an earlier repair was stopped while making '
                         'it); it is made anew')
    partial = path.with_name(f'.{path.name}{ORIGINAL_SUFFIX}.partial')
    try:
        with open_regular(path) as source, open(partial, 'wb') as target:
            shutil.copyfileobj(source, target, 1 << 20)
            target.flush()
            os.fsync(target.fileno())
        shutil.copystat(path, partial)
        os.replace(partial, copy)
        _sync_directory(copy.parent)
    except OSError as err:
        partial.unlink(missing_ok=True)
        raise BagError(f'cannot keep a copy of {path} as {copy}: {err.strerror or err} '
                       '(--in-place repairs without one)') from err
    return copy


def _compare(copy: Path, path: Path) -> str:
    """Return 'same' if ``copy`` holds the bytes of ``path``, 'prefix' if a strict prefix."""
    try:
        with open_regular(copy) as a, open_regular(path) as b:
            while True:
                left, right = a.read(1 << 20), b.read(1 << 20)
                if left != right:
                    return 'prefix' if not a.read(1) and right.startswith(left) else 'other'
                if not left:
                    return 'same'
    except (OSError, BagError):
        return 'other'


def _sync_directory(directory: Path) -> None:
    """Make a rename in ``directory`` durable (where the platform allows it)."""
    try:
        fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def repair_bag(bag_dir: Path, *, in_place: bool = False,
               notes: list[str] | None = None) -> BagMetadata:
    """
    Finish every unfinished ``.mcap`` of a bag and rebuild its metadata.yaml from the files.

    Counts, times, topics, QoS and type hashes come from the files themselves; custom data
    from the old metadata.yaml if it can be read, else from the last ``rosbag2`` record.
    Each file that is unfinished, or whose summary or message indexes are damaged, is first
    copied to ``NAME_N.mcap.orig`` unless ``in_place``.

    :param bag_dir: the bag directory (``NAME/`` holding ``NAME_0.mcap`` ...).
    :param notes: what the repair found besides (an incomplete earlier copy) is appended.
    :return: the metadata written to metadata.yaml.
    :raises BagError: if there is no ``.mcap`` file, or one cannot be read or repaired.
    """
    bag_dir = Path(bag_dir)
    files = storage_files(bag_dir) if bag_dir.is_dir() else []
    if not files:
        raise BagError(f'{bag_dir} is not a bag directory: it holds no .mcap file')
    target = bag_dir / METADATA_FILE
    if (target.exists() or target.is_symlink()) and not target.is_file():
        # write_output would write into a FIFO (and wait for a reader): not for a bag.
        raise BagError(f'{target} is not a regular file; move it away and repair again')
    scans = [scan_file(path, verify=True) for path in files]
    previous = _previous_metadata(bag_dir, scans)
    metadata = metadata_from_scans(scans, previous)
    if any(not scan.complete for scan in scans):
        record = Metadata(name=ROSBAG2_RECORD,
                          metadata={ROSBAG2_RECORD_KEY: metadata.to_record_yaml()})
        if not in_place:
            for scan in scans:
                if not scan.complete:
                    keep_original(scan.path, notes)
        scans = [scan if scan.complete else repair_file(scan.path, [record], verify=True)
                 for scan in scans]
        metadata = metadata_from_scans(scans, previous)
    try:
        write_metadata_yaml(bag_dir, metadata)
    except OSError as err:
        raise BagError(f'cannot write {bag_dir / METADATA_FILE}: {err.strerror or err}') from err
    return metadata


def _previous_metadata(bag_dir: Path | None, scans: list[McapScan]) -> BagMetadata | None:
    """Return what the bag said of itself: its metadata.yaml, or the last rosbag2 record."""
    if bag_dir is not None:
        with contextlib.suppress(BagError):
            return read_metadata_yaml(bag_dir)
    for scan in reversed(scans):
        record = scan.last_metadata(ROSBAG2_RECORD)
        if record is None or ROSBAG2_RECORD_KEY not in record.metadata:
            continue
        with contextlib.suppress(KeyError, TypeError, ValueError, AttributeError, IndexError,
                                 BagError):
            document = load_yaml(record.metadata[ROSBAG2_RECORD_KEY], 'a rosbag2 record')
            if isinstance(document, dict):
                return BagMetadata.from_dict(document)
    return None


def metadata_from_scans(scans: list[McapScan],
                        previous: BagMetadata | None = None) -> BagMetadata:
    """
    Build bag metadata from what the files hold.

    :param scans: the bag's files, in order.
    :param previous: what the bag said before (custom data, topics without messages); by
        default the last ``rosbag2`` record in the files.
    """
    if previous is None:
        previous = _previous_metadata(None, scans)
    topics: dict[str, TopicInfo] = {}
    counts: dict[str, int] = {}
    files = []
    for scan in scans:
        for channel in scan.channels.values():
            schema = scan.schemas.get(channel.schema_id)
            topics.setdefault(channel.topic, TopicInfo(
                name=channel.topic, msgtype=schema.name if schema else '',
                offered_qos_profiles=load_qos_profiles(
                    channel.metadata.get('offered_qos_profiles', '')),
                type_description_hash=channel.metadata.get('topic_type_hash', ''),
                serialization_format=channel.message_encoding))
        for topic, count in scan.topic_counts().items():
            counts[topic] = counts.get(topic, 0) + count
        info = FileInfo(path=scan.path.name, message_count=scan.message_count)
        if scan.message_count and scan.statistics is not None:
            info.starting_time = scan.statistics.message_start_time
            info.duration = scan.statistics.message_end_time - info.starting_time
        files.append(info)
    if previous is not None:
        # Topics whose channel was lost with the last chunk still belong to the bag.
        for known in previous.topics:
            topics.setdefault(known.name, known)
            counts.setdefault(known.name, 0)
    metadata = BagMetadata(topics=list(topics.values()), message_counts=counts, files=files)
    if previous is not None:
        metadata.custom_data = dict(previous.custom_data)
        metadata.ros_distro = previous.ros_distro or metadata.ros_distro
    return metadata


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
            scan, damage = _scan_summary(path, handle)
            if scan is None or verify:
                records = _scan_records(path, handle, scan)
                if scan is None:
                    scan = records.to_scan()
                    scan.damage = damage or records.summary_lost()
                elif records.damaged_records:
                    scan.complete = False
                    scan.damage = (f'{records.damaged_records} chunk(s) have a damaged record '
                                   'length or message index (their data is intact)')
                    scan.bad_indexes = records.damaged_records
    except _NoHeader:
        # The writer died before its header reached the disk: an empty, unfinished file.
        return McapScan(path=path, complete=False)
    except OSError as err:
        raise BagError(f'cannot read {path}: {err.strerror or err}') from err
    return scan


def repair_file(path: Path, extra_metadata: Sequence[Metadata] = (),
                unwritten: Sequence[Schema | Channel | Message] = (),
                compression: str = '', *, verify: bool = False) -> McapScan:
    """
    Finish an ``.mcap`` whose writer died: keep its complete records, append the summary.

    A complete file is left as it is.  A file whose summary is damaged (its CRC, an offset)
    is finished anew from its data, as if it had none; with ``verify``, so is one whose
    message indexes do not match its chunks (they are rewritten in place).  A file too short
    to hold an MCAP header is rewritten as an empty ``ros2`` MCAP file.

    :param path: the file.
    :param extra_metadata: Metadata records to append before the summary (rosbag2 appends its
        bag metadata on close); only appended if the file needs finishing.
    :param unwritten: records the writer held in memory when it stopped (its open chunk, in
        order), to append as chunks: as many of its messages as fit with the summary (the
        disk is full: a piece that does not fit is halved, down to single messages).
    :param compression: the chunk compression for them: ``''``, ``'zstd'`` or ``'lz4'``.
    :return: what the file holds afterwards.
    :raises BagError: if the file cannot be read or written, or is not an MCAP file.
    """
    path = Path(path)
    try:
        # Unbuffered: a write that fails for want of room leaves nothing pending in a buffer.
        with open_regular(path) as reading:
            known = _scan_summary(path, reading)[0]
            if known is not None and not (
                    verify and _scan_records(path, reading, known).damaged_records):
                return scan_file(path)
        with open(path, 'r+b', buffering=0) as handle:
            records = _scan_records(path, handle, known)
            unwritten = list(unwritten)
            while True:
                try:
                    _write_tail(handle, records, list(extra_metadata))
                    break
                except OSError as err:
                    if err.errno not in _NO_SPACE:
                        raise
                    # No room for the summary: the newest chunk makes way, and its records
                    # go back in front of the rest, to be written again in smaller pieces.
                    dropped = records.drop_last_chunk(handle)
                    if dropped is None:
                        raise
                    unwritten[:0] = dropped
            _append_unwritten(handle, records, unwritten, list(extra_metadata), compression)
    except _NoHeader:
        _write_empty(path)
    except OSError as err:
        raise BagError(f'cannot repair {path}: {err.strerror or err}') from err
    return scan_file(path)


class _NoHeader(Exception):
    """The file ends before its Header record does."""


@dataclass
class _Part:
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
class _Records:
    """The complete data-section records of a file that has no usable summary."""

    path: Path
    header: Header
    header_end: int
    parts: list[_Part]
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
            return [r for _, r in _chunk_records(chunk, validate_crc=False)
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


def _scan_summary(path: Path, handle: IO[bytes]) -> tuple[McapScan | None, str]:
    """
    Read the file's summary, if it can be trusted.

    :return: ``(scan, '')`` from a good summary; ``(None, '')`` if the file has no footer
        (its writer did not finish); ``(None, reason)`` if its summary is damaged.
    """
    has_footer, damage, data_end = summary_damage(handle)
    if not has_footer or damage:
        return None, damage
    try:
        handle.seek(0)
        reader = make_reader(handle)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None, 'its summary has no statistics'
        damage = index_damage(summary, data_end)
        if damage:
            return None, damage
        header = reader.get_header()
        metadata = list(reader.iter_metadata())
    except Exception as err:
        # A torn summary, garbage where a record should be: the data has to be read.
        return None, f'its summary does not parse ({type(err).__name__})'
    return McapScan(path=path, complete=True, profile=header.profile, library=header.library,
                    schemas=dict(summary.schemas), channels=dict(summary.channels),
                    statistics=summary.statistics, metadata=metadata), ''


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
                record = (chunk, _chunk_records(chunk))
            except Exception:
                # A bad CRC: the chunk is kept as it is (a reader then reports it), with the
                # records that still parse, or none: they are not lost by cutting it out.
                try:
                    record = (chunk, _chunk_records(chunk, validate_crc=False))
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
        return offset + total, (chunk, _chunk_records(chunk), bytes(raw))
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


def _scan_records(path: Path, handle: IO[bytes], known: McapScan | None = None) -> _Records:
    """
    Read the complete records of the data section.

    :param known: what a good summary says: its schemas and channels are kept, as those of
        a damaged chunk (whose records no longer parse) may be lost with it.
    """
    handle.seek(0)
    if handle.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
        if handle.seek(0, io.SEEK_END) < len(MCAP0_MAGIC):
            raise _NoHeader()
        raise BagError(f'{path} is not an MCAP file (it does not start with the MCAP magic)')
    records = _read_records(handle)
    first = next(records, None)
    if first is None:
        raise _NoHeader()
    if not isinstance(first[2], Header):
        # More follows that parses: not a writer that died in its header, but a damaged one.
        raise BagError(f'{path}: its MCAP header is damaged; it cannot be repaired')
    result = _Records(path=path, header=first[2], header_end=first[1], parts=[])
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
        part = _Part(offset=offset, end=end)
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


def _check_indexes(result: _Records, part: _Part, *, last: bool) -> None:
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


def _chunk_records(chunk: Chunk, validate_crc: bool = True) -> list[tuple[int, object]]:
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


def _append_unwritten(handle: IO[bytes], records: _Records,
                      unwritten: list[Schema | Channel | Message], extra_metadata: list[Metadata],
                      compression: str) -> None:
    """
    Append ``unwritten`` as chunks to a finished file: every message that fits with the tail.

    Each try writes one chunk and the whole tail after it; a try that finds no room is cut
    back and the previous tail (which fitted) written again, and the piece is halved.
    """
    piece = sum(isinstance(r, Message) for r in unwritten)
    while piece:
        # The first ``piece`` messages, with the schemas and channels before them.
        seen, take = 0, 0
        while seen < piece:
            seen += isinstance(unwritten[take], Message)
            take += 1
        records.parts.append(_new_chunk(records.data_end, unwritten[:take], compression))
        try:
            _write_tail(handle, records, extra_metadata)
        except OSError as err:
            if err.errno not in _NO_SPACE:
                raise
            records.parts.pop()
            _write_tail(handle, records, extra_metadata)
            piece //= 2
            continue
        del unwritten[:take]
        piece = min(piece, sum(isinstance(r, Message) for r in unwritten))


def _new_chunk(offset: int, items: Sequence[Schema | Channel | Message],
               compression: str) -> _Part:
    """Build a chunk at ``offset`` holding ``items``, with its message indexes, as a _Part."""
    data = RecordBuilder()
    part = _Part(offset=offset, end=offset)
    indexes: dict[int, MessageIndex] = {}
    for item in items:
        position = data.count
        item.write(data)
        if isinstance(item, Message):
            indexes.setdefault(item.channel_id, MessageIndex(item.channel_id, []))
            indexes[item.channel_id].records.append((item.log_time, position))
            part.counts[item.channel_id] += 1
            part.start_time = min(part.start_time, item.log_time)
            part.end_time = max(part.end_time, item.log_time)
        elif isinstance(item, Schema):
            part.schemas.append(item)
        else:
            part.channels.append(item)
    raw = data.end()
    packed = raw
    if compression == 'zstd':
        import zstandard

        packed = zstandard.compress(raw)
    elif compression == 'lz4':
        import lz4.frame

        packed = lz4.frame.compress(raw)
    chunk = Chunk(compression=compression, data=packed, message_start_time=part.start_time,
                  message_end_time=part.end_time, uncompressed_crc=zlib.crc32(raw),
                  uncompressed_size=len(raw))
    out = RecordBuilder()
    chunk.write(out)
    length = out.count
    part.chunk = ChunkIndex(
        message_start_time=part.start_time, message_end_time=part.end_time,
        chunk_start_offset=offset, chunk_length=length, message_index_offsets={},
        message_index_length=0, compression=compression, compressed_size=len(packed),
        uncompressed_size=len(raw))
    for index in indexes.values():
        part.chunk.message_index_offsets[index.channel_id] = offset + out.count
        index.write(out)
    part.chunk.message_index_length = out.count - length
    part.rewrite = out.end()
    part.end = offset + len(part.rewrite)
    return part


def _write_all(handle: IO[bytes], data: bytes) -> None:
    """Write all of ``data`` (an unbuffered file may take a part: a full disk does so)."""
    view = memoryview(data)
    while view:
        written = handle.write(view)
        if not written:
            raise OSError(errno.ENOSPC, 'No space left on device')
        view = view[written:]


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


def _write_tail(handle: IO[bytes], records: _Records,
                extra_metadata: list[Metadata]) -> None:
    """Cut the file after its last complete record; append metadata, summary and footer."""
    data_end = records.data_end
    handle.truncate(data_end)
    for part in records.parts:
        if part.index_rewrite is not None and part.chunk is not None:
            # Exactly the size of the damaged indexes they replace.
            handle.seek(part.offset + part.chunk.chunk_length)
            _write_all(handle, part.index_rewrite)
    for part in records.parts[:-1]:
        if part.rewrite is not None and part.chunk is not None and len(
                part.rewrite) == part.chunk.chunk_length:
            # A chunk whose record length was damaged: the same bytes, the length set right.
            handle.seek(part.offset)
            _write_all(handle, part.rewrite)
    last = records.parts[-1] if records.parts else None
    if last is not None and last.rewrite is not None:
        # Never longer than the torn chunk it replaces: it holds a prefix of its records.
        handle.seek(last.offset)
        _write_all(handle, last.rewrite)
    handle.seek(data_end)
    data = RecordBuilder()
    for part in records.parts:
        if part.chunk is None or not part.missing_indexes:
            continue
        start = data.count
        part.chunk.message_index_offsets = {}
        for index in part.missing_indexes:
            part.chunk.message_index_offsets[index.channel_id] = data_end + data.count
            index.write(data)
        part.chunk.message_index_length = data.count - start
    metadata_indexes = [MetadataIndex(offset=p.offset, length=p.end - p.offset,
                                      name=p.metadata.name)
                        for p in records.parts if p.metadata]
    for record in extra_metadata:
        start = data.count
        record.write(data)
        metadata_indexes.append(MetadataIndex(offset=data_end + start,
                                              length=data.count - start, name=record.name))
    DataEnd(data_section_crc=0).write(data)
    summary_start = data_end + data.count

    summary = RecordBuilder()
    offsets: list[SummaryOffset] = []
    groups: list[tuple[Opcode, Sequence[McapRecord]]] = [
        (Opcode.SCHEMA, list(records.schemas().values())),
        (Opcode.CHANNEL, list(records.channels().values())),
        (Opcode.STATISTICS, [records.statistics(extra_metadata=len(extra_metadata))]),
        (Opcode.CHUNK_INDEX, [p.chunk for p in records.parts if p.chunk]),
        (Opcode.ATTACHMENT_INDEX, [p.attachment for p in records.parts if p.attachment]),
        (Opcode.METADATA_INDEX, metadata_indexes),
    ]
    for opcode, group in groups:
        if not group:
            continue
        start = summary.count
        for entry in group:
            entry.write(summary)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                     group_length=summary.count - start))
    summary_offset_start = summary_start + summary.count
    for offset in offsets:
        offset.write(summary)
    summary_data = summary.end()
    # The footer's CRC covers the summary and the footer up to the CRC itself (MCAP spec).
    crc = zlib.crc32(summary_data)
    crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start,
                                 summary_offset_start), crc)
    footer = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
           summary_crc=crc).write(footer)
    _write_all(handle, data.end() + summary_data + footer.end() + MCAP0_MAGIC)
    handle.flush()


def _write_empty(path: Path) -> None:
    with open(path, 'wb') as handle:
        writer = Writer(handle)
        writer.start(profile=PROFILE)
        writer.finish()
