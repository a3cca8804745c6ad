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
Flow control between the simulator run unpaced and the recorders beside it: nothing outrun.

A recorder (``flapper record``) tells on :data:`PROGRESS_TOPIC` how far it has taken each
topic's messages off its queues: per topic, the publication sequence number of the last one
(counted only while the topic has one publisher, whose numbers then count its publishes
from 1), and the depth of its queues.  The simulator, unpaced (``real_time_factor`` 0),
counts what it publishes on each topic and never goes more than half a queue ahead of any
recorder's last word (:class:`RecorderGate`): half of the smaller of its own history and the
recorder's queue, since a reliable keep-last writer drops its oldest unacknowledged message
once its history is full, and so does a reader's queue.  Paced, it does not wait: real time
comes first, and a recorder that falls behind reports its losses.

Never a deadlock: a recorder that leaves (its progress publisher gone from the graph) is no
longer waited for at once; one that says nothing new for :data:`STALL_TIMEOUT` while the
simulator waits for it (killed, or stopped) is dropped, logged, until it speaks again.  Only
topics a recorder has reported are waited for, so one that never receives a topic (it does
not record it, or has not matched it yet) holds nothing back.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any, Callable, Iterable

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile

# One topic for every recorder: each message names its recorder (the node's full name).
PROGRESS_TOPIC = '/flapper_recorder/progress'
# Reliable and volatile; only the latest word of each recorder matters.
PROGRESS_QOS = QoSProfile(depth=10)
# The key of the recorder's queue depth among the topics (which start with '/').
DEPTH_KEY = 'queue_depth'
# How long a recorder may say nothing new while the simulator waits for it [wall s].
STALL_TIMEOUT = 5.0
# How often a waiting simulator looks again without news (the stall, a recorder gone) [s].
WAIT_POLL = 0.05


def progress_message(name: str, depth: int, taken: Iterable[tuple[str, int]]
                     ) -> DiagnosticStatus:
    """
    Return a recorder's progress: the last sequence number taken per topic.

    :param name: the recorder's fully qualified node name.
    :param depth: its subscriptions' queue depth.
    :param taken: ``(topic, sequence number)`` pairs.
    """
    values = [KeyValue(key=DEPTH_KEY, value=str(depth))]
    values.extend(KeyValue(key=topic, value=str(sequence)) for topic, sequence in taken)
    return DiagnosticStatus(level=DiagnosticStatus.OK, name=name, message='recording',
                            values=values)


@dataclass(frozen=True)
class Progress:
    """What a recorder last said: its queue depth, and the sequence taken per topic."""

    depth: int
    taken: dict[str, int]
    # When (monotonic s) it last said something new.
    changed_at: float


def parse_progress(message: DiagnosticStatus) -> tuple[int, dict[str, int]]:
    """
    Return ``(depth, {topic: sequence})`` from a progress message.

    :raises ValueError: for a value that is not an integer.
    """
    depth = 0
    taken: dict[str, int] = {}
    for pair in message.values:
        if pair.key == DEPTH_KEY:
            depth = int(pair.value)
        elif pair.key.startswith('/'):
            taken[pair.key] = int(pair.value)
    return depth, taken


