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
The sim's start hold: simulated time stays at 0 until given subscribers are matched.

The data topics are volatile (a stream, as ROS streams sensor data and ``/clock``): a reader
gets what is published after DDS matched it, nothing from before.  A recording that must
start at the first step therefore needs the publisher to wait for it, whichever process
started first and however long discovery takes.  ``flapper sim --wait-for /joint_states
/flapper_sim/thrust:2 ...`` holds: no step, no message of the state, no diagnostics, until
each topic's publisher has that many subscriptions matched (DDS's own count of matched
readers, ``Publisher.get_subscription_count``, not the graph's, which shows a subscription
before it is matched), then publishes the state at time 0 and runs (or stays paused, with
``--paused``, until resumed).  Any subscriber counts; ``--wait-for-node NAME`` waits for that
node's in particular (a recorder's, where other readers such as ``robot_state_publisher`` or
RViz may be matched first): until the graph shows a subscription of ``NAME`` on each topic
and the matched count is at least the number of subscriptions the graph shows there.  The
latched ``~/parameters`` goes out at once, as always.  The count is taken on the publisher's
side, and DDS may match the reader's side later: the reliable protocol's repair usually
brings it the first messages from the writer's history (20 of 20 runs of
``bench/bench_start_hold.py`` started at step 0 with nothing lost), but not always (a
recorder under load once lost the first 5 of a 1 kHz stream).  So when the node waited for
is a flapper recorder (it publishes on :data:`~flapper_ros.nodes.flow_control.PROGRESS_TOPIC`),
the hold also waits until its progress lists the topic, which it does once its own
subscription has matched this publisher (a topic with other publishers too excepted: the
recorder lists only a lone publisher's).

After ``--wait-timeout`` seconds (default :data:`WAIT_TIMEOUT`; 0 waits for ever) without
the matches, :class:`StartTimeout` says which topics it waited for and how many of their
subscribers were matched; the sim then exits with status 1.
"""

from __future__ import annotations

import time
from typing import Callable

from flapper_ros.core.errors import ConfigurationError, FlapperError
from flapper_ros.nodes.flow_control import PROGRESS_TOPIC
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher

# Default longest hold [wall s]: discovery on a loaded machine takes seconds, not minutes.
WAIT_TIMEOUT = 60.0
# How often the matched counts are looked at while holding [wall s].
POLL = 0.02


class StartHoldError(ConfigurationError):
    """A ``--wait-for`` entry is malformed or names a topic the sim does not publish."""


class StartTimeout(FlapperError, RuntimeError):
    """The subscribers waited for were not matched in time; the message says which."""


def parse_wait_for(entries: list[str]) -> dict[str, int]:
    """
    Return ``{topic: subscribers}`` from ``TOPIC`` or ``TOPIC:COUNT`` entries (count 1).

    :raises StartHoldError: for an empty topic or a count that is not an integer >= 1.
    """
    wanted: dict[str, int] = {}
    for entry in entries:
        topic, colon, count = entry.rpartition(':') if ':' in entry else (entry, '', '1')
        if not topic or not count.isdigit() or int(count) < 1:
            raise StartHoldError(f'--wait-for takes TOPIC or TOPIC:COUNT (COUNT an integer '
                                 f'>= 1), got {entry!r}')
        wanted[topic] = max(wanted.get(topic, 0), int(count))
    return wanted


class StartHold:
    """
    Hold a node's start until each wanted topic's publisher has its subscribers matched.

    :param node: the node whose publishers are watched; the poll is its timer.
    :param publishers: returns the node's publishers now, by resolved topic name.
    :param wanted: ``{topic: subscribers}``, topics as given (relative, ``~/`` or absolute).
    :param timeout: longest hold [wall s] from the first poll; 0: for ever.
    :param release: called once, in the executor's thread, when every count is reached.
    :param subscriber: the name of a node whose subscriptions must be among those matched;
        None: any.
    :param reported: returns the topics a recorder (by full name) last said it has matched,
        None if it said nothing yet (``RecorderGate.reported`` of
        :mod:`~flapper_ros.nodes.flow_control`).
    :raises StartHoldError: if a wanted topic is not one of ``publishers()``.
    """

    def __init__(self, node: Node, publishers: Callable[[], dict[str, Publisher]],
                 wanted: dict[str, int], timeout: float, release: Callable[[], None],
                 subscriber: str | None = None,
                 reported: Callable[[str], set[str] | None] | None = None) -> None:
        self._node, self._publishers, self._release = node, publishers, release
        self._reported = reported
        self._timeout = timeout
        self._subscriber = subscriber.lstrip('/') if subscriber else None
        offered = publishers()
        self.wanted: dict[str, int] = {}
        for topic, count in wanted.items():
            name = node.resolve_topic_name(topic)
            if name not in offered:
                raise StartHoldError(f'--wait-for {topic}: {node.get_name()} does not publish '
                                     f'{name}; it publishes {", ".join(sorted(offered))}')
            self.wanted[name] = count
        self.holding = bool(self.wanted)
        self._since: float | None = None
        self._timer = None
        if self.holding:
            node.get_logger().info(f'holding time at 0 until matched: {self.status()}')
            self._timer = node.create_timer(POLL, self.check,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def status(self) -> str:
        """Say, per topic waited for, how many of its wanted subscribers are matched."""
        publishers = self._publishers()
        text = ', '.join(f'{topic} {_matched(publishers.get(topic))} of {self._needed(topic)}'
                         for topic in sorted(self.wanted))
        if self._subscriber is not None:
            missing = [t for t in sorted(self.wanted) if not self._subscribed(t)]
            unsaid = [t for t in sorted(self.wanted)
                      if t not in missing and not self._reader_matched(t)]
            text += f' ({self._subscriber} among them' + (
                f'; not subscribed yet to {", ".join(missing)}' if missing else '') + (
                f'; has not said it matched {", ".join(unsaid)}' if unsaid else '') + ')'
        return text

    def _subscribed(self, topic: str) -> bool:
        """Whether the graph shows a subscription of the node waited for on ``topic``."""
        return self._among(self._node.get_subscriptions_info_by_topic(topic))

    def _among(self, endpoints: list) -> bool:
        """Whether the node waited for owns one of ``endpoints`` (the graph's infos)."""
        return any(f'{info.node_namespace.rstrip("/")}/{info.node_name}'.lstrip('/')
                   == self._subscriber for info in endpoints)

    def _needed(self, topic: str) -> int:
        """Return the matches ``topic`` needs: its count, or all the graph shows if more."""
        count = self.wanted[topic]
        if self._subscriber is None:
            return count
        return max(count, len(self._node.get_subscriptions_info_by_topic(topic)))

    def _reader_matched(self, topic: str) -> bool:
        """Whether the recorder waited for says it has matched ``topic`` (true if it cannot)."""
        if self._reported is None or self._node.count_publishers(topic) != 1:
            return True
        topics = self._reported(f'/{self._subscriber}')
        if topics is not None:
            return topic in topics
        return not self._among(self._node.get_publishers_info_by_topic(PROGRESS_TOPIC))

    def _ready(self, topic: str, publisher: Publisher | None) -> bool:
        if self._subscriber is not None and not (self._subscribed(topic)
                                                 and self._reader_matched(topic)):
            return False
        return _matched(publisher) >= self._needed(topic)

    def check(self) -> None:
        """
        Release the hold if every count is reached.

        :raises StartTimeout: once ``timeout`` has passed since the first check without.
        """
        if not self.holding:
            return
        now = time.monotonic()
        if self._since is None:
            self._since = now
        publishers = self._publishers()
        if all(self._ready(topic, publishers.get(topic)) for topic in self.wanted):
            self.holding = False
            if self._timer is not None:
                self._node.destroy_timer(self._timer)
            self._node.get_logger().info(f'subscribers matched ({self.status()}): starting')
            self._release()
        elif self._timeout > 0.0 and now - self._since > self._timeout:
            raise StartTimeout(f'gave up after {self._timeout:g} s waiting for the '
                               f'subscribers of --wait-for: {self.status()} matched '
                               '(--wait-timeout 0 waits for ever)')


def _matched(publisher: Publisher | None) -> int:
    return 0 if publisher is None else publisher.get_subscription_count()
