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
Decoded messages from a bag directory or a single ``.mcap`` file, in pure Python.

Types are built only from the schemas in the bag (rosbags' parsers for ``ros2msg`` and
``ros2idl``), and checked against each channel's ``topic_type_hash``; no ROS package needs
to be installed to read a bag.  Messages come as rosbags dataclasses, arrays as numpy arrays.

Reads go through the MCAP index: only the chunks that hold a wanted topic are read, and of
those only the wanted messages (found through each chunk's message index) are decoded, so a
per-period topic of a long bag costs little more than reading its chunks.  Every chunk read
has its CRC checked (when its writer set one; rosbag2 does not): a bad chunk raises
:class:`BadChunk`, naming the file and the chunk's time span, or, given ``on_bad_chunk``, is
skipped and reported there with the number of wanted messages it held.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import struct
from typing import Any, Callable, Iterable, Iterator
import zlib

from flapper_ros.bag.format import (BagError, load_qos_profiles, METADATA_FILE,
                                    PARAMETERS_RECORD, read_metadata_yaml, storage_files)
from flapper_ros.bag.integrity import index_damage, inside, load_yaml, open_regular
from flapper_ros.bag.integrity import summary_damage
from flapper_ros.bag.scan import scan_file
from flapper_ros.bag.summary import McapScan
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import ChunkIndex, Schema
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore


_RECORD_HEAD = struct.Struct('<BQ')
_CHUNK_HEAD = struct.Struct('<QQQI')
_MESSAGE_HEAD = struct.Struct('<BQHIQQ')
_INDEX_ENTRY = struct.Struct('<QQ')


class BadChunk(BagError):
    """A chunk whose CRC does not match its data: the file, its time span, what it held."""

    def __init__(self, file: Path, chunk: ChunkIndex, messages: int, reason: str) -> None:
        self.reason = reason
        self.file = file
        self.start_ns = chunk.message_start_time
        self.end_ns = chunk.message_end_time
        self.messages = messages
        super().__init__(f'{file}: the chunk at byte {chunk.chunk_start_offset} holding '
                         f'{messages} messages received from {self.start_ns * 1e-9:.9f} to '
                         f'{self.end_ns * 1e-9:.9f} s (since the epoch) is corrupt: {reason}')


@dataclass(frozen=True)
class TopicSummary:
    """A topic of a bag, from its files' summaries: type, message count, publishers' QoS."""

    msgtype: str
    count: int
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)


