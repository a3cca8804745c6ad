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
A Foxglove channel for a ROS topic: the serialized CDR as it is, with its ``ros2msg`` schema.

What foxglove_bridge and an MCAP bag of rosbag2 give a reader: message encoding ``cdr``, the
schema named ``pkg/msg/Type`` in ``ros2msg`` (``ros2idl`` for a type installed only as
``.idl``), the full concatenated definition (:func:`flapper_ros.bag.definitions.
message_definition`).  The Foxglove app decodes the messages from that text alone, so no
message is re-encoded on the way.
"""

from __future__ import annotations

from dataclasses import dataclass

from flapper_ros.bag.definitions import message_definition

# Schema encodings a Foxglove client decodes CDR with (rosbag2's, for ROS 2 types).
SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')


@dataclass(frozen=True)
class ChannelSpec:
    """
    What a Foxglove ``advertise`` says of one topic.

    :param topic: the ROS topic, e.g. ``/joint_states``.
    :param type_name: its ROS 2 type, ``pkg/msg/Type``; also the schema's name.
    :param schema_encoding: ``ros2msg`` or ``ros2idl``.
    :param schema: the full definition text (the type's, then every dependency's).
    """

    topic: str
    type_name: str
    schema_encoding: str
    schema: str
    message_encoding: str = 'cdr'


def channel_spec(topic: str, type_name: str) -> ChannelSpec | None:
    """
    Return the channel of ``topic`` of type ``type_name``, or None if its definition is unknown.

    None when the type's ``.msg`` (or ``.idl``) files are not installed here, or the name is
    not a ROS 2 type name: a client could not decode such a topic.
    """
    encoding, text = message_definition(type_name)
    if encoding not in SCHEMA_ENCODINGS or not text:
        return None
    return ChannelSpec(topic=topic, type_name=type_name, schema_encoding=encoding, schema=text)
