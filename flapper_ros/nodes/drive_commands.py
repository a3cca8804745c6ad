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
The sim's ``~/joint_commands`` input: ``sensor_msgs/JointState`` commands of the ``drive``.

The convention of ``topic_based_ros2_control`` and Isaac Sim: a ``JointState`` whose
``name`` lists the joints commanded, ``position`` [m] and, where given, ``velocity`` [m/s]
in the same order; ``header.stamp`` the simulated time (``/clock``) the drive is to be there
(zero: on arrival).  Only the ``drive`` joint is read; other names are ignored.  The physics
of following them is :mod:`flapper_ros.core.commanded`; this module only parses, queues and
hands them to the node (which converts the stamp into the stepper's time), and logs
refusals at most once a second.

The commands reach the stepper under the node's lock, which the pacing thread holds while
it steps: a callback that waited for it would take one command per tick, 50 a second when
the sim is behind, fewer than a controller sends.  So each is queued, the queue drained at
once if the lock is free (a paused or idle sim), else by the pacing thread before its next
steps (:meth:`DriveCommands.drain`).
"""

from __future__ import annotations

from collections import deque
import math
import threading
from typing import Any, Callable

from flapper_ros.core.sim_readings import takes_commands
from flapper_ros.core.urdf import DRIVE
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

__all__ = ['DriveCommands', 'drive_diagnostics', 'TOPIC']

TOPIC = '~/joint_commands'
# Reliable, volatile, as topic_based_ros2_control publishes; a deep queue so that a burst of
# samples ahead of time (a planned trajectory) is not cut.
QOS = QoSProfile(depth=1000)
# Refusals are logged at most once per this many wall seconds (all are counted).
LOG_PERIOD = 1.0

# Offer a command: (stamp [ns of /clock] or None, position [m], velocity [m/s] or None);
# returns None if accepted, else the reason.
Offer = Callable[[int | None, float, float | None], str | None]


class DriveCommands:
    """
    Subscribe to ``~/joint_commands`` for ``node`` and pass each ``drive`` command on.

    :param offer: called with each command (see :data:`Offer`), with ``lock`` held.
    :param lock: the node's lock (re-entrant), under which the stepper changes.
    """

    def __init__(self, node: Node, offer: Offer, lock: threading.RLock) -> None:
        self._node, self._offer, self._lock = node, offer, lock
        self.malformed = 0  # messages with a drive entry but no usable position
        self._pending: deque[tuple[int | None, float, float | None]] = deque()
        self.subscription = node.create_subscription(JointState, TOPIC, self._on_command, QOS)

    def drain(self) -> None:
        """Offer every queued command, in order; call with the node's lock held."""
        pending = self._pending
        while pending:
            reason = self._offer(*pending.popleft())
            if reason is not None:
                self._refused(reason)

    def _on_command(self, msg: JointState) -> None:
        try:
            index = list(msg.name).index(DRIVE)
        except ValueError:
            return  # commands for other joints only
        if index >= len(msg.position):
            self.malformed += 1
            self._refused(f'no position for {DRIVE!r} (names {list(msg.name)!r}, '
                          f'{len(msg.position)} positions)')
            return
        velocity = float(msg.velocity[index]) if index < len(msg.velocity) else None
        if velocity is not None and math.isnan(velocity):
            velocity = None  # NaN marks "not given" in some publishers; refused if inf
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self._pending.append((ns or None, float(msg.position[index]), velocity))
        if self._lock.acquire(blocking=False):
            try:
                self.drain()
            finally:
                self._lock.release()

    def _refused(self, reason: str) -> None:
        self._node.get_logger().warning(f'{TOPIC[2:]}: command refused: {reason}',
                                        throttle_duration_sec=LOG_PERIOD)


def drive_diagnostics(stepper: Any, drive_source: str, malformed: int) -> dict[str, Any]:
    """Return the diagnostics values of the drive: its source and, commanded, the counters."""
    values: dict[str, Any] = {'drive source': drive_source}
    if takes_commands(stepper):
        path = stepper.path
        values.update({
            'drive commands accepted': path.accepted,
            'drive commands refused': path.refused + malformed,
            'drive commands late (retimed)': path.retimed,
            'drive last refusal': path.last_refusal or 'none',
            'drive holding (stale)': path.holding,
            'drive command delay [s]': float(path.delay),
        })
    return values
