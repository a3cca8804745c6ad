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
What a bag file being written will take on disk, against ``max_bag_size``.

:class:`~flapper_ros.bag.writer.BagWriter` splits a bag before a file would exceed the
bound.  The open chunk stays in memory, compressed only when it goes out, so its size on
disk is estimated: the records it holds, times the compression ratio of the last chunk
written.  What closing the file adds (the summary repeats the schemas and channels, a
chunk index per chunk, the final rosbag2 record) is counted as the file grows.
"""

from __future__ import annotations

from flapper_ros.bag.format import ROSBAG2_RECORD, ROSBAG2_RECORD_KEY

# A Message record is 31 bytes plus its payload, and its MessageIndex entry 16: used to
# estimate what the open chunk will take on disk.
MESSAGE_OVERHEAD = 31 + 16
# A Schema or Channel record's opcode, lengths and ids, at most.
RECORD_OVERHEAD = 32
# A chunk's ChunkIndex record in the summary: its fixed fields (zstd or lz4 named), then an
# entry per channel of the file, at most.
_CHUNK_INDEX_SIZE = 90
_CHANNEL_ENTRY_SIZE = 10
# How far a chunk's compression may be worse than the last one's, as the open chunk nears
# max_bag_size: beyond the room left, the chunk is written out to measure it.
_RATIO_MARGIN = 1.25
# The summary's fixed part, roughly: statistics, offsets, footer, the metadata's indexes.
_TAIL_SIZE = 2048
# What the rosbag2 record written on close may gain over the one measured before it (the
# counts' digits, this file's entry).
_RECORD_GROWTH = 512


class SizeBudget:
    """
    The bytes one bag file will take: on disk, in the open chunk, and added on close.

    :param max_size: the bound [bytes]; 0: none.
    :ivar pending: bytes of records in the open chunk (uncompressed, with their index
        entries), added by the writer as it adds them.
    """

    def __init__(self, max_size: int) -> None:
        self.max_size = max_size
        # Bytes on disk when the open chunk started.
        self.flushed = 0
        self.pending = 0
        # Bytes on disk per byte of message records, from the last chunk written.
        self.ratio = 1.0
        # What close() will add: the summary repeats schemas and channels, plus the final
        # rosbag2 record and the indexes.
        self.tail = 0
        self.record = 0

    def open_file(self) -> None:
        """Start counting a new file's summary: its fixed part."""
        self.tail = _TAIL_SIZE

    def start_chunks(self, on_disk: int) -> None:
        """Count chunks from here: only they go to disk from now until the file closes."""
        self.flushed, self.pending = on_disk, 0

    def add_record(self, size: int) -> None:
        """Count a schema or channel: once in the open chunk, once in the summary."""
        self.pending += size
        self.tail += size

    def closing_record(self, rosbag2_record: dict[str, str]) -> None:
        """Count about what the rosbag2 record written on close will take, at most."""
        text = rosbag2_record[ROSBAG2_RECORD_KEY]
        self.record = (RECORD_OVERHEAD + len(ROSBAG2_RECORD) + len(ROSBAG2_RECORD_KEY)
                       + len(text) + _RECORD_GROWTH)

    def chunk_went_out(self, on_disk: int, channels: int) -> bool:
        """
        Tell whether a chunk went out since the last look; if so, learn its compression ratio.

        The writer then counts its closing record again (:meth:`closing_record`).
        """
        if on_disk == self.flushed:
            return False
        # Count as pending only what came after the chunk; the summary gains its index.
        if self.pending:
            self.ratio = (on_disk - self.flushed) / self.pending
        self.flushed, self.pending = on_disk, 0
        self.tail += _CHUNK_INDEX_SIZE + _CHANNEL_ENTRY_SIZE * channels
        return True

    def room(self, on_disk: int) -> int:
        """Return the bytes the open chunk may still take on disk before the file is full."""
        return self.max_size - on_disk - self.tail - self.record

    def chunk_uncertain(self, size: int, room: int) -> bool:
        """Tell whether the open chunk's guessed size may be off by more than ``room``."""
        return bool(self.pending) and (self.pending + size) * self.ratio * _RATIO_MARGIN > room

    def overflows(self, size: int, room: int) -> bool:
        """Tell whether a message of ``size`` bytes would not fit in ``room``."""
        return (self.pending + MESSAGE_OVERHEAD + size) * self.ratio > room

    def file_closed(self, written: int) -> None:
        """
        Take the ratio of the last chunk and the summary, ``written`` bytes, per byte pending.

        A cautious ratio for the next file, which may never fill a chunk before it is split.
        """
        if self.pending:
            self.ratio = written / self.pending
