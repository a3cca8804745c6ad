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
The ``replay`` node ``flapper_replay``: a bag's messages published again, with their timing.

``ros2 run flapper_ros replay BAG`` or ``flapper replay BAG`` (a bag directory or an ``.mcap``
file) publishes every recorded message, as the exact recorded bytes, on its topic, at its
receive time (MCAP log time, which ``ros2 bag play`` follows too) counted from the first
message and divided by ``--rate``.  No rosbag2 is needed; the message types must be
installed (a topic whose type is not is skipped, with a warning).

- Publishers take the reliability and durability the bag recorded for the topic's
  publishers (``offered_qos_profiles``), keep-last with a depth of :data:`DEPTH`.
- ``--loop`` starts over after the last message; ``--topics`` replays only those.
- ``--clock [HZ]`` publishes a ``/clock`` consistent with the stamps replayed: the bag's own
  ``/clock`` (the simulator's time) if it has one, replayed with the rest; else one derived
  from the ``header.stamp`` of the replayed messages, published when it advances, at most HZ
  times per wall second (default 40, as ``ros2 bag play --clock``).  Never the wall clock.
- It prints what it plays (files, topics with type and count, time span) and, at the end,
  one line saying how much it published.
- Every chunk's CRC is checked as it is read: a corrupt bag stops the replay with exit 1,
  naming the file and the time span of the bad chunk.  A bag that cannot be read, before or
  during the replay, is one line on stderr, ``replay: error: REASON``, as the other bag
  tools say it; unparsable ``--ros-args`` are one line too, with exit 2.
- ``--delay S`` waits S wall seconds before the first message; ``--wait-for-subscribers``
  waits until every replayed topic has a matched subscription, so that a recorder started
  before it misses nothing.

The replay runs in a thread of its own, which sleeps until each message is due and publishes
it; the executor meanwhile serves ``/clock`` and the node's services.  The node exits 0 when
the bag is played through (never with ``--loop``), on SIGINT and on SIGTERM; 1 if the bag
cannot be read.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import struct
import sys
import threading
import time
from typing import Any

from flapper_ros.bag import BagError
from flapper_ros.bag.reader import bag_files, bag_summary, read_messages
from flapper_ros.bag.scan import scan_file
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.nodes.ros_args import node_or_exit, own_args_or_exit
from flapper_ros.nodes.signals import (ignore_stop_signals, init_rclpy, shut_down,
                                       stop_requested)
from flapper_ros.nodes.topics import adapted_qos, message_class
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

NODE_NAME = 'flapper_replay'
# Keep-last depth of every publisher: a 1 kHz topic bursts when the replay catches up.
DEPTH = 1000
CLOCK_RATE = 40.0
# Longest sleep of the replay thread before it checks for a stop [s].
NAP = 0.1


# Message types whose first field is a std_msgs/Header: their stamp is at bytes 4-12.
STAMPED_TYPES = frozenset({
    'sensor_msgs/msg/JointState', 'geometry_msgs/msg/WrenchStamped',
    'diagnostic_msgs/msg/DiagnosticArray', 'visualization_msgs/msg/Marker'})
_STAMP = struct.Struct('<iI')


def recorded_topics(path: str | Path) -> dict[str, tuple[str, QoSProfile]]:
    """
    Return ``{topic: (type, publisher QoS)}`` from the summaries of a bag's files.

    :raises BagError: if a file cannot be read or has no summary.
    """
    return {topic: (summary.msgtype, publisher_qos(summary.offered_qos_profiles))
            for topic, summary in bag_summary(path).items()}


def publisher_qos(offered: list[dict[str, Any]]) -> QoSProfile:
    """Return the QoS to publish with, from the recorded publishers' (v9 YAML form)."""
    return adapted_qos(offered, DEPTH)


def header_stamp(type_name: str, data: bytes) -> int | None:
    """Return a serialized message's ``header.stamp`` in ns, if its type starts with one."""
    if type_name not in STAMPED_TYPES or len(data) < 12 or data[1] != 1:
        return None  # only little-endian CDR, which rmw writes here
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


class ReplayNode(Node):
    """
    Publish a bag's messages with their recorded timing, from a thread of its own.

    :param bag: a bag directory or an ``.mcap`` file.
    :param rate: replay speed; 2 plays twice as fast.
    :param loop: start over after the last message.
    :param clock_rate: publish a ``/clock`` from the bag (its own, or its stamps at most this
        many times per wall second); None: none besides a recorded ``/clock``.
    :param topics: replay only these (None: all).
    :param delay: wall seconds to wait before the first message.
    :param wait_for_subscribers: wait until every replayed topic has a matched subscription.
    :raises BagError: if the bag cannot be read or holds none of ``topics``.
    """

    def __init__(self, bag: str | Path, *, rate: float = 1.0, loop: bool = False,
                 clock_rate: float | None = None, topics: list[str] | None = None,
                 delay: float = 0.0, wait_for_subscribers: bool = False) -> None:
        super().__init__(NODE_NAME)
        if not (rate > 0.0 and rate < float('inf')):
            raise ConfigurationError(f'rate must be finite and > 0, got {rate!r}')
        self._bag = bag
        self._rate = rate
        self._loop = loop
        self._delay = delay
        self._wait_for_subscribers = wait_for_subscribers
        summary = bag_summary(bag)
        recorded = {t: (s.msgtype, publisher_qos(s.offered_qos_profiles))
                    for t, s in summary.items()}
        wanted = set(recorded) if topics is None else set(topics)
        # The bag's own /clock is the clock its stamps were made on: replay it.
        recorded_clock = summary.get('/clock')
        self._derive_clock = clock_rate is not None and not (
            recorded_clock is not None and recorded_clock.count)
        if clock_rate is not None and not self._derive_clock:
            wanted.add('/clock')
        missing = sorted(wanted - set(recorded))
        if missing:
            raise BagError(f'{bag} has no topic {", ".join(missing)} (it has '
                           f'{", ".join(sorted(recorded)) or "none"})')
        self._replayed = {}
        for topic in sorted(wanted):
            type_name, qos = recorded[topic]
            message_type = message_class(type_name)
            if message_type is None:
                self.get_logger().warning(f'not replaying {topic}: its type {type_name!r} is '
                                          'not installed here')
                continue
            self._replayed[topic] = self.create_publisher(message_type, topic, qos)
        if not self._replayed:
            raise BagError(f'{bag}: no topic to replay')
        self._types = {t: recorded[t][0] for t in self._replayed}
        self._clock_pub = None
        self._clock_period = 1.0 / clock_rate if clock_rate else 0.0
        self._clock_ns = -1
        self._clock_wall = -float('inf')
        if self._derive_clock:
            self._clock_pub = self.create_publisher(Clock, '/clock', 10)
        self.plan = describe(bag, {t: summary[t] for t in self._replayed},
                             'its stamps' if self._derive_clock else
                             'the recorded /clock' if clock_rate is not None else None)
        self.published = 0
        self.per_topic = dict.fromkeys(self._replayed, 0)
        self.started_wall: float | None = None
        self.error: str | None = None
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='replay', daemon=True)
        self._thread.start()

    def destroy_node(self) -> None:
        self._stop.set()
        self._thread.join()
        super().destroy_node()

    def _publish_clock(self, stamp: int, final: bool = False) -> None:
        """Publish ``stamp`` on /clock if it advances, at most at the clock rate (wall)."""
        if self._clock_pub is None:
            return
        wall = time.monotonic()
        too_soon = wall - self._clock_wall < self._clock_period
        if stamp <= self._clock_ns or (too_soon and not final):
            return
        self._clock_ns, self._clock_wall = stamp, wall
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(stamp, 1_000_000_000)
        self._clock_pub.publish(msg)

    def _run(self) -> None:
        try:
            self._wait()
            while not self._stop.is_set():
                self._play_once()
                if not self._loop:
                    break
        except BagError as err:
            # main says it, in the one line every bag tool gives, once the summary is out.
            self.error = str(err)
        except Exception:
            # Publishing fails once a signal has shut the context down: a clean stop.
            if self.context.ok():
                raise
        finally:
            self.finished.set()

    def _wait(self) -> None:
        # get_subscription_count() counts matched readers, not just announced ones.
        while self._wait_for_subscribers and not self._stop.is_set() and any(
                p.get_subscription_count() == 0 for p in self._replayed.values()):
            self._stop.wait(0.01)
        self._stop.wait(self._delay)

    def _play_once(self) -> None:
        publishers, stop = self._replayed, self._stop
        first = None
        latest = -1
        for message in read_messages(self._bag, list(publishers), decode=False):
            if first is None:
                first = message.log_time
                wall0 = time.monotonic()
                if self.started_wall is None:
                    self.started_wall = wall0
            due = wall0 + (message.log_time - first) * 1e-9 / self._rate
            while (delay := due - time.monotonic()) > 0.0:
                if stop.wait(min(delay, NAP)):
                    return
            if stop.is_set():
                return
            publishers[message.topic].publish(message.data)
            self.published += 1
            self.per_topic[message.topic] += 1
            if self._clock_pub is not None:
                stamp = header_stamp(self._types[message.topic], message.data)
                if stamp is not None:
                    latest = max(latest, stamp)
                    self._publish_clock(latest)
        if self._clock_pub is not None and latest >= 0:
            self._publish_clock(latest, final=True)


