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
rosbag2-compatible MCAP bags: write, repair and read them without rclpy.

- :mod:`.format`: metadata.yaml v9, QoS YAML, naming (what a Jazzy bag holds).
- :mod:`.definitions`: the ``ros2msg`` schema text, from the installed ``.msg`` files.
- :mod:`.writer`: :class:`BagWriter`, through ``mcap.writer.Writer``.
- :mod:`.repair`: finish ``.mcap`` files whose writer died; :func:`repair_bag` for a bag.
- :mod:`.reader`: decoded messages from a bag directory or an ``.mcap`` file.
"""

from flapper_ros.bag.format import BagError, BagMetadata, TopicInfo
from flapper_ros.bag.writer import BagWriter

__all__ = ['BagError', 'BagMetadata', 'BagWriter', 'TopicInfo']
