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
Count a bag's messages with every reader there is, for tests that need them all to agree.

mcap's own reader, rosbags' ``rosbag2.Reader`` on the directory, rosbags' ``AnyReader``
(decoding every message with types built only from the bag's schemas), our reader, and the
counts in metadata.yaml.
"""

from __future__ import annotations

from pathlib import Path

from flapper_ros.bag.format import read_metadata_yaml
from flapper_ros.bag.reader import topic_counts
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader


def readers_agree(path: Path) -> dict[str, int]:
    """Count with mcap, rosbags Reader, AnyReader (decoding) and our reader; all must agree."""
    metadata = read_metadata_yaml(path)
    mcap_counts: dict[str, int] = {}
    for file in metadata.files:
        with open(path / file.path, 'rb') as handle:
            for _, channel, _ in make_reader(handle).iter_messages():
                mcap_counts[channel.topic] = mcap_counts.get(channel.topic, 0) + 1
    rosbags_counts: dict[str, int] = {}
    with Reader(path) as reader:  # it drops a topic whose yaml and channel QoS differ
        for connection, _, _ in reader.messages():
            rosbags_counts[connection.topic] = rosbags_counts.get(connection.topic, 0) + 1
    any_counts: dict[str, int] = {}
    with AnyReader([path]) as reader:  # types only from the bag's schemas
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            any_counts[connection.topic] = any_counts.get(connection.topic, 0) + 1
    ours = topic_counts(path)
    listed = {t: n for t, n in metadata.message_counts.items() if n}
    assert mcap_counts == rosbags_counts == any_counts == ours == listed
    return ours