def bag_summary(path: str | Path) -> dict[str, TopicSummary]:
    """
    Return ``{topic: TopicSummary}`` from the summaries of a bag's files (no message read).

    :raises BagError: if the bag does not exist, or a file is empty, unfinished (no
        summary: its recorder was killed or is still writing) or not MCAP.
    """
    topics: dict[str, TopicSummary] = {}
    for file in bag_files(path):
        scan = scan_file(file)
        if not scan.complete:
            raise BagError(f'{file} {unfinished_reason(file, scan)}; `flapper bag repair '
                           f'{path}` recovers what it holds')
        counts = scan.topic_counts()
        for channel in scan.channels.values():
            schema = scan.schemas.get(channel.schema_id)
            old = topics.get(channel.topic)
            topics[channel.topic] = TopicSummary(
                schema.name if schema else '',
                (old.count if old else 0) + counts.get(channel.topic, 0),
                old.offered_qos_profiles if old else load_qos_profiles(
                    channel.metadata.get('offered_qos_profiles')))
        # topic_counts() sums per topic, so each topic is counted once per file above.
    return topics


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag: where and when it was received, its bytes, and decoded."""

    topic: str
    msgtype: str
    log_time: int
    publish_time: int
    data: bytes
    message: Any = None


def unfinished_reason(file: Path, scan: McapScan) -> str:
    """Say what is wrong with a file whose scan is not complete (for an error message)."""
    if scan.damage:
        return f'is damaged: {scan.damage}'
    if file.stat().st_size == 0:
        return 'is empty'
    return 'is truncated or was not closed (its recorder was killed, or is still writing?)'


def bag_files(path: str | Path) -> list[Path]:
    """
    List the ``.mcap`` files of a bag directory (as metadata.yaml has them), or ``[path]``.

    :raises BagError: if the path is neither an ``.mcap`` file nor a bag directory, is not a
        regular file, or metadata.yaml names a file outside the bag directory.
    """
    path = Path(path)
    if path.is_file():
        return [path]
    if path.exists() and not path.is_dir():
        raise BagError(f'{path} is neither a bag directory nor a regular file (a FIFO?)')
    if not path.is_dir():
        raise BagError(f'{path} does not exist')
    if (path / METADATA_FILE).exists() or (path / METADATA_FILE).is_symlink():
        return [inside(path, f.path) for f in read_metadata_yaml(path).files]
    files = storage_files(path)
    if not files:
        raise BagError(f'{path} is not a bag: no metadata.yaml and no .mcap file')
    return files


def read_messages(path: str | Path, topics: Iterable[str] | None = None, *,
                  decode: bool = True,
                  on_bad_chunk: Callable[[BadChunk], None] | None = None,
                  on_bad_index: Callable[[str], None] | None = None,
                  ) -> Iterator[BagMessage]:
    """
    Yield the messages of a bag in receive-time order, file after file, CRCs checked.

    :param path: a bag directory or an ``.mcap`` file.
    :param topics: only these topics (all if None).
    :param decode: also decode each message (``BagMessage.message``).
    :param on_bad_chunk: called with each chunk whose CRC fails, which is then skipped;
        None: such a chunk raises :class:`BadChunk`.
    :param on_bad_index: called with what is wrong with a chunk's message index that does
        not match the chunk (its messages are then read from the chunk itself).
    :raises BagError: if a file cannot be read or has no summary, a schema cannot be
        parsed, a type hash does not match its schema, or a message does not decode.
    """
    wanted = None if topics is None else set(topics)
    for file in bag_files(path):
        try:
            with open_regular(file) as handle:
                has_footer, damage, data_end = summary_damage(handle)
                if not has_footer or damage:
                    what = f'is damaged: {damage}' if damage else 'has no summary (unfinished?)'
                    raise BagError(f'{file} {what}; run `flapper bag repair` on it')
                yield from _file_messages(file, handle, data_end, wanted, decode,
                                          on_bad_chunk, on_bad_index)
        except OSError as err:
            raise BagError(f'cannot read {file}: {err.strerror or err}') from err
        except McapError as err:
            raise BagError(f'{file} cannot be read as MCAP: {err}') from err


def _file_messages(file: Path, handle, data_end: int, wanted: set[str] | None, decode: bool,
                   on_bad_chunk: Callable[[BadChunk], None] | None,
                   on_bad_index: Callable[[str], None] | None) -> Iterator[BagMessage]:
    handle.seek(0)
    reader = make_reader(handle)
    summary = reader.get_summary()
    if summary is None:
        raise BagError(f'{file} has no summary (unfinished?); run `flapper bag repair` on it')
    size = handle.seek(0, 2)
    damage = index_damage(summary, data_end)
    if damage:
        raise BagError(f'{file} is damaged: {damage}; run `flapper bag repair` on it')
    typestore = _typestore(file, summary) if decode else None
    channels = {i: c for i, c in summary.channels.items()
                if wanted is None or c.topic in wanted}
    if not summary.chunk_indexes or any(
            not ci.message_index_offsets for ci in summary.chunk_indexes):
        # No chunk index or no message indexes (another writer): the library reads all.
        for schema, channel, record in reader.iter_messages(topics=wanted):
            yield _message(file, typestore, schema.name if schema else '', channel.topic,
                           record.log_time, record.publish_time, record.data)
        return
    names = {i: (summary.schemas[c.schema_id].name if c.schema_id in summary.schemas
                 else '') for i, c in channels.items()}
    for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        ids = [i for i in channels if i in chunk.message_index_offsets]
        if not ids:
            continue
        entries: list[tuple[int, int, int]] = []
        damaged = ''
        for channel_id in ids:
            try:
                entries.extend((t, o, channel_id) for t, o in _message_index(
                    handle, chunk.message_index_offsets[channel_id], channel_id, size))
            except _IndexDamage as err:
                damaged = str(err)
        entries.sort()
        try:
            data = _chunk_data(handle, chunk, size)
        except BadChunk as err:
            bad = BadChunk(file, chunk, len(entries), err.reason)
            if on_bad_chunk is None:
                raise bad from None
            on_bad_chunk(bad)
            continue
        indexed = None if damaged else _indexed(data, entries, channels)
        if indexed is None and not damaged:
            damaged = 'it points at no message of its channel'
        messages = indexed or []
        if damaged:
            # The chunk's data is good (its CRC checked): read its messages from it.
            if on_bad_index is not None:
                on_bad_index(f'{file}: the message index of the chunk at byte '
                             f'{chunk.chunk_start_offset} is damaged ({damaged}); its data '
                             'is intact: `flapper bag repair` rebuilds the index')
            messages = _chunk_messages(file, chunk, data, channels)
        for channel_id, log_time, publish_time, payload in messages:
            yield _message(file, typestore, names[channel_id], channels[channel_id].topic,
                           log_time, publish_time, payload)


class _IndexDamage(Exception):
    """A message index whose record does not fit the file or its chunk."""


def _indexed(data: bytes, entries: list[tuple[int, int, int]],
             channels: dict) -> list[tuple[int, int, int, bytes]] | None:
    """Return the messages the index entries point at; None if one is not a message."""
    messages = []
    for _, offset, channel_id in entries:
        if offset + _MESSAGE_HEAD.size > len(data):
            return None
        opcode, length, cid, _, log_time, publish_time = _MESSAGE_HEAD.unpack_from(
            data, offset)
        end = offset + _RECORD_HEAD.size + length
        if opcode != 0x05 or cid != channel_id or end > len(data) or (
                length < _MESSAGE_HEAD.size - _RECORD_HEAD.size):
            return None
        messages.append((channel_id, log_time, publish_time,
                         data[offset + _MESSAGE_HEAD.size:end]))
    return messages


def _chunk_messages(file: Path, chunk: ChunkIndex, data: bytes,
                    channels: dict) -> list[tuple[int, int, int, bytes]]:
    """Return the messages of ``channels`` in a chunk's records, in receive-time order."""
    found = []
    at = 0
    while at + _RECORD_HEAD.size <= len(data):
        opcode, length = _RECORD_HEAD.unpack_from(data, at)
        end = at + _RECORD_HEAD.size + length
        if end > len(data):
            raise BagError(f'{file}: the chunk at byte {chunk.chunk_start_offset} holds a '
                           f'record at {at} that runs past its end')
        if opcode == 0x05 and length >= _MESSAGE_HEAD.size - _RECORD_HEAD.size:
            _, _, cid, _, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, at)
            if cid in channels:
                found.append((log_time, at, cid, publish_time,
                              data[at + _MESSAGE_HEAD.size:end]))
        at = end
    found.sort()
    return [(cid, log_time, publish_time, payload)
            for log_time, _, cid, publish_time, payload in found]


