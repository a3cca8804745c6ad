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
What the launch tests share: the skip where launch is missing, and a listener node.

The launch tests need ``launch``, ``launch_ros`` and ``launch_testing`` (a ROS install, or
the peer venv of ``shared/tools/ros2-peer.sh``) and ``flapper_ros`` installed in an ament
prefix (a sourced colcon workspace), since ``launch_ros`` finds executables and the default
parameters file through the ament index.  Elsewhere they skip and say why.
"""

from __future__ import annotations

import os
from pathlib import Path
import time
from typing import Any, Callable

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_DIR = ROOT / 'launch'


def require_launch() -> None:
    """Skip the calling test module unless launch, launch_ros and an installed package exist."""
    for module in ('launch', 'launch_ros', 'launch_testing'):
        pytest.importorskip(module, reason=f'{module} is not importable: the launch tests run '
                                           'in a ROS 2 install or the ros2-peer venv')
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        get_package_prefix('flapper_ros')
    except PackageNotFoundError:
        pytest.skip('flapper_ros is not in the ament index: build it with colcon and source '
                    'the workspace', allow_module_level=True)


class Listener:
    """A node in the test process keeping what arrives on some topics; ``close()`` it."""

    def __init__(self, topics: dict[str, type], domain: int | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile

        self.context = Context()
        if domain is None:  # in a launch test: the domain the launch runs on
            domain = int(os.environ.get('ROS_DOMAIN_ID', '0'))
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('launch_test_listener', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}
        for topic, kind in topics.items():
            self.received[topic] = []
            self.node.create_subscription(kind, topic, self.received[topic].append,
                                          QoSProfile(depth=1000))

    def spin_until(self, done: Callable[[], Any], timeout: float = 60.0) -> Any:
        deadline = time.monotonic() + timeout
        while not (result := done()):
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {done}')
            self.executor.spin_once(timeout_sec=0.05)
        return result

    def subscribed(self, node_name: str) -> bool:
        """Whether this node sees a subscription of ``node_name`` on each of its topics."""
        return all(any(info.node_name == node_name
                       for info in self.node.get_subscriptions_info_by_topic(topic))
                   for topic in self.received)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
