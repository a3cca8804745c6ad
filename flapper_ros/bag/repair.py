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
Finish ``.mcap`` files whose writer died, in place; what they hold is read by :mod:`.scan`.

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

import errno
import os
from pathlib import Path
import shutil
import struct
from typing import IO, Sequence
import zlib

from flapper_ros.bag.format import (BagError, BagMetadata, METADATA_FILE, PROFILE, ROSBAG2_RECORD,
                                    ROSBAG2_RECORD_KEY, storage_files, write_metadata_yaml)
from flapper_ros.bag.integrity import open_regular
from flapper_ros.bag.scan import DataRecord, DataSection, NoHeader, scan_file, scan_records
from flapper_ros.bag.summary import (McapScan, metadata_from_scans, previous_metadata,
                                     read_summary)
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, McapRecord,
                          Message, MessageIndex, Metadata, MetadataIndex, Schema,
                          SummaryOffset)
from mcap.writer import MCAP0_MAGIC, Writer


# Errors that mean "no room": the summary is retried with the newest chunk given up.
_NO_SPACE = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})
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
    previous = previous_metadata(bag_dir, scans)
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
            known = read_summary(path, reading)[0]
            if known is not None and not (
                    verify and scan_records(path, reading, known).damaged_records):
                return scan_file(path)
        with open(path, 'r+b', buffering=0) as handle:
            records = scan_records(path, handle, known)
            _rewrite_header(path, handle, records)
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
    except NoHeader:
        _write_empty(path)
    except OSError as err:
        raise BagError(f'cannot repair {path}: {err.strerror or err}') from err
    return scan_file(path)


def _header_fills(body: bytes) -> bool:
    """Return whether a Header record's body is its two strings exactly, valid UTF-8."""
    at = 0
    for _ in range(2):
        if at + 4 > len(body):
            return False
        size, = struct.unpack_from('<I', body, at)
        try:
            body[at + 4:at + 4 + size].decode('utf-8')
        except UnicodeDecodeError:
            return False
        at += 4 + size
    return at == len(body)


def _rewrite_header(path: Path, handle: IO[bytes], records: DataSection) -> None:
    """
    Write the Header record anew, in its place and length, if its strings do not fill it.

    A flipped bit in a string's length: the scan reads the record by its own length, but a
    reader that follows the string's (``bag info``, rosbag2) reads on into the chunks, and
    the file stayed unreadable after a repair that said it had finished it.
    """
    start = len(MCAP0_MAGIC)
    handle.seek(start + 9)
    body = handle.read(records.header_end - start - 9)
    if _header_fills(body):
        return
    room = len(body) - 8 - len(PROFILE)
    if room < 0:
        raise BagError(f'{path}: its MCAP header is damaged; it cannot be repaired')
    # The library as the scan read it, in ASCII, cut or padded to the record's length.
    library = records.header.library.encode('ascii', 'replace')[:room].ljust(room)
    handle.seek(start + 9)
    handle.write(struct.pack('<I', len(PROFILE)) + PROFILE.encode() +
                 struct.pack('<I', room) + library)
    records.header = Header(profile=PROFILE, library=library.decode('ascii'))


def _append_unwritten(handle: IO[bytes], records: DataSection,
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
               compression: str) -> DataRecord:
    """Build a chunk at ``offset`` holding ``items``, with its message indexes, as a DataRecord."""
    data = RecordBuilder()
    part = DataRecord(offset=offset, end=offset)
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


def _write_tail(handle: IO[bytes], records: DataSection,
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