def _message(file: Path, typestore: Typestore | None, type_name: str, topic: str,
             log_time: int, publish_time: int, data: bytes) -> BagMessage:
    message = None
    if typestore is not None:
        try:
            message = typestore.deserialize_cdr(data, type_name)
        except Exception as err:
            raise BagError(f'{file}: message on {topic} at {log_time} does not decode as '
                           f'{type_name}: {err}') from err
    return BagMessage(topic, type_name, log_time, publish_time, data, message)


def _message_index(handle, offset: int, channel_id: int,
                   size: int) -> list[tuple[int, int]]:
    """
    Return the (log time, offset in the chunk's records) pairs of one MessageIndex.

    :raises _IndexDamage: if the record there is not that channel's message index, or its
        lengths do not fit the file (they are checked before anything is read by them).
    """
    handle.seek(offset)
    head = handle.read(_RECORD_HEAD.size + 6)
    if len(head) < _RECORD_HEAD.size + 6:
        raise _IndexDamage(f'the file ends at byte {offset}')
    opcode, length = _RECORD_HEAD.unpack_from(head)
    cid, entries_length = struct.unpack_from('<HI', head, _RECORD_HEAD.size)
    if opcode != 0x07 or cid != channel_id:
        raise _IndexDamage(f'no message index of channel {channel_id} at byte {offset}')
    if (offset + _RECORD_HEAD.size + length > size or entries_length % _INDEX_ENTRY.size
            or 6 + entries_length > length):
        raise _IndexDamage(f'its record at byte {offset} gives a length of {length} bytes '
                           f'and {entries_length} of entries, which the file does not hold')
    body = handle.read(entries_length)
    return list(_INDEX_ENTRY.iter_unpack(body))