def describe(bag: str | Path, topics: dict[str, Any], clock: str | None) -> str:
    """Say what a replay plays: files, topics (type, count) and the time span."""
    files = bag_files(bag)
    starts, ends = [], []
    for file in files:
        stats = scan_file(file).statistics
        if stats is not None and stats.message_count:
            starts.append(stats.message_start_time)
            ends.append(stats.message_end_time)
    span = (max(ends) - min(starts)) * 1e-9 if starts else 0.0
    lines = [f'replaying {", ".join(str(f) for f in files)}',
             f'  span {span:.3f} s of receive time'
             + (f', from {min(starts) * 1e-9:.9f} s since the epoch' if starts else '')]
    lines += [f'  {topic} ({summary.msgtype}): {summary.count} messages'
              for topic, summary in sorted(topics.items())]
    if clock:
        lines.append(f'  /clock: from {clock}')
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    """Replay until the bag is played through, or SIGINT or SIGTERM; ``argv`` excludes argv[0]."""
    prog = 'replay' if argv is None else 'flapper replay'
    argv = sys.argv if argv is None else [prog, *argv]
    parser = argparse.ArgumentParser(
        prog=prog, description='Republish the messages of a bag with their original '
        'timing (no rosbag2 needed).')
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='speed factor (default 1: as recorded)')
    parser.add_argument('--loop', action='store_true', help='start over at the end')
    parser.add_argument('--clock', nargs='?', type=float, const=CLOCK_RATE, metavar='HZ',
                        help='publish /clock: the recorded one, else from the replayed '
                             f'stamps at most HZ times a second (default {CLOCK_RATE:g})')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='replay only these')
    parser.add_argument('--delay', type=float, default=0.0, metavar='S',
                        help='wait S seconds before the first message')
    parser.add_argument('--wait-for-subscribers', action='store_true',
                        help='start once every replayed topic has a subscriber')
    own = own_args_or_exit(argv, prog)
    args = parser.parse_args(own[1:])
    problem = ''
    if not (args.rate > 0.0 and math.isfinite(args.rate)):
        problem = f'--rate must be finite and > 0, got {args.rate!r}'
    elif args.clock is not None and not (args.clock > 0.0 and math.isfinite(args.clock)):
        problem = f'--clock must be finite and > 0 Hz, got {args.clock!r}'
    elif not (args.delay >= 0.0 and math.isfinite(args.delay)):
        problem = f'--delay must be finite and >= 0 s, got {args.delay!r}'
    if problem:
        # One line, as every command's usage errors (exit 2).
        sys.stderr.write(f'{parser.prog}: error: {problem}\n')
        return 2
    init_rclpy(argv)
    node = None
    code = 0
    try:
        try:
            node = node_or_exit(lambda: ReplayNode(
                args.bag, rate=args.rate, loop=args.loop, clock_rate=args.clock,
                topics=args.topics, delay=args.delay,
                wait_for_subscribers=args.wait_for_subscribers), prog)
        except BagError as err:
            # A bag that cannot be replayed: one line, as the other bag tools say it (exit 1).
            sys.stderr.write(f'{prog}: error: {err}\n')
            return 1
        sys.stdout.write(node.plan)
        sys.stdout.flush()
        while not stop_requested() and not node.finished.is_set():
            rclpy.spin_once(node, timeout_sec=NAP)
        code = 1 if node.error else 0
    finally:
        ignore_stop_signals()
        if node is not None:
            wall = (time.monotonic() - node.started_wall) if node.started_wall else 0.0
            sys.stdout.write(f'replayed {node.published} messages on '
                             f'{sum(1 for n in node.per_topic.values() if n)} topics in '
                             f'{wall:.3f} s wall' + ('; stopped' if node.error else '') + '\n')
            sys.stdout.flush()
            if node.error:
                sys.stderr.write(f'{prog}: error: {node.error}\n')
        shut_down(node)
    return code


if __name__ == '__main__':
    sys.exit(main())
