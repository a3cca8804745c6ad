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
What a Jazzy ``ros2 bag record -s mcap`` bag holds besides the messages.

The bag metadata (``metadata.yaml`` version 9, and the same map in the MCAP ``rosbag2``
metadata records), the v9 QoS profile YAML kept in each channel's ``offered_qos_profiles``,
and the file naming.  ``/work/shared/ROSBAG2_MCAP.md`` is the specification followed here;
section numbers in comments refer to it.  Nothing here imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import re
from typing import Any

from flapper_ros.bag.errors import BagError
from flapper_ros.bag.integrity import load_yaml, read_regular, YAML_LIMIT
from flapper_ros.system.files import write_output
import yaml

METADATA_VERSION = 9
METADATA_FILE = 'metadata.yaml'
STORAGE_ID = 'mcap'
PROFILE = 'ros2'
MESSAGE_ENCODING = 'cdr'
# Metadata records named ``rosbag2`` hold the bag metadata under this key (section 6).
ROSBAG2_RECORD = 'rosbag2'
ROSBAG2_RECORD_KEY = 'serialized_metadata'
# The Metadata record (and custom_data key) holding the recorded node's parameters, as a
# ROS parameter file: ``{node: {ros__parameters: {name: value}}}``.
PARAMETERS_RECORD = 'flapper_ros.parameters'
# rosbag2 starts a bag at "never" and lowers it with every message (section 7).
NEVER = 2**63 - 1
# RMW_DURATION_INFINITE as rmw_time_t, which is how the QoS YAML spells "no limit" (section 4).
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')


def storage_file_name(bag_name: str, index: int) -> str:
    """
    Name of storage file ``index`` of bag ``bag_name``, as rosbag2 names it (section 1).

    :param bag_name: the bag directory's name.
    :param index: 0 for the first file, 1, 2 ... after each split.
    :return: e.g. ``run_0.mcap``.
    """
    return f'{bag_name}_{index}.mcap'


def storage_files(bag_dir: Path) -> list[Path]:
    """
    Storage files on disk in a bag directory, in split order (``_0``, ``_1`` ... ``_10``).

    :param bag_dir: the bag directory.
    :return: the ``NAME_N.mcap`` files, ordered by N; other ``.mcap`` files after them.
    :raises BagError: for a ``.mcap`` that is a symbolic link leading out of ``bag_dir``: a
        reader would read, and a repair write, a file that is not the bag's.
    """
    pattern = re.compile(re.escape(bag_dir.name) + r'_(\d+)\.mcap')

    def order(path: Path) -> tuple[int, str]:
        match = pattern.fullmatch(path.name)
        return (int(match.group(1)) if match else NEVER, path.name)

    files = sorted((p for p in bag_dir.glob('*.mcap') if p.is_file()), key=order)
    base = os.path.realpath(bag_dir)
    for path in files:
        if os.path.commonpath([base, os.path.realpath(path)]) != base:
            raise BagError(f'{path} is a symbolic link to {os.path.realpath(path)}, not '
                           'inside the bag directory; a bag holds its own files: move it away')
    return files


def qos_profile(*, history: str = 'unknown', depth: int = 0, reliability: str = 'reliable',
                durability: str = 'volatile', deadline_ns: int | None = None,
                lifespan_ns: int | None = None, liveliness: str = 'automatic',
                liveliness_lease_duration_ns: int | None = None,
                avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """
    One QoS profile in rosbag2's v9 form (section 4); ``None`` durations mean infinite.

    The defaults are what rmw endpoint info reports for a default rclpy publisher.
    """
    def duration(ns: int | None) -> dict[str, int]:
        if ns is None or ns >= NEVER:
            return dict(INFINITE_DURATION)
        return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}

    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': duration(deadline_ns),
        'lifespan': duration(lifespan_ns),
        'liveliness': liveliness,
        'liveliness_lease_duration': duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def dump_qos_profiles(profiles: list[dict[str, Any]]) -> str:
    """
    Serialize QoS profiles for channel metadata ``offered_qos_profiles``: block-style YAML.

    yaml-cpp, which rosbag2 uses, writes no trailing newline; an empty list is ``[]``.
    """
    return _dump(list(profiles)).rstrip('\n')


