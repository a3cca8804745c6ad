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
What the nodes that move bags (recorder, replay) share: message classes and QoS from a bag.

- :func:`message_class`: the installed class of a type name ``pkg/msg/Type``.
- :func:`adapted_qos`: the QoS that matches every recorded or discovered publisher
  (rosbag2's adaptation), for a recorder's subscription and a replay's publisher alike.
- :func:`offered_qos`: a discovered publisher's QoS in the bag's v9 YAML form.
"""

from __future__ import annotations

import importlib
from typing import Any, TYPE_CHECKING

from flapper_ros.bag.format import qos_profile
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

if TYPE_CHECKING:
    from rclpy.topic_endpoint_info import TopicEndpointInfo


def message_class(type_name: str) -> type | None:
    """Return the installed message class of ``pkg/msg/Type``, or None if it is not."""
    try:
        package, namespace, name = type_name.split('/')
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ValueError, ImportError, AttributeError):
        return None


def adapted_qos(offered: list[dict[str, Any]], depth: int, *,
                durability: DurabilityPolicy | None = None) -> QoSProfile:
    """
    Return a keep-last QoS of ``depth`` compatible with every publisher in ``offered``.

    Reliable unless a publisher is best effort (a reliable reader would not match it);
    transient local only if every publisher is (a transient-local reader would not match a
    volatile one), as rosbag2 adapts.  ``durability`` overrides the second rule.

    :param offered: QoS profiles in the v9 YAML form (``reliability: best_effort`` ...).
    """
    reliability = (ReliabilityPolicy.BEST_EFFORT
                   if any(q.get('reliability') == 'best_effort' for q in offered)
                   else ReliabilityPolicy.RELIABLE)
    if durability is None:
        durability = (DurabilityPolicy.TRANSIENT_LOCAL
                      if offered and all(q.get('durability') == 'transient_local'
                                         for q in offered)
                      else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


def offered_qos(endpoint: TopicEndpointInfo) -> dict[str, Any]:
    """Convert a discovered publisher's QoS to rosbag2's v9 YAML form."""
    q = endpoint.qos_profile
    return qos_profile(
        history=q.history.name.lower(), depth=q.depth,
        reliability=q.reliability.name.lower(), durability=q.durability.name.lower(),
        deadline_ns=q.deadline.nanoseconds, lifespan_ns=q.lifespan.nanoseconds,
        liveliness=q.liveliness.name.lower(),
        liveliness_lease_duration_ns=q.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)
