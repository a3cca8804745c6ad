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
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

from flapper_ros.bag.format import (BagError, METADATA_FILE, PARAMETERS_RECORD,
                                    read_metadata_yaml, storage_files)
from mcap.reader import make_reader
from mcap.records import Schema
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore
import yaml


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag: where and when it was received, its bytes, and decoded."""

    topic: str
    msgtype: str
    log_time: int
    publish_time: int
    data: bytes
    message: Any = None


def bag_files(path: str | Path) -> list[Path]:
    """
    List the ``.mcap`` files of a bag directory (as metadata.yaml has them), or ``[path]``.

    :raises BagError: if the path is neither an ``.mcap`` file nor a bag directory.
    """
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f'{path} does not exist')
    if (path / METADATA_FILE).exists():
        return [path / f.path for f in read_metadata_yaml(path).files]
    files = storage_files(path)
    if not files:
        raise BagError(f'{path} is not a bag: no metadata.yaml and no .mcap file')
    return files


def read_messages(path: str | Path, topics: Iterable[str] | None = None, *,
                  decode: bool = True) -> Iterator[BagMessage]:
    """
    Yield the messages of a bag in receive-time order, file after file.

    :param path: a bag directory or an ``.mcap`` file.
    :param topics: only these topics (all if None).
    :param decode: also decode each message (``BagMessage.message``).
    :raises BagError: if a file cannot be read, a schema cannot be parsed, a type hash does
        not match its schema, or a message does not decode.
    """
    wanted = None if topics is None else set(topics)
    for file in bag_files(path):
        try:
            with open(file, 'rb') as handle:
                reader = make_reader(handle)
                typestore = _typestore(file, reader) if decode else None
                for schema, channel, record in reader.iter_messages(topics=wanted):
                    type_name = schema.name if schema else ''
                    message = None
                    if typestore is not None:
                        try:
                            message = typestore.deserialize_cdr(record.data, type_name)
                        except Exception as err:
                            raise BagError(f'{file}: message on {channel.topic} at '
                                           f'{record.log_time} does not decode as '
                                           f'{type_name}: {err}') from err
                    yield BagMessage(channel.topic, type_name, record.log_time,
                                     record.publish_time, record.data, message)
        except OSError as err:
            raise BagError(f'cannot read {file}: {err.strerror or err}') from err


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
    result: dict[str, dict[str, Any]] = {}
    for file in bag_files(path):
        with open(file, 'rb') as handle:
            for record in make_reader(handle).iter_metadata():
                if record.name == PARAMETERS_RECORD:
                    document = yaml.safe_load(record.metadata.get('params_file', '')) or {}
                    for node, section in document.items():
                        result[node] = dict((section or {}).get('ros__parameters', {}))
    return result


def _typestore(file: Path, reader) -> Typestore:
    """Build a typestore from the file's schemas only; check hashes against the channels."""
    summary = reader.get_summary()
    if summary is None:
        raise BagError(f'{file} has no summary (unfinished?); run `flapper bag repair` on it')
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