class RecorderGate:
    """
    How many more sets of messages the unpaced simulator may publish without outrunning.

    The simulator counts each publish (:meth:`count`); :meth:`steps` bounds the steps of a
    tick.  Progress arrives in the executor's thread and the counting and bounding happen
    in the pacing thread: each recorder's progress is replaced whole, never changed.

    :param node: the simulator node (the subscription, the log, the graph).
    :param wake: called (executor's thread) when news arrives while the simulator waits.
    """

    def __init__(self, node: Node, wake: Callable[[], None]) -> None:
        self._node = node
        self._wake = wake
        self._recorders: dict[str, Progress] = {}
        # Recorders no longer waited for (stalled), with the progress they had then.
        self._dropped: dict[str, dict[str, int]] = {}
        self._sent: dict[Publisher, int] = {}
        self._topics: dict[Publisher, tuple[str, int]] = {}
        self._waiting_since: float | None = None
        self._subscription = node.create_subscription(
            DiagnosticStatus, PROGRESS_TOPIC, self._on_progress, PROGRESS_QOS)

    def reported(self, name: str) -> set[str] | None:
        """Return the topics recorder ``name`` last said it has matched; None: it said nothing."""
        progress = self._recorders.get(name)
        if progress is not None:
            return set(progress.taken)
        dropped = self._dropped.get(name)
        return None if dropped is None else set(dropped)

    @property
    def waiting(self) -> bool:
        """Say whether the simulator is waiting for a recorder."""
        return self._waiting_since is not None

    def count(self, published: Iterable[tuple[Publisher, Any]]) -> None:
        """Count the messages of ``(publisher, message)`` pairs just published."""
        sent = self._sent
        for publisher, _ in published:
            sent[publisher] = sent.get(publisher, 0) + 1

    def count_one(self, publisher: Publisher) -> None:
        """Count one message just published by ``publisher``."""
        self._sent[publisher] = self._sent.get(publisher, 0) + 1

    def forget(self, publisher: Publisher) -> None:
        """Stop counting a publisher about to be destroyed (a new one counts from 1)."""
        self._sent.pop(publisher, None)
        self._topics.pop(publisher, None)

    def steps(self, due: int, to_next: int, every: int) -> int:
        """
        Return how many of the ``due`` steps may be taken now; 0 while waiting for a recorder.

        :param due: the steps the pacer allows.
        :param to_next: steps until the next set of messages.
        :param every: steps between two sets.
        """
        now = time.monotonic()
        headroom = self._headroom(now)
        if headroom is None or headroom > 0:
            self._waiting_since = None
            if headroom is None:
                return due
            return min(due, to_next + (headroom - 1) * every)
        if self._waiting_since is None:
            self._waiting_since = now
        return 0

    def _headroom(self, now: float) -> int | None:
        """Return the sets of messages that fit in every window; None: no recorder to wait for."""
        recorders = self._recorders
        if not recorders:
            return None
        if self._waiting_since is not None:
            self._drop_departed(now)
        headroom: int | None = None
        for name, progress in list(recorders.items()):
            room = self._room(progress)
            if room is None:
                continue
            if room <= 0 and self._waiting_since is not None and (
                    now - max(progress.changed_at, self._waiting_since) > STALL_TIMEOUT):
                self._drop(name, progress, f'said nothing new for {STALL_TIMEOUT:g} s while '
                           'the simulator waited for it')
                continue
            headroom = room if headroom is None else min(headroom, room)
        return headroom

    def _room(self, progress: Progress) -> int | None:
        room: int | None = None
        for publisher, sent in list(self._sent.items()):
            topic, depth = self._topic(publisher)
            taken = progress.taken.get(topic)
            if taken is None:
                continue
            window = max(1, min(depth, progress.depth or depth) // 2)
            if taken == 0 and sent > window:
                continue  # joined a run under way: held once it has taken its first message
            left = taken + window - sent
            room = left if room is None else min(room, left)
        return room

    def _topic(self, publisher: Publisher) -> tuple[str, int]:
        known = self._topics.get(publisher)
        if known is None:
            known = self._topics[publisher] = (publisher.topic_name,
                                               publisher.qos_profile.depth)
        return known

    def _drop(self, name: str, progress: Progress, reason: str) -> None:
        self._recorders.pop(name, None)
        self._dropped[name] = progress.taken
        self._node.get_logger().warning(
            f'recorder {name} {reason}: no longer waiting for it (what it misses from now on '
            'is its loss, which it reports)')

    def _drop_departed(self, now: float) -> None:
        """Forget the recorders whose progress publisher has left the graph."""
        if self._subscription.get_publisher_count() >= len(self._recorders):
            return
        present = {_full_name(info.node_namespace, info.node_name)
                   for info in self._node.get_publishers_info_by_topic(PROGRESS_TOPIC)}
        for name in [n for n in self._recorders if n not in present]:
            self._recorders.pop(name, None)
            self._node.get_logger().info(f'recorder {name} has gone: no longer waiting for it')

    def _on_progress(self, message: DiagnosticStatus) -> None:
        try:
            depth, taken = parse_progress(message)
        except ValueError:
            self._node.get_logger().warning(
                f'ignoring a malformed progress message from {message.name!r} on '
                f'{PROGRESS_TOPIC}', throttle_duration_sec=5.0)
            return
        name = message.name
        now = time.monotonic()
        old = self._recorders.get(name)
        if old is None:
            dropped = self._dropped.get(name)
            if dropped is not None and dropped == taken:
                return  # still stalled: the same word again
            self._dropped.pop(name, None)
            self._node.get_logger().info(f'recorder {name} is recording: unpaced, the '
                                         'simulator never outruns it')
        elif old.taken == taken and old.depth == depth:
            return
        self._recorders[name] = Progress(depth, taken, now)
        if self._waiting_since is not None:
            self._wake()


def _full_name(namespace: str, name: str) -> str:
    return f'{namespace.rstrip("/")}/{name}'
