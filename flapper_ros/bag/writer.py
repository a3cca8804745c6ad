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

# Size: one class, the bag being written: its splits, its size budget's bookkeeping and its
# recovery after a write error share the open file's state (SizeBudget holds the arithmetic).

"""
Write a bag the way ``ros2 bag record -s mcap`` on Jazzy does, as ``mcap.writer.Writer`` would.

A bag is a directory ``NAME/`` holding ``NAME_0.mcap`` (``NAME_1.mcap`` ... after a split by
size or duration) and ``metadata.yaml``.  Messages are stored as given: the serialized CDR
bytes exactly as they came off the wire.  The files are written by
:class:`~flapper_ros.bag.mcap_writer.ChunkWriter`, whose output is ``mcap.writer.Writer``'s
at a fraction of its cost per message.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path
import shutil
import time
from typing import cast, IO, Mapping, Sequence

from flapper_ros.bag.definitions import message_definition
from flapper_ros.bag.format import (BagError, BagMetadata, FileInfo, MESSAGE_ENCODING, PROFILE,
                                    ROSBAG2_RECORD, ROSBAG2_RECORD_KEY, storage_file_name,
                                    TopicInfo, write_metadata_yaml)
from flapper_ros.bag.mcap_writer import ChunkWriter
from flapper_ros.bag.repair import repair_file
from flapper_ros.bag.scan import scan_file
from flapper_ros.bag.size_budget import MESSAGE_OVERHEAD, RECORD_OVERHEAD, SizeBudget
from flapper_ros.core.errors import ConfigurationError
from mcap.records import Metadata
from mcap.writer import CompressionType, LIBRARY_IDENTIFIER

# libmcap's default, which rosbag2 keeps (ROSBAG2_MCAP.md section 2).
CHUNK_SIZE = 768 * 1024
# Longest a message waits in the open chunk, in memory, before the chunk is written [s]:
# what a crash can lose at most.
CHUNK_INTERVAL = 1.0
COMPRESSIONS = {'': CompressionType.NONE, 'none': CompressionType.NONE,
                'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}
LIBRARY = f'{LIBRARY_IDENTIFIER} (flapper_ros)'
# The least max_bag_size (but 0): a file's fixed part, header, schemas, channels, metadata
# records and summary, takes a few kB for one topic, and each file holds one message at
# least, so a smaller bound could only be exceeded by every file.  For the simulator's topics
# it is about 36 kB: the recorder asks for more (recorder_options.MIN_BAG_SIZE).
MIN_BAG_SIZE = 16 * 1024
# A chunk is written this fraction of chunk_interval early (1/20: 50 ms of 1 s), as the
# check that finds it due runs only with the next message or timer.
_INTERVAL_MARGIN = 20


class BagWriter:
    """
    A rosbag2 MCAP bag being written; use as a context manager, or call create() and close().

    :param path: the bag directory to create; it must not exist.
    :param compression: MCAP chunk compression, ``''`` (none, the rosbag2 default), ``'zstd'``
        or ``'lz4'``.
    :param max_bag_size: start a new file before one would exceed this many bytes (0: never;
        else at least :data:`MIN_BAG_SIZE`).  The open chunk's compressed size is estimated
        from the last chunk's; near the bound the chunk is written out, measured, so
        compression cannot push a file over it.  A file exceeds it only when one message with
        the file's fixed part (header, schemas, channels, records, summary) does: each file
        holds a message at least.
    :param max_bag_duration: start a new file before a message would make the file span more
        than this many seconds of receive time (0: never).
    :param chunk_size: uncompressed bytes per MCAP chunk.
    :param chunk_interval: a chunk is also written before its oldest message has waited this
        many wall seconds since it arrived (checked at each write and by :meth:`flush_due`,
        a twentieth of it early); 0: by size only.
    :param custom_data: string pairs for metadata.yaml ``custom_data``; :attr:`custom_data`
        can be changed until close().
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = '',
                 max_bag_size: int = 0, max_bag_duration: float = 0.0,
                 chunk_size: int = CHUNK_SIZE, chunk_interval: float = 0.0,
                 custom_data: Mapping[str, str] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise ConfigurationError(f'compression must be one of {sorted(COMPRESSIONS)}, '
                                     f'got {compression!r}')
        if max_bag_size < 0:
            raise ConfigurationError(f'max_bag_size must be >= 0 bytes, got {max_bag_size}')
        if 0 < max_bag_size < MIN_BAG_SIZE:
            raise ConfigurationError(f'max_bag_size must be 0 (never) or at least '
                                     f"{MIN_BAG_SIZE} bytes (a file's header, schemas, "
                                     f'channels and records: a few kB for one topic), got '
                                     f'{max_bag_size}')
        if not max_bag_duration >= 0.0:
            raise ConfigurationError(f'max_bag_duration must be >= 0 s, got {max_bag_duration}')
        if chunk_size <= 0:
            raise ConfigurationError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        if not chunk_interval >= 0.0:
            raise ConfigurationError(f'chunk_interval must be >= 0 s, got {chunk_interval}')
        self.path = Path(path)
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self._compression = COMPRESSIONS[compression]
        self._compression_name = '' if compression == 'none' else compression
        self._max_size = int(max_bag_size)
        self._max_duration_ns = int(max_bag_duration * 1e9)
        self._chunk_size = int(chunk_size)
        self._chunk_interval_ns = int(chunk_interval * 1e9)
        # When the open chunk's oldest message arrived (system clock, ns); None: it is empty.
        self._chunk_opened: int | None = None
        self._topics: dict[str, TopicInfo] = {}
        self._counts: dict[str, int] = {}
        self._files: list[FileInfo] = []
        self._records: list[tuple[str, dict[str, str]]] = []
        self._stream: _BagFile | None = None
        self._writer: ChunkWriter | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        # What the open file will take on disk, against max_bag_size.
        self._budget = SizeBudget(self._max_size)
        # custom_data as the closing record was last measured with.
        self._seen_custom: dict[str, str] = {}
        # custom_data as the open file's closing rosbag2 record will say it.
        self._record_custom: dict[str, str] = {}
        # Metadata records whose write failed: written with the repair, if there is room.
        self._unwritten_metadata: list[Metadata] = []
        self._error: OSError | None = None
        self._finished = False
        self._closed = False

    @property
    def _mcap(self) -> ChunkWriter:
        """Return the open file's MCAP writer."""
        if self._writer is None:
            raise BagError(f'bag {self.path} has no open file')
        return self._writer

    @property
    def _file(self) -> _BagFile:
        """Return the open file's byte stream."""
        if self._stream is None:
            raise BagError(f'bag {self.path} has no open file')
        return self._stream

    def __enter__(self) -> BagWriter:
        self.create()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def error(self) -> OSError | None:
        """Return the write error that stopped the bag, if one did."""
        return self._error

    @property
    def files(self) -> list[Path]:
        return [self.path / f.path for f in self._files]

    @property
    def metadata(self) -> BagMetadata:
        """Return the bag metadata as it stands: topics, counts, files."""
        return BagMetadata(topics=list(self._topics.values()), message_counts=dict(self._counts),
                           files=[FileInfo(**vars(f)) for f in self._files],
                           custom_data=dict(self.custom_data))

    def create(self) -> None:
        """
        Create the bag directory and its first file.

        :raises BagError: if the directory exists (a bag is never overwritten) or cannot be
            created or written.
        """
        if self._files:
            raise BagError(f'bag {self.path} is already open')
        parent = self.path.parent
        try:
            # The parent is not made: a typo in it would silently start a new tree.
            self.path.mkdir()
        except (FileNotFoundError, FileExistsError, NotADirectoryError) as err:
            # The parent is missing or something else than a directory, or the bag is there.
            if not parent.is_dir():
                ancestor = parent
                while not ancestor.exists() and ancestor != ancestor.parent:
                    ancestor = ancestor.parent
                why = (f'its parent directory {parent} does not exist' if ancestor.is_dir()
                       else f'{ancestor} is not a directory')
                raise BagError(f'cannot create bag directory {self.path}: {why}') from err
            if self.path.is_dir() and any(self.path.iterdir()) and not (
                    self.path / 'metadata.yaml').exists() and not any(
                        self.path.glob('*.mcap')):
                raise BagError(f'{self.path} is a directory that is not a bag; refusing to '
                               'record into it (choose a new output name)') from err
            raise BagError(f'bag directory {self.path} already exists; refusing to overwrite '
                           'it (choose another output name, or remove it)') from err
        except OSError as err:
            raise BagError(f'cannot create bag directory {self.path}: '
                           f'{err.strerror or err}') from err
        try:
            self._open_file()
        except OSError as err:
            # Nothing was recorded: leave no half-made bag behind (the directory is ours, it
            # did not exist a moment ago).
            shutil.rmtree(self.path, ignore_errors=True)
            self._files.clear()
            raise BagError(f'cannot write bag file in {self.path}: '
                           f'{err.strerror or err}') from err

    def add_topic(self, topic: TopicInfo) -> None:
        """Register a topic (schema and channel); a topic already added is left as it is."""
        self._check_writable()
        if topic.name in self._topics:
            return
        if topic.serialization_format != MESSAGE_ENCODING:
            raise ConfigurationError(f'topic {topic.name}: serialization_format must be '
                                     f'{MESSAGE_ENCODING!r}, got {topic.serialization_format!r}')
        if self._max_size and self._files[-1].message_count:
            # Its schema and channel go in the open chunk and the summary, its entry in the
            # rosbag2 record: in the next file if they might not fit in this one.
            text = message_definition(topic.msgtype)[1]
            cost = 3 * (len(text) + len(topic.msgtype) + len(str(topic.to_dict())) + 256)
            if self._room() < cost + self._budget.overflow_margin(len(self._channels)):
                self._split()
        self._topics[topic.name] = topic
        self._counts[topic.name] = 0
        self._guard(self._register, topic)
        if self._files:
            self._measure_record()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP Metadata record; every later split file repeats it."""
        self._check_writable()
        record = (name, dict(data))
        if self._max_size and self._files[-1].message_count and self._room() < (
                self._budget.metadata_size(name, record[1])
                + self._budget.overflow_margin(len(self._channels))):
            # Written at once, outside the open chunk: in the next file if not in this one.
            self._split()
        self._records.append(record)
        try:
            # Written outside the open chunk, which stays in memory.
            self._guard(self._mcap.add_metadata, *record, keeps_chunk=True)
        except BagError:
            self._unwritten_metadata.append(Metadata(name=name, metadata=dict(data)))
            raise
        self._budget.flushed = self._file.tell()
        self._budget.add_metadata_index(name)

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int = 0, *,
              arrived: int | None = None) -> None:
        """
        Store one serialized message.

        :param topic: a topic given to add_topic().
        :param data: the CDR bytes including the 4-byte encapsulation header.
        :param log_time: receive time, ns since the epoch (rosbag2's recv_timestamp).
        :param publish_time: send time, ns since the epoch (rosbag2's send_timestamp).
        :param arrived: when the message arrived (system clock, ns); ``chunk_interval``
            counts from there, so time it spent queued before this call counts too.
            Default: now.
        :raises BagError: if the topic is unknown, or the bag cannot be written (close() then
            leaves a valid bag holding every message that fits).
        """
        # The recorder's every message comes here: the checks of _check_writable and the
        # bookkeeping of _guard are inlined (a call costs about as much as the write itself).
        if self._finished or self._error is not None or not self._files:
            self._check_writable()
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f'topic {topic} was not added to bag {self.path}')
        if (self._max_size or self._max_duration_ns) and self._should_split(
                log_time, len(data)):
            self._split()
        stream = self._file
        before = stream.tell()
        try:
            self._mcap.add_message(channel, log_time, data, publish_time)
        except OSError as err:
            raise self._write_failed(before, err) from err
        if stream.tell() != before:
            self._chunk_opened = None  # the chunk went out, full
        self._budget.pending += MESSAGE_OVERHEAD + len(data)
        self._files[-1].add(log_time)
        self._counts[topic] += 1
        if self._chunk_interval_ns:
            self._close_chunk_if_due(arrived)

    def write_many(self, topic: str, messages: Sequence[tuple[bytes, int, int]], *,
                   arrived: int | None = None) -> None:
        """
        Store messages of one topic, as :meth:`write` would one after the other.

        :param messages: ``(data, log_time, publish_time)`` of each.
        :param arrived: when the first of them arrived (system clock, ns); default: now.
        :raises BagError: as :meth:`write` does.
        """
        if (self._max_size or self._max_duration_ns or self._finished
                or self._error is not None or not self._files):
            # A split may fall between two of them, or the bag cannot take any: one by one.
            for data, log_time, publish_time in messages:
                self.write(topic, data, log_time, publish_time, arrived=arrived)
            return
        if not messages:
            return
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f'topic {topic} was not added to bag {self.path}')
        stream = self._file
        before = stream.tell()
        first = messages[0][1]
        try:
            # One call for the batch (ChunkWriter.add_messages): a call per message costs
            # about as much as adding it.
            size, earliest, latest = self._mcap.add_messages(channel, messages)
        except OSError as err:
            # The counts are taken from the repaired file (see _recover).
            raise self._write_failed(before, err) from err
        if stream.tell() != before:
            self._chunk_opened = None  # a chunk went out, full
        count = len(messages)
        self._budget.pending += MESSAGE_OVERHEAD * count + size
        info = self._files[-1]
        info.add(first)
        for log_time in {earliest, latest} - {first}:
            info.add(log_time)
            count -= 1
        info.message_count += count - 1
        self._counts[topic] += len(messages)
        if self._chunk_interval_ns:
            self._close_chunk_if_due(arrived)

    def _close_chunk_if_due(self, arrived: int | None) -> None:
        """Write the open chunk out once it is ``chunk_interval`` old (``arrived``: wall ns)."""
        interval = self._chunk_interval_ns
        opened = self._chunk_opened
        if arrived is None:
            arrived = time.time_ns()
        if opened is None or arrived < opened:
            self._chunk_opened = opened = arrived
        # A little ahead of time: the next write (or flush_due) may come a bit late.
        if time.time_ns() + interval // _INTERVAL_MARGIN - opened >= interval:
            self._write_chunk()

    def flush_due(self, ahead: float = 0.0) -> None:
        """
        Write the open chunk out if its oldest message will have waited ``chunk_interval``.

        Call it now and then while no message arrives; :meth:`write` checks it itself.

        :param ahead: how long until the next call [s]: a chunk due by then is written now,
            so no message waits longer than ``chunk_interval``.
        :raises BagError: if the chunk cannot be written.
        """
        if (not self._finished and self._error is None
                and self._chunk_due(max(int(ahead * 1e9),
                                        self._chunk_interval_ns // _INTERVAL_MARGIN))):
            self._write_chunk()

    def _chunk_due(self, ahead_ns: int) -> bool:
        return bool(self._chunk_interval_ns and self._chunk_opened is not None
                    and time.time_ns() + ahead_ns - self._chunk_opened
                    >= self._chunk_interval_ns)

    def _write_chunk(self) -> None:
        # ChunkWriter.flush() ends the chunk and writes it with its message indexes; the stream
        # is unbuffered, so from here it survives a SIGKILL of this process.
        self._chunk_opened = None
        self._guard(self._mcap.flush)

    def finish(self) -> BagMetadata:
        """
        Finish the ``.mcap`` files (after a write error: repair the last one); no more writes.

        The counts are then final: what the files hold.  :attr:`custom_data` can still change
        before close() writes metadata.yaml.

        :return: the bag's metadata.
        """
        if not self._finished and self._files:
            self._finished = True
            if self._error is None:
                with contextlib.suppress(BagError):
                    self._guard(self._close_file)
                if self._error is None and len(self._files) > 1 and not (
                        self._files[-1].message_count):
                    # Started for a topic that then sent nothing (split first, as it might
                    # not fit): no file of no message; metadata.yaml still lists the topic.
                    (self.path / self._files.pop().path).unlink(missing_ok=True)
            if self._error is not None:
                self._recover()
        return self.metadata

    def close(self) -> BagMetadata:
        """
        Finish the files if not done yet, and write metadata.yaml.

        :return: the metadata written.
        :raises BagError: if metadata.yaml cannot be written, or the bag had a write error
            (raised after the bag has been made valid, naming what was kept).
        """
        if self._closed or not self._files:
            return self.metadata
        metadata = self.finish()
        self._closed = True
        try:
            write_metadata_yaml(self.path, metadata)
        except OSError as err:
            raise BagError(f'cannot write {self.path / "metadata.yaml"}: {err.strerror or err};'
                           f' the .mcap files are complete, `flapper bag repair {self.path}` '
                           'writes it once there is room') from err
        if self._error is not None:
            raise BagError(f'writing bag {self.path} failed: {self._error.strerror or self._error}'
                           f'; kept {metadata.message_count} messages in a valid bag')
        return metadata

    def _check_writable(self) -> None:
        if self._finished or not self._files:
            raise BagError(f'bag {self.path} is not open')
        if self._error is not None:
            raise BagError(f'bag {self.path} stopped after a write error: '
                           f'{self._error.strerror or self._error}')

    def _guard(self, action, *args, keeps_chunk: bool = False) -> object:
        """
        Run a write of the open file; turn an OSError into a BagError and remember it.

        A failed write is cut back to where the call started (the writer may have got a
        chunk out and not its indexes), so the file ends with complete records and
        the writer's open chunk (``ChunkWriter.open_records``) is exactly what is not on
        disk.  A call that wrote something wrote the open chunk too, unless ``keeps_chunk``
        (a Metadata record).
        """
        stream = self._file
        before = stream.tell()
        try:
            result = action(*args)
        except OSError as err:
            raise self._write_failed(before, err) from err
        if not keeps_chunk and stream.tell() != before:
            # The open chunk went out (by size, or asked to): a new one starts empty.
            self._chunk_opened = None
        return result

    def _write_failed(self, before: int, err: OSError) -> BagError:
        """Cut the open file back to ``before`` bytes; return the error to raise."""
        self._file.cut(before)
        self._error = err
        return BagError(f'cannot write bag file {self.path / self._files[-1].path}: '
                        f'{err.strerror or err}')

    def _should_split(self, log_time: int, size: int) -> bool:
        current = self._files[-1]
        if current.message_count == 0:
            return False
        if self._max_duration_ns:
            # The file's span with this message in it: receive times of different topics
            # can arrive out of order, and a file must not span more than the bound.
            end = current.starting_time + current.duration
            if max(end, log_time) - min(current.starting_time, log_time) > self._max_duration_ns:
                return True
        if self._max_size:
            budget = self._budget
            channels = len(self._channels)
            if not budget.overflows(size, self._room(), channels):
                return False
            if budget.pending:
                # The open chunk with the message might not fit, compressed as it goes out:
                # write it out, measured (it fits: it did with the last message), and look
                # again with an empty one.
                self._write_chunk()
            return budget.overflows(size, self._room(), channels)
        return False

    def _room(self) -> int:
        """Return the bytes the open chunk may still take on disk before the file is full."""
        budget = self._budget
        on_disk = self._file.tell()
        budget.chunk_went_out(on_disk, len(self._channels))
        if self.custom_data != self._seen_custom:
            # What the record says besides its counts changed (custom_data holds what the
            # caller likes, a parameter file say): measure it again.  (Its counts' growth is
            # bounded in the budget: a YAML dump per chunk cost more than the chunk.)
            self._measure_record(adopt=False)
            on_disk = self._file.tell()
        return budget.room(on_disk)

    def _measure_record(self, adopt: bool = True) -> None:
        """
        Count what the open file's closing rosbag2 record will take (SizeBudget).

        :param adopt: take the present custom_data into it even if it no longer fits; else
            a file holding messages keeps what it had, and the next file says the new.
        """
        budget = self._budget
        self._seen_custom = dict(self.custom_data)
        measured = budget.record
        budget.closing_record(self._rosbag2_record(self._seen_custom), len(self._topics))
        if (adopt or not self._files[-1].message_count
                or budget.room(self._file.tell()) >= budget.overflow_margin(
                    len(self._channels))):
            self._record_custom = self._seen_custom
        else:
            budget.record = measured

    def _open_file(self) -> None:
        self._files.append(FileInfo(path=storage_file_name(self.path.name, len(self._files))))
        self._stream = _BagFile(self.path / self._files[-1].path)
        # _BagFile is the binary stream the writer writes to (write, tell), not an io class.
        self._writer = ChunkWriter(cast(IO[bytes], self._stream), chunk_size=self._chunk_size,
                                   compression=self._compression)
        self._channels.clear()
        self._schemas.clear()
        self._unwritten_metadata = []
        self._budget.open_file()
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        # rosbag2 writes its metadata when a file opens and again when it closes (section 6).
        self._mcap.add_metadata(ROSBAG2_RECORD, self._rosbag2_record())
        self._budget.add_metadata_index(ROSBAG2_RECORD)
        for name, data in self._records:
            self._mcap.add_metadata(name, data)
            self._budget.add_metadata_index(name)
        # Only chunks go to disk from here until close, which is what _should_split measures;
        # the schemas and channels go into the first one.
        self._budget.start_chunks(self._file.tell())
        for topic in self._topics.values():
            self._register(topic)
        self._measure_record()

    def _close_file(self) -> None:
        self._mcap.add_metadata(ROSBAG2_RECORD, self._rosbag2_record(
            self._record_custom if self._max_size else None))
        self._mcap.finish()
        self._file.close()

    def _split(self) -> None:
        self._guard(self._close_file)
        try:
            self._open_file()
        except OSError as err:
            self._error = err
            raise BagError(f'cannot write bag file {self.path / self._files[-1].path}: '
                           f'{err.strerror or err}') from err
        self._chunk_opened = None

    def _register(self, topic: TopicInfo) -> None:
        schema = self._schemas.get(topic.msgtype)
        if schema is None:
            encoding, text = message_definition(topic.msgtype)
            schema = self._mcap.register_schema(topic.msgtype, encoding, text.encode())
            self._schemas[topic.msgtype] = schema
            # Once in the open chunk, once in the summary.
            self._budget.add_record(
                RECORD_OVERHEAD + len(text) + len(topic.msgtype) + len(encoding))
        metadata = topic.channel_metadata()
        self._budget.add_channel()
        self._budget.add_record(RECORD_OVERHEAD + len(topic.name) + len(MESSAGE_ENCODING)
                                + sum(8 + len(k) + len(v) for k, v in metadata.items()))
        self._channels[topic.name] = self._mcap.register_channel(
            topic.name, MESSAGE_ENCODING, schema, metadata)

    def _rosbag2_record(self, custom_data: dict[str, str] | None = None) -> dict[str, str]:
        """
        Return the open file's rosbag2 record: the bag so far, with this file as its only one.

        rosbag2's reader takes a file's record as that file's metadata (ROSBAG2_MCAP.md
        section 6), and repair lists the files from the files themselves.  Listing every
        earlier file, as rosbag2's writer does, the record grew by about 375 bytes a split
        until it alone outgrew ``max_bag_size``, and then every message started a new file.
        """
        metadata = BagMetadata(topics=list(self._topics.values()),
                               message_counts=dict(self._counts),
                               files=[FileInfo(**vars(self._files[-1]))],
                               custom_data=dict(self.custom_data if custom_data is None
                                                else custom_data))
        return {ROSBAG2_RECORD_KEY: metadata.to_record_yaml()}

    def _recover(self) -> None:
        """After a write error: make the open file valid and count what the files hold."""
        self._file.close(sync=False)
        current = self.path / self._files[-1].path
        if len(self._files) > 1 and self._files[-1].message_count == 0:
            # The error came from starting the next split file, which holds no message: the
            # bag ends with the last one.
            current.unlink(missing_ok=True)
            self._files.pop()
        else:
            # Every message of the open chunk that still fits goes in, then the summary.
            repair_file(current, [*self._unwritten_metadata,
                                  Metadata(name=ROSBAG2_RECORD, metadata=self._rosbag2_record())],
                        unwritten=self._mcap.open_records(),
                        compression=self._compression_name)
        # Count from the files themselves: they hold what fitted.
        self._counts = dict.fromkeys(self._topics, 0)
        for info in self._files:
            scan = scan_file(self.path / info.path)
            for topic, count in scan.topic_counts().items():
                self._counts[topic] = self._counts.get(topic, 0) + count
            stats = scan.statistics
            info.message_count = scan.message_count
            if scan.message_count and stats is not None:
                info.starting_time = stats.message_start_time
                info.duration = stats.message_end_time - stats.message_start_time


class _BagFile:
    """
    The byte stream one ``.mcap`` is written into: unbuffered, and never left with half a record.

    ``Writer`` hands over whole records in each write() call, so when a write fails (disk
    full) cutting the file back to where that call started leaves only complete records.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        # O_EXCL: a storage file is never overwritten either.
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        self._size = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        start = self._size
        try:
            while view:
                written = os.write(self._fd, view)
                if written == 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                view = view[written:]
                self._size += written
        except OSError:
            self._size = start
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, start)
                os.lseek(self._fd, start, os.SEEK_SET)
            raise
        return len(data)

    def tell(self) -> int:
        return self._size

    def cut(self, size: int) -> None:
        """Cut the file back to ``size`` bytes (after a failed write), if it is longer."""
        if size < self._size:
            self._size = size
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, size)
                os.lseek(self._fd, size, os.SEEK_SET)

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self, sync: bool = True) -> None:
        if self._fd < 0:
            return
        fd, self._fd = self._fd, -1
        try:
            if sync:
                os.fsync(fd)
        finally:
            os.close(fd)
