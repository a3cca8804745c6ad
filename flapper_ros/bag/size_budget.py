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
disk is bounded, not guessed: its records as zstd or lz4 leave them at worst (a little more
than they are), the chunk's fields, its message index headers and its summary entry.  A
message whose worst case does not fit has the chunk written out, measured, first; if it
still does not fit, the file is split.  (A guess from the last chunk's compression ratio
closed files up to 500 bytes over the bound, a small last chunk compressing worse.)  What
closing the file adds (the summary repeats the schemas and channels, a chunk index per
chunk, an index entry per metadata record, the final rosbag2 record) is counted as the file
grows; the rosbag2 record is measured again whenever what it says besides its counts
changes (a topic, ``custom_data``), and its counts may gain :data:`_DIGITS` digits each at
most.  So a file exceeds ``max_bag_size`` only when one message, with the file's fixed part
(header, schemas, channels, records, summary), does.
"""

from __future__ import annotations

from flapper_ros.bag.format import ROSBAG2_RECORD, ROSBAG2_RECORD_KEY

# A Message record is 31 bytes plus its payload, and its MessageIndex entry 16.
MESSAGE_OVERHEAD = 31 + 16
# A Chunk record's fields (its compression named), and per channel in it a MessageIndex's.
_CHUNK_FIELDS = 64
_MESSAGE_INDEX_HEADER = 15
# zstd and lz4 grow data they cannot compress by at most about 1/255 of it plus a frame:
# ZSTD_compressBound is n + n/256 + 64 below 128 kB, LZ4F's bound n + n/255 + 35 or so.
_EXPANSION = 128
_FRAME = 128
# A Schema or Channel record's opcode, lengths and ids, at most.
RECORD_OVERHEAD = 32
# A chunk's ChunkIndex record in the summary: its fixed fields (zstd or lz4 named), then an
# entry per channel of the file, at most.
_CHUNK_INDEX_SIZE = 90
_CHANNEL_ENTRY_SIZE = 10
# The summary's fixed part, at most: data end, statistics, summary offsets, footer; plus an
# entry per channel in the statistics and a MetadataIndex per metadata record (name apart).
_TAIL_SIZE = 1024
_STATISTICS_ENTRY_SIZE = 10
METADATA_INDEX_SIZE = 40
# The counts and times the rosbag2 record holds grow as messages come, by at most this many
# digits each (int64): the file's and the bag's message count, start and duration, and a
# count per topic.
_DIGITS = 20
_RECORD_NUMBERS = 6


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

    def add_metadata_index(self, name: str) -> None:
        """Count the summary's index entry of a metadata record named ``name``."""
        self.tail += METADATA_INDEX_SIZE + len(name)

    def add_channel(self) -> None:
        """Count a channel's entry in the summary's statistics."""
        self.tail += _STATISTICS_ENTRY_SIZE

    def closing_record(self, rosbag2_record: dict[str, str], topics: int) -> None:
        """
        Count what the rosbag2 record written on close will take, at most.

        :param rosbag2_record: the record as it would be written now.
        :param topics: the topics it counts messages of; each count may grow by
            :data:`_DIGITS` digits, as may the file's and the bag's numbers.
        """
        text = rosbag2_record[ROSBAG2_RECORD_KEY]
        self.record = (RECORD_OVERHEAD + METADATA_INDEX_SIZE + 2 * len(ROSBAG2_RECORD)
                       + len(ROSBAG2_RECORD_KEY) + len(text.encode())
                       + _DIGITS * (topics + _RECORD_NUMBERS))

    def chunk_went_out(self, on_disk: int, channels: int) -> bool:
        """Tell whether a chunk went out since the last look; if so, count its index."""
        if on_disk == self.flushed:
            return False
        # Count as pending only what came after the chunk; the summary gains its index.
        self.flushed, self.pending = on_disk, 0
        self.tail += _CHUNK_INDEX_SIZE + _CHANNEL_ENTRY_SIZE * channels
        return True

    def room(self, on_disk: int) -> int:
        """Return the bytes the open chunk may still take on disk before the file is full."""
        return self.max_size - on_disk - self.tail - self.record

    def metadata_size(self, name: str, data: dict[str, str]) -> int:
        """Return what a metadata record takes, at most: on disk, and its summary index."""
        return (RECORD_OVERHEAD + METADATA_INDEX_SIZE + 2 * len(name)
                + sum(8 + len(k.encode()) + len(v.encode()) for k, v in data.items()))

    def overflow_margin(self, channels: int) -> int:
        """Return the room the open chunk may need at worst beyond its records' bytes."""
        data = self.pending
        return (data + data // _EXPANSION + _FRAME + _CHUNK_FIELDS + _CHUNK_INDEX_SIZE
                + (_MESSAGE_INDEX_HEADER + _CHANNEL_ENTRY_SIZE) * channels)

    def overflows(self, size: int, room: int, channels: int) -> bool:
        """
        Tell whether the open chunk with a message of ``size`` bytes might not fit ``room``.

        At worst: compression that gains nothing, the chunk's fields, a message index per
        channel and the chunk's index in the summary.
        """
        data = MESSAGE_OVERHEAD + size
        return self.overflow_margin(channels) + data + data // _EXPANSION + 1 > room
