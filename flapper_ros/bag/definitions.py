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
Message definitions for MCAP Schema records, assembled as rosbag2 does it.

A port of ``rosbag2_cpp``'s ``LocalMessageDefinitionSource`` (ROSBAG2_MCAP.md section 3): the
installed ``.msg`` file found through the ament index, verbatim, followed by every dependency's
``.msg`` after a line of 80 ``=`` and ``MSG: pkg/Type``; ``.idl`` files if there is no
``.msg``.  The text stands alone, so any reader can decode the bag without the packages.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
import re
import sys

# Field types at the start of a .msg line ("foo_msgs/Bar" in "foo_msgs/Bar[] bar").
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
# Included types in an .idl ("foo_msgs/msg/Bar" in "#include <foo_msgs/msg/Bar.idl>").
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
# rosbag2's list; it leaves out wstring, and so does this port.
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'})
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'({_NAME})/(?:({_NAME})/)?({_NAME})')
_DELIMITER = '=' * 80 + '\n'
_MAX_DEPTH = 50


class _NotFound(Exception):
    """No definition file for a type."""


def message_definition(type_name: str) -> tuple[str, str]:
    """
    Return the MCAP schema encoding and text for a ROS message type.

    :param type_name: e.g. ``sensor_msgs/msg/JointState``.
    :return: ``('ros2msg', text)``; ``('ros2idl', text)`` if only ``.idl`` files are
        installed; ``('unknown', '')`` if the name is not a ROS type name; ``('', '')`` if no
        definition is installed (rosbag2 writes the same, and readers then need the type).
    """
    if not _TYPE_NAME.fullmatch(type_name):
        return 'unknown', ''
    try:
        return 'ros2msg', _full_text(type_name, 'msg')
    except _NotFound:
        pass
    try:
        return 'ros2idl', _delimiter(type_name, 'idl') + _full_text(type_name, 'idl')
    except _NotFound:
        return '', ''


def _full_text(root: str, extension: str) -> str:
    seen: set[str] = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f'definition of {root} nests deeper than {_MAX_DEPTH} types')
        text = _load(type_name, extension)
        result = text
        for dependency in _dependencies(text, type_name, extension):
            if dependency not in seen:
                seen.add(dependency)
                result += '\n' + _delimiter(dependency, extension) + append(dependency, depth - 1)
        return result

    return append(root, _MAX_DEPTH)


def _delimiter(type_name: str, extension: str) -> str:
    return f'{_DELIMITER}{"MSG" if extension == "msg" else "IDL"}: {type_name}\n'


def _dependencies(text: str, type_name: str, extension: str) -> list[str]:
    """Types ``text`` refers to, sorted like rosbag2's ``std::set``, spelled as written."""
    if extension == 'idl':
        return sorted(set(_IDL_INCLUDE.findall(text)))
    package = type_name.split('/', 1)[0]
    found = set()
    for field_type in _MSG_FIELD_TYPE.findall(text):
        if field_type in _PRIMITIVES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


@functools.lru_cache(maxsize=None)
def _load(type_name: str, extension: str) -> str:
    match = _TYPE_NAME.fullmatch(type_name)
    if match is None:
        raise _NotFound(type_name)
    package, namespace, name = match.group(1), match.group(2) or 'msg', match.group(3)
    share = _share_directory(package)
    if share is None:
        raise _NotFound(type_name)
    try:
        # newline='' keeps the file byte for byte, as rosbag2's istreambuf_iterator does.
        with open(share / namespace / f'{name}.{extension}', encoding='utf-8',
                  newline='') as handle:
            return handle.read()
    except OSError as err:
        raise _NotFound(type_name) from err


@functools.lru_cache(maxsize=None)
def _share_directory(package: str) -> Path | None:
    try:
        # Imported here, not above: reading and analysing bags needs no ROS (pip install .).
        from ament_index_python.packages import get_package_share_directory
        from ament_index_python.packages import PackageNotFoundError
    except ImportError:
        pass  # the same index, searched below
    else:
        try:
            return Path(get_package_share_directory(package))
        except PackageNotFoundError:
            return None
        except OSError:
            # AMENT_PREFIX_PATH unset: the ROS PyPI wheels install their ament index into
            # sys.prefix, which a sourced ROS install would have put on that path.
            pass
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in prefixes or [sys.prefix]:
        marker = Path(prefix, 'share', 'ament_index', 'resource_index', 'packages', package)
        if marker.is_file():
            return Path(prefix, 'share', package)
    return None


def type_hash(type_name: str) -> str:
    """
    Return the ``RIHS01_...`` hash of an installed message type, from its definition here.

    What a publisher of that type announces (REP 2011), for a topic recorded before any
    publisher was discovered; ``''`` if the type's definition is not installed.
    """
    encoding, text = message_definition(type_name)
    if encoding != 'ros2msg' or not text:
        return ''
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    typestore = get_typestore(Stores.EMPTY)
    try:
        typestore.register(get_types_from_msg(text, type_name))
        return typestore.hash_rihs01(type_name)
    except Exception:
        # A definition rosbags cannot parse: no hash, as rosbag2 leaves it when unknown.
        return ''
