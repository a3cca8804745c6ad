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
- ``--clock [HZ]`` publishes ``/clock`` at HZ Hz of wall time (default 40, as ``ros2 bag
  play --clock``) with the bag's receive time, advancing with the replay; the bag's own
  ``/clock`` is then not replayed.  Without it the recorded ``/clock`` (the simulator's time)
  is replayed like any topic.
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
import importlib
from pathlib import Path
import sys
import threading
import time
from typing import Any

from flapper_ros.bag import BagError
from flapper_ros.bag.format import load_qos_profiles
from flapper_ros.bag.reader import bag_files, read_messages
from mcap.exceptions import McapError
from mcap.reader import make_reader
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

NODE_NAME = 'flapper_replay'
# Keep-last depth of every publisher: a 1 kHz topic bursts when the replay catches up.
DEPTH = 1000
CLOCK_RATE = 40.0
# Longest sleep of the replay thread before it checks for a stop [s].
NAP = 0.1


def recorded_topics(path: str | Path) -> dict[str, tuple[str, QoSProfile]]:
    """
    Return ``{topic: (type, publisher QoS)}`` from the summaries of a bag's files.

    :raises BagError: if a file cannot be read or has no summary.
    """
    topics: dict[str, tuple[str, QoSProfile]] = {}
    for file in bag_files(path):
        try:
            with open(file, 'rb') as handle:
                summary = make_reader(handle).get_summary()
        except (OSError, McapError) as err:
            raise BagError(f'{file} cannot be read as MCAP: {err}') from err
        if summary is None:
            raise BagError(f'{file} has no summary: run `flapper bag repair` on it first')
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            offered = load_qos_profiles(channel.metadata.get('offered_qos_profiles'))
            topics.setdefault(channel.topic, (schema.name if schema else '',
                                              publisher_qos(offered)))
    return topics


def publisher_qos(offered: list[dict[str, Any]]) -> QoSProfile:
    """Return the QoS to publish with, from the recorded publishers' (v9 YAML form)."""
    first = offered[0] if offered else {}
    reliability = (ReliabilityPolicy.BEST_EFFORT if first.get('reliability') == 'best_effort'
                   else ReliabilityPolicy.RELIABLE)
    durability = (DurabilityPolicy.TRANSIENT_LOCAL
                  if first.get('durability') == 'transient_local'
                  else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=reliability,
                      durability=durability)


def message_class(type_name: str) -> type | None:
    """Return the installed message class of ``pkg/msg/Type``, or None."""
    try:
        package, namespace, name = type_name.split('/')
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ValueError, ImportError, AttributeError):
        return None


class ReplayNode(Node):
    """
    Publish a bag's messages with their recorded timing, from a thread of its own.

    :param bag: a bag directory or an ``.mcap`` file.
    :param rate: replay speed; 2 plays twice as fast.
    :param loop: start over after the last message.
    :param clock_rate: publish ``/clock`` at this many Hz (None: replay the bag's ``/clock``).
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
            raise ValueError(f'rate must be finite and > 0, got {rate!r}')
        self._bag = bag
        self._rate = rate
        self._loop = loop
        self._delay = delay
        self._wait_for_subscribers = wait_for_subscribers
        recorded = recorded_topics(bag)
        wanted = set(recorded) if topics is None else set(topics)
        if clock_rate is not None:
            wanted.discard('/clock')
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
        # Bag time (ns, receive time) at wall time _wall0 (monotonic s); for /clock.
        self._bag0: int | None = None
        self._wall0 = 0.0
        self._clock_pub = None
        if clock_rate is not None:
            self._clock_pub = self.create_publisher(Clock, '/clock', 10)
            self.create_timer(1.0 / clock_rate, self._publish_clock)
        self.published = 0
        self.error: str | None = None
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='replay', daemon=True)
        self._thread.start()

    def destroy_node(self) -> None:
        self._stop.set()
        self._thread.join()
        super().destroy_node()

    def _publish_clock(self) -> None:
        if self._bag0 is None or self._clock_pub is None:
            return
        now = self._bag0 + round((time.monotonic() - self._wall0) * self._rate * 1e9)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(now, 1_000_000_000)
        self._clock_pub.publish(msg)

    def _run(self) -> None:
        try:
            self._wait()
            while not self._stop.is_set():
                self._play_once()
                if not self._loop:
                    break
        except BagError as err:
            self.error = str(err)
            self.get_logger().error(f'replay stopped: {err}')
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
        for message in read_messages(self._bag, list(publishers), decode=False):
            if first is None:
                first = message.log_time
                self._wall0, self._bag0 = time.monotonic(), first
            due = self._wall0 + (message.log_time - first) * 1e-9 / self._rate
            while (delay := due - time.monotonic()) > 0.0:
                if stop.wait(min(delay, NAP)):
                    return
            if stop.is_set():
                return
            publishers[message.topic].publish(message.data)
            self.published += 1


def main(argv: list[str] | None = None) -> int:
    """Replay until the bag is played through, or SIGINT or SIGTERM; ``argv`` excludes argv[0]."""
    argv = sys.argv if argv is None else ['flapper replay', *argv]
    parser = argparse.ArgumentParser(
        prog='replay', description='Republish the messages of a bag with their original '
        'timing (no rosbag2 needed).')
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='speed factor (default 1: as recorded)')
    parser.add_argument('--loop', action='store_true', help='start over at the end')
    parser.add_argument('--clock', nargs='?', type=float, const=CLOCK_RATE, metavar='HZ',
                        help=f'publish /clock with the bag time at HZ (default {CLOCK_RATE:g})')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='replay only these')
    parser.add_argument('--delay', type=float, default=0.0, metavar='S',
                        help='wait S seconds before the first message')
    parser.add_argument('--wait-for-subscribers', action='store_true',
                        help='start once every replayed topic has a subscriber')
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    if not (args.rate > 0.0):
        parser.error(f'--rate must be > 0, got {args.rate!r}')
    if args.clock is not None and not (args.clock > 0.0):
        parser.error(f'--clock must be > 0 Hz, got {args.clock!r}')
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        try:
            node = ReplayNode(args.bag, rate=args.rate, loop=args.loop, clock_rate=args.clock,
                              topics=args.topics, delay=args.delay,
                              wait_for_subscribers=args.wait_for_subscribers)
        except BagError as err:
            rclpy.logging.get_logger(NODE_NAME).fatal(str(err))
            return 1
        while rclpy.ok() and not node.finished.is_set():
            rclpy.spin_once(node, timeout_sec=NAP)
        code = 1 if node.error else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
