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
What a Foxglove layout file names: its panels and the topics they read.

The file is a layout as the Foxglove app exports and imports it (``configById``: each
panel's configuration under ``Type!id``; ``layout``: the tree of splits whose leaves are
those ids).  :func:`layout_topics` reads the topics out of the panels this package's
layout uses (3D, Plot, Raw Messages, Diagnostics), so a test can hold them to the topics
the sim publishes.
"""

from __future__ import annotations

import json
from pathlib import Path
import re
from typing import Any

from flapper_ros.core.errors import ConfigurationError

# A message path starts with its topic, up to the first '.', '[' or '{' (a ROS topic name
# holds none of them).
_TOPIC_OF_PATH = re.compile(r'^(/[^.\[{]*)')


def load_layout(path: str | Path) -> dict[str, Any]:
    """Read a layout file; raise ConfigurationError if it is not one (JSON with both parts)."""
    with open(path, encoding='utf-8') as handle:
        layout = json.load(handle)
    if not isinstance(layout, dict) or not isinstance(layout.get('configById'), dict) \
            or 'layout' not in layout:
        raise ConfigurationError(f'{path}: not a Foxglove layout (configById and layout expected)')
    return layout


def panel_ids(node: Any) -> list[str]:
    """Return the panel ids at the leaves of a layout tree (``layout``), left to right."""
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return panel_ids(node.get('first')) + panel_ids(node.get('second'))
    return []


def topic_of_path(message_path: str) -> str:
    """Return the topic of a Foxglove message path: ``/a/b`` of ``/a/b.c[0]``."""
    found = _TOPIC_OF_PATH.match(message_path)
    if found is None:
        raise ConfigurationError(f'not a message path: {message_path!r}')
    return found.group(1)


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """Return every topic the panels of ``layout`` read."""
    topics: set[str] = set()
    for config in layout['configById'].values():
        topics.update((config.get('topics') or {}).keys())  # 3D
        topics.update(topic_of_path(p['value']) for p in config.get('paths') or ())  # Plot
        for key in ('topicPath', 'topicToRender'):  # Raw Messages, Diagnostics
            if config.get(key):
                topics.add(topic_of_path(config[key]))
    return topics