def load_qos_profiles(text: str | list | None) -> list[dict[str, Any]]:
    """
    Parse ``offered_qos_profiles`` from channel metadata (a YAML string) or metadata.yaml.

    :raises BagError: if the text is not a YAML sequence of maps.
    """
    if not text:
        return []
    profiles = load_yaml(text, 'offered_qos_profiles') if isinstance(text, str) else text
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        raise BagError(f'offered_qos_profiles must be a sequence of maps, got {str(text)[:200]!r}')
    return profiles


@dataclass(frozen=True)
class TopicInfo:
    """A recorded topic: what metadata.yaml and the MCAP channel say about it."""

    name: str
    msgtype: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ''
    serialization_format: str = MESSAGE_ENCODING

    def to_dict(self) -> dict[str, Any]:
        return {
            'name': self.name,
            'type': self.msgtype,
            'serialization_format': self.serialization_format,
            'offered_qos_profiles': list(self.offered_qos_profiles),
            'type_description_hash': self.type_description_hash,
        }

    def channel_metadata(self) -> dict[str, str]:
        """Return the MCAP channel's metadata map (section 4)."""
        return {
            'offered_qos_profiles': dump_qos_profiles(self.offered_qos_profiles),
            'topic_type_hash': self.type_description_hash,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TopicInfo:
        return cls(name=str(data['name']), msgtype=str(data['type']),
                   offered_qos_profiles=load_qos_profiles(data.get('offered_qos_profiles')),
                   type_description_hash=str(data.get('type_description_hash') or ''),
                   serialization_format=str(data.get('serialization_format',
                                                     MESSAGE_ENCODING)))


@dataclass
class FileInfo:
    """One storage file of a bag: its name relative to the bag directory and its messages."""

    path: str
    starting_time: int = NEVER
    duration: int = 0
    message_count: int = 0

    def add(self, log_time: int) -> None:
        """Count one message received at ``log_time`` (ns since the epoch)."""
        if self.message_count == 0:
            self.starting_time = log_time
        elif log_time < self.starting_time:
            self.duration += self.starting_time - log_time
            self.starting_time = log_time
        self.duration = max(self.duration, log_time - self.starting_time)
        self.message_count += 1

    def to_dict(self) -> dict[str, Any]:
        return {
            'path': self.path,
            'starting_time': {'nanoseconds_since_epoch': self.starting_time},
            'duration': {'nanoseconds': self.duration},
            'message_count': self.message_count,
        }


@dataclass
class BagMetadata:
    """
    The metadata of a bag, as metadata.yaml v9 and the ``rosbag2`` records hold it (section 7).

    ``message_counts`` maps topic name to count; topics without messages are listed too.
    """

    topics: list[TopicInfo] = field(default_factory=list)
    message_counts: dict[str, int] = field(default_factory=dict)
    files: list[FileInfo] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = field(default_factory=lambda: os.environ.get('ROS_DISTRO') or 'jazzy')
    compression_format: str = ''
    compression_mode: str = ''

    @property
    def message_count(self) -> int:
        return sum(self.message_counts.values())

    @property
    def starting_time(self) -> int:
        """Earliest receive time in the bag (ns since the epoch); NEVER if it is empty."""
        return min((f.starting_time for f in self.files if f.message_count), default=NEVER)

    @property
    def duration(self) -> int:
        """Latest minus earliest receive time (ns)."""
        ends = [f.starting_time + f.duration for f in self.files if f.message_count]
        return max(ends) - self.starting_time if ends else 0

    def to_dict(self) -> dict[str, Any]:
        """Return the inner map of metadata.yaml, keys in rosbag2's order."""
        return {
            'version': METADATA_VERSION,
            'storage_identifier': STORAGE_ID,
            'duration': {'nanoseconds': self.duration},
            'starting_time': {'nanoseconds_since_epoch': self.starting_time},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': t.to_dict(),
                 'message_count': self.message_counts.get(t.name, 0)}
                for t in self.topics],
            'compression_format': self.compression_format,
            'compression_mode': self.compression_mode,
            'relative_file_paths': [f.path for f in self.files],
            'files': [f.to_dict() for f in self.files],
            'custom_data': dict(self.custom_data),
            'ros_distro': self.ros_distro,
        }

    def to_record_yaml(self) -> str:
        """Return the ``serialized_metadata`` of a ``rosbag2`` record (no wrapper key)."""
        return _dump(self.to_dict())

    def to_yaml(self) -> str:
        """Return the text of metadata.yaml."""
        return _dump({'rosbag2_bagfile_information': self.to_dict()})

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BagMetadata:
        """Read the inner map of metadata.yaml (versions 5 to 9)."""
        entries = data.get('topics_with_message_count') or []
        files = [FileInfo(path=str(f['path']),
                          starting_time=int(f['starting_time']['nanoseconds_since_epoch']),
                          duration=int(f['duration']['nanoseconds']),
                          message_count=int(f['message_count']))
                 for f in data.get('files') or []]
        return cls(
            topics=[TopicInfo.from_dict(e['topic_metadata']) for e in entries],
            message_counts={str(e['topic_metadata']['name']): int(e['message_count'])
                            for e in entries},
            files=files,
            custom_data={str(k): str(v) for k, v in (data.get('custom_data') or {}).items()},
            ros_distro=str(data.get('ros_distro') or ''),
            compression_format=str(data.get('compression_format') or ''),
            compression_mode=str(data.get('compression_mode') or ''))


