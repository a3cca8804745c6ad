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
What an ``.mcap`` file's summary says (:class:`McapScan`), and a bag's metadata built from it.

:func:`read_summary` trusts a summary only if its CRC and offsets check out; a file without
one is read record by record (:mod:`flapper_ros.bag.scan`).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from flapper_ros.bag.format import (BagError, BagMetadata, FileInfo, load_qos_profiles,
                                    read_metadata_yaml, ROSBAG2_RECORD, ROSBAG2_RECORD_KEY,
                                    TopicInfo)
from flapper_ros.bag.integrity import index_damage, load_yaml, summary_damage
from mcap.reader import make_reader
from mcap.records import Channel, Metadata, Schema, Statistics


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


def read_summary(path: Path, handle: IO[bytes]) -> tuple[McapScan | None, str]:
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


def previous_metadata(bag_dir: Path | None, scans: list[McapScan]) -> BagMetadata | None:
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
        previous = previous_metadata(None, scans)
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
