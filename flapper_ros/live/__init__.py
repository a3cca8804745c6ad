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
The live view, without ROS: Foxglove channels for ROS topics, the WebSocket server, the layout.

- :mod:`.channels`: a :class:`~.channels.ChannelSpec` per topic (CDR with its ``ros2msg``
  schema, the text rosbag2 and MCAP use, from :mod:`flapper_ros.bag.definitions`).
- :mod:`.server`: :class:`~.server.LiveServer`, a ``foxglove-sdk`` WebSocket server that
  forwards serialized messages byte for byte and says which topics a client wants.
- :mod:`.layout`: the topics a Foxglove layout file names (``foxglove/flapper.json``).
"""
