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
The ``view`` node: the running graph's topics, live, in the Foxglove app.

``flapper view`` (``ros2 run flapper_ros view``, ``sim.launch.py view:=true``) serves every
topic of the graph whose type is installed over the Foxglove WebSocket protocol
(:class:`flapper_ros.live.server.LiveServer`, ``foxglove-sdk``), on ``ws://127.0.0.1:8765``
by default (``--host``, ``--port``).  Open the Foxglove app, connect to that address ("Open
connection", Foxglove WebSocket) and import the layout ``foxglove/flapper.json``.

Each message goes out as DDS delivered it, serialized (``raw=True``), with the
``ros2msg`` schema of its type: nothing is decoded or re-encoded, every topic at its own
rate (the data topics at the sim's full rate, the markers at theirs).  A topic is
subscribed in ROS only while a client subscribes to it, and kept for :data:`LINGER` seconds
after the last one leaves, so a client that reconnects over and over does not make DDS
match and unmatch each time.  The subscriptions take what publishers offer: reliable unless
one is best effort, volatile (a viewer needs no backlog) except latched topics, whose last
message (the sim's ``~/parameters``) a late client needs.  The node wakes every
:data:`GATHER_TIME` and forwards all that arrived meanwhile, not once per message: on a
loaded machine a wake-up per message (4000 a second at the sim's 1 kHz) delayed the sim's
own.

A port already taken is one line on stderr and exit 1 before anything joins the graph; a
slow client loses its own oldest messages (see :mod:`flapper_ros.live.server`).  SIGINT or
SIGTERM stop it, exit 0.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any, Callable

from flapper_ros.live.channels import channel_spec
from flapper_ros.live.server import DEFAULT_BACKLOG, DEFAULT_HOST, DEFAULT_PORT
from flapper_ros.live.server import LiveServer, ViewError
from flapper_ros.nodes.rclpy_internals import take_raw
from flapper_ros.nodes.ros_args import node_or_exit, one_line, own_args_or_exit
from flapper_ros.nodes.signals import (executor_for, init_rclpy, POLL, shut_down,
                                       stop_requested)
from flapper_ros.nodes.topics import adapted_qos, message_class, offered_qos
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.subscription import Subscription
from rclpy.validate_full_topic_name import validate_full_topic_name

NODE_NAME = 'flapper_view'
# How often the graph is searched for new and vanished topics [s].
DISCOVERY_PERIOD = 0.5
# How long a ROS subscription outlives its last client [s].
LINGER = 10.0
# Queue of each ROS subscription: a second of a 1 kHz topic; older ones are dropped by DDS,
# in this reader only, if the node falls behind.
QUEUE_DEPTH = 1000
# Publishers this deep or less that are all transient local hold a state, not a stream:
# subscribed transient local, so a client gets the last one (the sim's ~/parameters).
LATCHED_DEPTH = 10
# Pause between executor rounds [s]: what arrived meanwhile is taken in one round, so the
# view wakes 100 times a second instead of once per message (4000 at the sim's 1 kHz),
# which on a loaded machine delays the sim's own wake-ups (bench/bench_view.py).
GATHER_TIME = 0.01
# Messages taken from one topic in a row, and rounds over all topics, per callback.
TAKE_BATCH = 100
TAKE_ROUNDS = 10


class ViewNode(Node):
    """
    Forwards the graph's topics to a :class:`LiveServer` while its clients watch them.

    :param server: the running server; its ``on_demand`` is set to wake this node.
    :param topics: serve only these topics; None: every topic with a known type.
    """

    def __init__(self, server: LiveServer, topics: list[str] | None = None, *,
                 linger: float = LINGER, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._server = server
        self._linger = linger
        self._only = set(topics) if topics else None
        self._types: dict[str, str] = {}  # advertised topic -> type
        self._ignored: set[str] = set()
        self._watching: dict[str, Subscription] = {}
        self._takers: dict[str, tuple[Any, Callable[[bytes, dict], None]]] = {}
        self._unwanted_since: dict[str, float] = {}
        self.forwarded: dict[str, int] = {}
        # The server's thread only triggers this; subscriptions change in the executor's.
        self._wake = self.create_guard_condition(self._follow_demand)
        server.on_demand = self._wake.trigger
        self.create_timer(DISCOVERY_PERIOD, self._discover)
        self._discover()

    def _discover(self) -> None:
        """Advertise new topics, withdraw those without publishers, drop idle subscriptions."""
        graph = dict(self.get_topic_names_and_types())
        for topic, types in sorted(graph.items()):
            if topic in self._types or topic in self._ignored:
                continue
            if self._only is not None and topic not in self._only:
                continue
            if not self.count_publishers(topic):
                continue
            if len(types) != 1:
                self._ignore(topic, f'it has {len(types)} types ({", ".join(types)})')
                continue
            spec = channel_spec(topic, types[0])
            if spec is None or message_class(types[0]) is None:
                self._ignore(topic, f'its type {types[0]} is not installed here')
                continue
            self._types[topic] = types[0]
            self._server.advertise(spec)
            self.get_logger().info(f'serving {topic} ({types[0]})')
        for topic in sorted(self._types):
            if topic not in graph or not self.count_publishers(topic):
                self.get_logger().info(f'{topic} has no publisher any more: withdrawn')
                del self._types[topic]
                self._server.withdraw(topic)
                self._unsubscribe(topic)
        self._follow_demand()

    def _ignore(self, topic: str, reason: str) -> None:
        self._ignored.add(topic)
        self.get_logger().warning(f'not serving {topic}: {reason}')

    def _follow_demand(self) -> None:
        """Subscribe to what clients watch; unsubscribe what nobody watched for LINGER s."""
        wanted = self._server.wanted()
        now = time.monotonic()
        for topic in sorted(wanted):
            self._unwanted_since.pop(topic, None)
            if topic in self._types and topic not in self._watching:
                self._subscribe(topic, self._types[topic])
        for topic in sorted(set(self._watching) - wanted):
            since = self._unwanted_since.setdefault(topic, now)
            if now - since >= self._linger:
                self._unsubscribe(topic)

    def _subscribe(self, topic: str, type_name: str) -> None:
        message_type = message_class(type_name)
        publishers = self.get_publishers_info_by_topic(topic)
        latched = bool(publishers) and all(
            p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            and p.qos_profile.depth <= LATCHED_DEPTH for p in publishers)
        qos = adapted_qos([offered_qos(p) for p in publishers], QUEUE_DEPTH, durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE))
        self.forwarded.setdefault(topic, 0)
        # Fast DDS sends a volatile reader the history of a transient-local writer too (the
        # sim's data topics keep 10 s): a live view starts from now instead.
        since = 0 if latched else time.time_ns()
        callback: Callable[..., None] = self._on_message(topic, message_type, since)
        self._watching[topic] = self.create_subscription(
            message_type, topic, callback, qos, raw=True)
        self.get_logger().info(f'a client watches {topic}: subscribed')

    def _unsubscribe(self, topic: str) -> None:
        self._unwanted_since.pop(topic, None)
        self._takers.pop(topic, None)
        subscription = self._watching.pop(topic, None)
        if subscription is not None:
            self.destroy_subscription(subscription)
            self.get_logger().info(f'no client watches {topic}: unsubscribed')

    def _on_message(self, topic: str, message_type: Any,
                    since: int) -> Callable[[bytes, dict], None]:
        """
        Return the callback of ``topic``'s subscription.

        :param since: forward only what was sent from this wall time on [ns].
        """
        forward = self._server.forward

        def send(data: bytes, info: dict[str, Any]) -> None:
            if (info.get('source_timestamp') or since) < since:
                return
            self.forwarded[topic] += 1
            forward(topic, data, info.get('received_timestamp') or time.time_ns())

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            send(data, info)
            self._take_queued()

        self._takers[topic] = (message_type, send)
        return on_message

    def _take_queued(self) -> None:
        """Forward what is queued on every topic, without an executor round per message."""
        for _ in range(TAKE_ROUNDS):
            took = False
            for topic, (message_type, send) in list(self._takers.items()):
                for taken in take_raw(self._watching[topic], message_type, TAKE_BATCH):
                    send(*taken)
                    took = True
            if not took:
                return


def parse_arguments(argv: list[str]) -> argparse.Namespace:
    """Parse ``flapper view`` options (``argv`` without the program name, ROS args removed)."""
    parser = argparse.ArgumentParser(
        prog='flapper view', description='Serve the running ROS graph to the Foxglove app '
        '(Foxglove WebSocket protocol), e.g. the sim: open ws://HOST:PORT in the app and '
        'import the layout foxglove/flapper.json.')
    parser.add_argument('--host', default=DEFAULT_HOST,
                        help=f'address to listen on (default {DEFAULT_HOST}, this machine '
                             'only; 0.0.0.0 for every interface)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT,
                        help=f'TCP port (default {DEFAULT_PORT}, the Foxglove default; 0: any '
                             'free one, logged)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='serve only these topics (default: every topic of the graph)')
    parser.add_argument('--linger', type=float, default=LINGER, metavar='S',
                        help='keep a ROS subscription S seconds after its last client left '
                             f'(default {LINGER:g})')
    parser.add_argument('--backlog', type=int, default=DEFAULT_BACKLOG, metavar='N',
                        help='messages buffered per client before its oldest are dropped '
                             f'(default {DEFAULT_BACKLOG})')
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f'--port must be in [0, 65535], got {args.port}')
    if not args.linger >= 0.0:
        parser.error(f'--linger must be >= 0 s, got {args.linger}')
    if args.backlog < 1:
        parser.error(f'--backlog must be >= 1, got {args.backlog}')
    for topic in args.topics or ():
        try:
            validate_full_topic_name(topic)
        except Exception as err:
            parser.error(f'--topics: {topic!r} is not a full topic name ({one_line(err)})')
    return args


def main(argv: list[str] | None = None) -> int:
    """Serve until SIGINT or SIGTERM; ``argv`` excludes argv[0]."""
    argv = sys.argv if argv is None else ['flapper view', *argv]
    own = own_args_or_exit(argv, 'flapper view')
    args = parse_arguments(own[1:])
    try:
        # Bound before joining the graph: a port in use leaves ROS untouched.
        server = LiveServer(host=args.host, port=args.port, backlog=args.backlog)
    except ViewError as err:
        sys.stderr.write(f'flapper view: {err}\n')
        return 1
    init_rclpy(argv)
    node = None
    try:
        node = node_or_exit(lambda: ViewNode(server, args.topics, linger=args.linger),
                            'flapper view')
        host = f'[{args.host}]' if ':' in args.host else args.host
        node.get_logger().info(f'Foxglove WebSocket server on ws://{host}:{server.port}')
        with executor_for(node) as executor:
            while not stop_requested():
                executor.spin_once(timeout_sec=POLL)
                time.sleep(GATHER_TIME)
    finally:
        if node is not None:
            # Printed, not logged: the summary of the whole run, after its last message.
            sys.stdout.write('forwarded: ' + ', '.join(
                f'{topic} {count}' for topic, count in sorted(node.forwarded.items())) + '\n')
        server.stop()
        shut_down(node)
    return 0


if __name__ == '__main__':
    sys.exit(main())