def write_metadata_yaml(bag_dir: Path, metadata: BagMetadata) -> Path:
    """
    Write ``bag_dir/metadata.yaml`` atomically (a crash leaves the old file or the new one).

    :raises OSError: if the file cannot be written.
    """
    path = Path(bag_dir) / METADATA_FILE
    write_output(path, metadata.to_yaml().encode())
    return path


def read_metadata_yaml(bag_dir: Path) -> BagMetadata:
    """
    Read ``bag_dir/metadata.yaml`` (a regular file of at most 1 MiB, YAML without aliases).

    :raises BagError: if it is missing, not a regular file, too large, is not YAML, or is not
        rosbag2 bag metadata (the message then says that a repair rebuilds it).
    """
    path = Path(bag_dir) / METADATA_FILE
    rebuild = f'`flapper bag repair {bag_dir}` rebuilds it from the .mcap files'
    try:
        document = load_yaml(read_regular(path, YAML_LIMIT), str(path))
        if not isinstance(document, dict) or not isinstance(
                document.get('rosbag2_bagfile_information'), dict):
            what = (f'its top level is {_kind(document)}, not a map'
                    if not isinstance(document, dict) else
                    'it holds no rosbag2_bagfile_information map')
            raise BagError(f'{path} is not rosbag2 bag metadata: {what}; {rebuild}')
        return BagMetadata.from_dict(document['rosbag2_bagfile_information'])
    except FileNotFoundError as err:
        raise BagError(f'{path} does not exist ({rebuild})') from err
    except OSError as err:
        raise BagError(f'cannot read {path}: {err.strerror or err}') from err
    except BagError as err:
        if 'rebuilds it' in str(err):
            raise
        raise BagError(f'{err}; {rebuild}') from err
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise BagError(f'{path} is not rosbag2 bag metadata: missing or bad '
                       f'{_short(err)}; {rebuild}') from err


def _kind(value: Any) -> str:
    """Name the YAML kind of ``value``, for an error."""
    if value is None:
        return 'empty'
    if isinstance(value, list):
        return 'a sequence'
    return f'a {type(value).__name__} scalar' if not isinstance(value, dict) else 'a map'


def _short(err: BaseException, limit: int = 200) -> str:
    text = str(err)
    return text if len(text) <= limit else text[:limit] + '...'


class _BlockDumper(yaml.SafeDumper):
    """Block-style YAML with sequences indented under their key, as yaml-cpp writes it."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)


def _represent_str(dumper: yaml.SafeDumper, text: str) -> yaml.Node:
    # Multi-line custom data (a parameter snapshot) stays readable as a literal block.
    style = '|' if '\n' in text else None
    return dumper.represent_scalar('tag:yaml.org,2002:str', text, style=style)


_BlockDumper.add_representer(str, _represent_str)


def _dump(data: Any) -> str:
    return yaml.dump(data, Dumper=_BlockDumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=2**16)