def _chunk_data(handle, chunk: ChunkIndex, size: int) -> bytes:
    """
    Return a chunk's records, decompressed; CRC checked if the writer set one.

    Every length in the chunk's header is checked against the chunk index and the file
    before it is used.

    :raises BadChunk: (with a provisional message) if the chunk does not fit, does not
        decompress, or its CRC fails.
    """
    def bad(reason: str) -> BadChunk:
        return BadChunk(Path(), chunk, 0, reason)

    if chunk.chunk_start_offset + chunk.chunk_length > size:
        raise bad('the file ends inside it')
    fixed = _RECORD_HEAD.size + _CHUNK_HEAD.size + 4
    if chunk.chunk_length < fixed + 8:
        raise bad(f'its index gives it {chunk.chunk_length} bytes, too few for a chunk')
    handle.seek(chunk.chunk_start_offset)
    raw = handle.read(chunk.chunk_length)
    if len(raw) < chunk.chunk_length:
        raise bad('the file ends inside it')
    opcode, length = _RECORD_HEAD.unpack_from(raw)
    _, _, uncompressed, crc = _CHUNK_HEAD.unpack_from(raw, _RECORD_HEAD.size)
    name_length, = struct.unpack_from('<I', raw, fixed - 4)
    if opcode != 0x06 or fixed + name_length + 8 > len(raw):
        raise bad('its record header does not match its index')
    if _RECORD_HEAD.size + length != chunk.chunk_length:
        raise bad(f'its record length ({length} bytes) is damaged; `flapper bag repair` '
                  'writes it anew if its data is intact')
    compression = raw[fixed:fixed + name_length].decode(errors='replace')
    at = fixed + name_length
    records_length, = struct.unpack_from('<Q', raw, at)
    if at + 8 + records_length != len(raw):
        raise bad(f'its data length, {records_length} bytes, does not fit it')
    records = raw[at + 8:]
    if uncompressed != chunk.uncompressed_size or (
            not compression and uncompressed != records_length):
        raise bad(f'its uncompressed size, {uncompressed} bytes, does not match its index')
    try:
        if compression == 'zstd':
            import zstandard

            stream = zstandard.ZstdDecompressor().decompressobj()
            records = stream.decompress(records)
        elif compression == 'lz4':
            import lz4.frame

            records = lz4.frame.LZ4FrameDecompressor().decompress(
                records, max_length=uncompressed + 1)
        elif compression:
            raise BagError(f'chunk compression {compression!r} is not supported')
    except BagError:
        raise
    except Exception as err:
        raise bad(f'it does not decompress ({err})') from None
    if len(records) != uncompressed:
        raise bad(f'it decompresses to {len(records)} bytes, not the {uncompressed} it gives')
    if crc and zlib.crc32(records) != crc:
        raise bad(f'CRC {zlib.crc32(records):#010x} of its data, {crc:#010x} recorded')
    return records


def topic_counts(path: str | Path) -> dict[str, int]:
    """Messages per topic, counted by reading every message (not from any summary)."""
    counts: dict[str, int] = {}
    for message in read_messages(path, decode=False):
        counts[message.topic] = counts.get(message.topic, 0) + 1
    return counts


def recorded_parameters(path: str | Path) -> dict[str, dict[str, Any]]:
    """
    Return the parameters the recorder stored: ``{node name: {parameter: value}}``.

    Read from the ``flapper_ros.parameters`` Metadata records of the bag's files.
    """
    return {node: values for node, (_, values) in parameter_snapshots(path).items()}


def parameter_snapshots(path: str | Path) -> dict[str, tuple[int | None, dict[str, Any]]]:
    """
    Return ``{node name: (time, {parameter: value})}`` of the recorder's snapshots.

    ``time`` is when the recorder stored it (ns since the epoch, the clock of the messages'
    receive times), None if the record does not say.
    """
    result: dict[str, tuple[int | None, dict[str, Any]]] = {}
    for file in bag_files(path):
        with open_regular(file) as handle:
            for record in make_reader(handle).iter_metadata():
                if record.name != PARAMETERS_RECORD:
                    continue
                document = load_yaml(record.metadata.get('params_file', ''),
                                     f'{file}: the parameter snapshot') or {}
                when = record.metadata.get('time_ns')
                if not isinstance(document, dict):
                    raise BagError(f'{file}: the parameter snapshot is not a map of nodes')
                for node, section in document.items():
                    values = section.get('ros__parameters', {}) if isinstance(
                        section, dict) else None
                    if not isinstance(values, dict):
                        raise BagError(f'{file}: the parameter snapshot of {node} is not a '
                                       'map of parameters')
                    result[str(node)] = (int(when) if when and when.isdigit() else None,
                                         dict(values))
    return result


def _typestore(file: Path, summary) -> Typestore:
    """Build a typestore from the file's schemas only; check hashes against the channels."""
    typestore = get_typestore(Stores.EMPTY)
    for schema in summary.schemas.values():
        try:
            typestore.register(_types(schema))
        except Exception as err:
            raise BagError(f'{file}: schema {schema.name} ({schema.encoding}) does not '
                           f'parse: {err}') from err
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        expected = channel.metadata.get('topic_type_hash', '')
        if schema is None or not expected or not schema.data:
            continue
        actual = typestore.hash_rihs01(schema.name)
        if actual != expected:
            raise BagError(f'{file}: topic {channel.topic} has type hash {expected} but its '
                           f'schema {schema.name} hashes to {actual}')
    return typestore


def _types(schema: Schema) -> dict:
    text = schema.data.decode()
    if not text:
        return {}
    if schema.encoding == 'ros2msg':
        return get_types_from_msg(text, schema.name)
    if schema.encoding == 'ros2idl':
        types = {}
        for section in text.split('=' * 80 + '\n')[1:]:
            _, idl = section.split('\n', 1)
            types.update(get_types_from_idl(idl))
        return types
    raise BagError(f'schema {schema.name} has encoding {schema.encoding!r}, not ros2msg or '
                   'ros2idl')
