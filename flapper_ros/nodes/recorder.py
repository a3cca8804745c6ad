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

# Size: one node, whose subscriptions, takes, drain after a stop, loss counts and progress
# reports share its queues' state (the options and the snapshot are their own modules).

"""
The ``recorder`` node: topics into a rosbag2-compatible MCAP bag, nothing lost.

``ros2 run flapper_ros recorder`` or ``flapper record`` records the simulator's topics (or the
ones given, or all of them) into ``NAME/NAME_0.mcap`` plus ``metadata.yaml``, as
``ros2 bag record -s mcap`` would.  Messages are taken serialized (``raw=True``) and stored
byte for byte, stamped with their receive time.  The simulator's latched ``~/parameters``
(every parameter, stamped with the simulated time from which it applies) is recorded by
default; the parameters of the recorded node are also fetched once and stored as a snapshot.
SIGINT (once or more) or SIGTERM finalize the bag and exit 0.

Nothing lost from the start: a topic whose type is known (the simulator's defaults, or
``--topics /topic:pkg/msg/Type``) is subscribed when the recorder starts, before any
publisher exists, so it records every message published after DDS matched it with the
publisher; other topics (and ``--all``) are subscribed when discovered.  The simulator's
data topics are volatile (nothing is replayed to a late reader), so a recording from the
first step runs the sim with ``--wait-for`` those topics ``--wait-for-node
flapper_recorder``: it holds time at 0 until this node's subscriptions are matched
(``sim_record.launch.py`` and ``flapper demo`` do).  A
publisher found already running has sent messages before; the first sequence number seen
per topic goes into metadata.yaml (``custom_data``: ``flapper_ros.first_sequence``), which
is not counted as a loss.

Nothing lost meanwhile: every subscription is reliable (unless a publisher is best effort)
and 10000 deep; its queue is drained every round; each lone publisher's sequence numbers and
DDS's ``message_lost`` events count any loss, which is logged and stored in metadata.yaml
(``custom_data``: ``flapper_ros.received``, ``flapper_ros.lost``).

Little lost on a crash: a chunk is written out before its oldest message has waited
``--chunk-interval`` seconds (default 1) since it arrived, so after a SIGKILL
``flapper bag repair NAME`` recovers every message received up to that long before it.
A write error (disk full) stops the recording, leaves a valid bag holding every message
received until then that fits (the open chunk is written in smaller pieces into the room
left) and exits 1.  Bad options are a one-line error (exit 2) before anything is created.

The options and their checks are in :mod:`~flapper_ros.nodes.recorder_options`, the stored
parameters in :mod:`~flapper_ros.nodes.parameter_snapshot`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticStatus
from flapper_ros.bag import BagError, BagWriter, TopicInfo
from flapper_ros.bag.definitions import type_hash
from flapper_ros.nodes.dds_profile import use_reader_profile
from flapper_ros.nodes.flow_control import progress_message, PROGRESS_QOS, PROGRESS_TOPIC
from flapper_ros.nodes.parameter_snapshot import ParameterSnapshot
from flapper_ros.nodes.rclpy_internals import take_raw
from flapper_ros.nodes.recorder_options import (check_bag_path, check_bytes, check_node,
                                                check_queue_depth, check_seconds,
                                                check_topics, KNOWN_TYPES, MAX_QUEUE_DEPTH,
                                                OptionError, parse_args, RECORDER_PARAMETERS,
                                                Settings)
from flapper_ros.nodes.ros_args import node_or_exit, own_args_or_exit
from flapper_ros.nodes.signals import executor_for, first_stop_time, init_rclpy, shut_down
from flapper_ros.nodes.topics import adapted_qos, message_class, offered_qos
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

NODE_NAME = 'flapper_recorder'
# Topics the simulator latches (transient local, depth 1: state, not a stream): subscribed so
# at start, the recorder also gets the value in force when DDS matched it.  A volatile
# publisher found on one (not the simulator) gets a volatile subscription instead, which
# matches both kinds.  The data topics are volatile: what the sim publishes before DDS has
# matched the recorder is not resent, so a recording from the first step starts the sim
# with ``--wait-for`` (it holds time at 0 until the recorder's subscriptions are matched).
DURABLE = ('/flapper_sim/parameters',)
# How often the ROS graph is searched for the topics to record (rosbag2 uses 100 ms too).
DISCOVERY_PERIOD = 0.1
# Messages taken from one topic's queue in a row, and rounds over all topics, per callback:
# bounds how far the file order strays from the receive order, and how long timers wait.
TAKE_BATCH = 100
TAKE_ROUNDS = 10
# Pause between executor rounds, so that each takes what gathered meanwhile [s]; the queues
# hold 10 s at 1 kHz, so this costs no message and saves most of the per-round overhead.
GATHER_TIME = 0.005
# Least time between two progress reports while messages come [s], unless a topic has
# moved a quarter of the queue since the last; the discovery timer says the rest.  Each
# report wakes the simulator's executor, about a millisecond of its CPU on this machine:
# a report whenever the queues were empty (50-65 a second beside the unpaced sim) cost it
# a fifth of its CPU.  A simulator waits only once a whole window (half a queue) is
# unreported, so a report every quarter queue never holds it back.
PROGRESS_PERIOD = 0.1
# Longest the executor waits for a round while messages come [s]: the discovery timer's
# period is 0.1 s, the chunk timer's a quarter of --chunk-interval.
EXECUTOR_PERIOD = 0.05
# After a stop request, what was queued before it is taken for at most this long (a full
# queue on every topic takes a few seconds).
DRAIN_TIMEOUT = 30.0
# After a stop request, how long a publisher the graph shows is waited for to match, and a
# matched one for its history [s].
MATCH_TIMEOUT = 4.0
# How long after matching a transient-local publisher its history may still be on the way
# [s]: a writer with nothing new to send announces its history with its periodic heartbeat,
# every 3 s in Fast DDS, and only then resends it (seen: a paused sim's ~/mean_thrust).
HISTORY_WAIT = 3.5


class Recorder(Node):
    """
    Records topics into a bag; counts what it received, wrote and lost per topic.

    :param options: command-line options (``None`` or an unset option: the ROS parameter).
    """

    def __init__(self, options: argparse.Namespace | None = None, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, default, description in RECORDER_PARAMETERS:
            try:
                self.declare_parameter(name, default, ParameterDescriptor(
                    description=description, read_only=True))
            except InvalidParameterTypeException as err:
                # A -p name:=value of the wrong type (rclpy's own message is a traceback).
                self.destroy_node()
                raise OptionError(f'parameter {name} must be of type {type(default).__name__}'
                                  f' like its default {default!r}: {err}') from None
        setting = Settings(self, options)
        # Every option is checked before anything (a subscription, the bag) is created.
        self._wanted = check_topics(setting('topics'))
        self._depth = check_queue_depth(setting('queue_depth'))
        snapshot_node = check_node(setting('snapshot_node'))
        bag_path = check_bag_path(setting('output_dir'), setting('name')
                                  or time.strftime('flapper_%Y%m%d_%H%M%S'))
        chunk_interval = check_seconds('--chunk-interval', setting('chunk_interval'),
                                       'by size only')
        max_bag_size = check_bytes(setting('max_bag_size'))
        max_bag_duration = check_seconds('--max-bag-duration', setting('max_bag_duration'))
        self.received: dict[str, int] = {}
        # Losses as DDS reports them (message_lost) and as sequence gaps show them; both see
        # a message the publisher dropped, so a topic's loss is the larger of the two.
        self._lost_events: dict[str, int] = {}
        self._lost_gaps: dict[str, int] = {}
        # Received, but not in the bag: lost with a write error, or arrived after it.
        self._unwritten: dict[str, int] = {}
        # Queued before the stop, but left there by the drain's deadline.
        self._cut: dict[str, int] = {}
        # Whether a stop was asked for (set by spin_until_stopped): takes end at it.
        self._stop_time: Callable[[], int | None] = lambda: None
        self.failed: BagError | None = None
        self._all = bool(setting('all_topics'))
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._recording: dict[str, Any] = {}  # topic -> Subscription
        self._takers: dict[str, type] = {}
        # Topics whose channel is in the bag.
        self._in_bag: set[str] = set()
        self._ignored: set[str] = set()
        self._sequences: dict[str, int] = {}
        self._first_sequence: dict[str, int] = {}
        self._types: dict[str, str] = {}
        # Topics subscribed transient local: watched for a volatile publisher.
        self._durable: set[str] = set()
        # Topic -> when (monotonic s) a publisher last matched its transient-local subscription.
        self._matched_at: dict[str, float] = {}
        self._total = 0
        self._stop_ns: int | None = None
        # How far each topic is taken, for an unpaced simulator to wait on (flow_control).
        self._progress = self.create_publisher(DiagnosticStatus, PROGRESS_TOPIC, PROGRESS_QOS)
        self._reported: list[tuple[str, int]] = []
        self._reported_by_topic: dict[str, int] = {}
        self._reported_at = -1.0
        # Whether the last round of takes stopped with messages still queued.
        self._backlog = False
        self.bag = BagWriter(
            bag_path, compression=setting('compression'),
            max_bag_size=max_bag_size, max_bag_duration=max_bag_duration,
            chunk_interval=chunk_interval)
        self.bag.create()
        self._snapshot = ParameterSnapshot(self, snapshot_node)
        # Topics of known type now, before any publisher: nothing sent after this is missed.
        for topic, type_name in sorted(self._wanted.items()):
            if type_name is not None:
                self._subscribe(topic, type_name)
        self._discovery = self.create_timer(DISCOVERY_PERIOD, self._discover)
        self._flush_period = chunk_interval / 4.0
        if chunk_interval > 0.0:
            # Between messages too, a chunk that has waited long enough is written out.
            self.create_timer(self._flush_period, self._flush_due)
        self.get_logger().info(
            f'recording {"all topics" if self._all else ", ".join(sorted(self._wanted))} '
            f'into {self.bag.path}')
        self._discover()

    @property
    def total_received(self) -> int:
        return self._total

    @property
    def lost(self) -> dict[str, int]:
        """Return the messages lost per topic: not received, or received but not written."""
        return {topic: max(self._lost_events[topic], gaps) + self._unwritten.get(topic, 0)
                + self._cut.get(topic, 0) for topic, gaps in self._lost_gaps.items()}

    def spin_until_stopped(self, executor: SingleThreadedExecutor,
                           stop_time: Callable[[], int | None]) -> None:
        """
        Record until ``stop_time()`` returns a time, or writing fails.

        Then keep taking what is still queued from before that time (system clock, ns), so
        the bag holds every message that had arrived when the stop was asked for.
        """
        self._stop_time = stop_time
        stop_ns = stop_time()
        spun_at = time.monotonic()
        while stop_ns is None and self.failed is None and rclpy.ok(context=self.context):
            # While messages come, take them directly and give the executor (timers, events,
            # services) a round only every EXECUTOR_PERIOD: a round costs about 0.4 ms of CPU
            # here, more than a gathered batch of messages does.  With nothing queued, wait
            # in the executor for the next message (or timer).
            if not self._take_queued() or time.monotonic() - spun_at >= EXECUTOR_PERIOD:
                executor.spin_once(timeout_sec=0.1)
                spun_at = time.monotonic()
            else:
                self._report_progress()
            if not self._backlog:
                # Let messages gather: each round then takes many (see _take_queued).
                time.sleep(GATHER_TIME)
            stop_ns = stop_time()
        if stop_ns is None:
            return
        self._stop_ns = stop_ns
        deadline = time.monotonic() + DRAIN_TIMEOUT
        matched_by = time.monotonic() + MATCH_TIMEOUT
        # Take until a pass over every reader finds nothing sent before the stop: each
        # queue is then empty up to the stop (a publisher's messages come in order).  An
        # executor round in between runs the events (message_lost, matched) and lets a
        # late match deliver.  Counting empty executor rounds instead ended the drain with
        # messages queued: a round can run a timer, or a subscription whose messages a
        # callback's take_raw already took.
        empty = 0
        while self.failed is None:
            if time.monotonic() > deadline:
                self._cut_short()
                break
            if self._take_all(deadline):
                empty = 0
                continue
            empty += 1
            if empty >= 2:
                # A publisher the graph shows but DDS has not matched yet still owes us what
                # it sent before the stop (transient local): wait for it, a little.
                unmatched = self._unmatched()
                if (not unmatched and not self._history_due()) or (
                        time.monotonic() > matched_by):
                    if unmatched:
                        self.get_logger().warning(
                            'publishers of ' + ', '.join(unmatched) + ' were not matched '
                            f'within {MATCH_TIMEOUT} s of the stop; what they sent is missing')
                    break
            executor.spin_once(timeout_sec=0.01)

    def _take_all(self, deadline: float) -> bool:
        """
        Take every topic's queue until empty, or sent after the stop, or ``deadline``.

        :return: whether a message sent before the stop was taken.
        """
        kept = False
        for topic, message_type in list(self._takers.items()):
            while time.monotonic() <= deadline and self.failed is None:
                taken = take_raw(self._recording[topic], message_type, TAKE_BATCH)
                if not taken:
                    break
                recorded = self._record(topic, taken)
                kept = kept or recorded > 0
                if recorded < len(taken) or len(taken) < TAKE_BATCH:
                    # Empty (take found nothing), or past the stop: what follows is later.
                    break
        return kept

    def _cut_short(self) -> None:
        """
        Count what the drain deadline left queued, sent before the stop, as lost.

        Taking without writing is quick; this is bounded too.
        """
        stop = self._stop_ns or 0
        cut: dict[str, int] = {}
        until = time.monotonic() + MATCH_TIMEOUT
        for topic, message_type in list(self._takers.items()):
            while time.monotonic() <= until:
                taken = take_raw(self._recording[topic], message_type, TAKE_BATCH)
                before = sum(1 for _, info in taken if _sent_at(info, stop) <= stop)
                if before:
                    cut[topic] = cut.get(topic, 0) + before
                if len(taken) < TAKE_BATCH or before < len(taken):
                    break
        for topic, count in cut.items():
            self._cut[topic] = self._cut.get(topic, 0) + count
        self.get_logger().warning(
            f'still taking queued messages after {DRAIN_TIMEOUT} s; stopping anyway: '
            f'{sum(cut.values())} messages sent before the stop were not recorded (counted '
            'as lost)' + (f': {json.dumps(cut, sort_keys=True)}' if cut else ''))

    def _history_due(self) -> bool:
        """Say whether a transient-local publisher matched too lately to have sent its history."""
        now = time.monotonic()
        return any(topic in self._durable and now - at < HISTORY_WAIT
                   for topic, at in self._matched_at.items())

    def _unmatched(self) -> list[str]:
        """Return the subscribed topics with more publishers in the graph than matched."""
        return sorted(topic for topic, subscription in self._recording.items()
                      if subscription.get_publisher_count()
                      < len(self.get_publishers_info_by_topic(topic)))

    def close(self) -> int:
        """
        Finalize the bag and log what was recorded.

        :return: 0 if every received message is in a valid bag, 1 after a write error.
        """
        code = 0
        for topic in self._recording:
            # A topic with a publisher but no message yet is listed, as rosbag2 lists it.
            if (topic not in self.bag.metadata.message_counts and self.failed is None
                    and self.get_publishers_info_by_topic(topic)):
                self._add_topic(topic)
        try:
            written = self.bag.finish().message_counts
        except BagError as err:
            # Even the repair failed (say, the disk is still full): say so, keep going.
            self.get_logger().error(str(err))
            written, code = self.bag.metadata.message_counts, 1
        for topic, count in self.received.items():
            # Messages that arrived after a write error, or were lost with it, are not there.
            self._unwritten[topic] = max(0, count - written.get(topic, 0))
        self.bag.custom_data['flapper_ros.received'] = json.dumps(self.received, sort_keys=True)
        self.bag.custom_data['flapper_ros.lost'] = json.dumps(self.lost, sort_keys=True)
        self.bag.custom_data['flapper_ros.first_sequence'] = json.dumps(
            self._first_sequence, sort_keys=True)
        self._snapshot.report()
        try:
            metadata = self.bag.close()
        except BagError as err:
            self.get_logger().error(str(err))
            metadata, code = self.bag.metadata, 1
        logger = self.get_logger()
        logger.info(f'wrote {metadata.message_count} messages on {len(metadata.topics)} topics '
                    f'to {self.bag.path}; lost {sum(self.lost.values())}')
        logger.info('received: ' + json.dumps(self.received, sort_keys=True))
        logger.info('written: ' + json.dumps(metadata.message_counts, sort_keys=True))
        logger.info('lost: ' + json.dumps(self.lost, sort_keys=True))
        return code

    def _discover(self) -> None:
        """Subscribe to wanted topics that have publishers; ask for the snapshot when due."""
        self._snapshot.poll()
        self._report_progress(heartbeat=True)
        for topic in sorted(self._durable):
            publishers = self.get_publishers_info_by_topic(topic)
            if any(p.qos_profile.durability == DurabilityPolicy.VOLATILE for p in publishers):
                # A transient-local reader does not match a volatile writer: re-subscribe.
                self._take_queued()
                self._durable.discard(topic)
                self.destroy_subscription(self._recording.pop(topic))
                del self._takers[topic]
                self.get_logger().info(f'{topic} has a volatile publisher: subscribing '
                                       'volatile')
                self._subscribe(topic, self._types[topic],
                                [offered_qos(p) for p in publishers])
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recording or topic in self._ignored:
                continue
            if not (topic in self._wanted or (self._all and _recordable(topic))):
                continue
            if len(types) != 1:
                self._ignore(topic, f'it has {len(types)} types ({", ".join(types)})')
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:
                # A topic of unknown type: its publisher's QoS is matched.
                self._subscribe(topic, types[0],
                                [offered_qos(p) for p in publishers])

    def _ignore(self, topic: str, reason: str) -> None:
        self._ignored.add(topic)
        self.get_logger().warning(f'not recording {topic}: {reason}')

    def _subscribe(self, topic: str, type_name: str,
                   offered: list[dict[str, Any]] | None = None) -> None:
        """
        Subscribe to ``topic``; the bag gets its channel with the first message.

        :param offered: the discovered publishers' QoS, matched; None for a topic subscribed
            before its publishers exist: reliable (volatile, or transient local for a latched
            topic), which every reliable publisher of the simulator matches.
        """
        message_type = message_class(type_name)
        if message_type is None:
            self._ignore(topic, f'its type {type_name} is not installed here')
            return
        if offered is None:
            durable = topic in DURABLE and type_name == KNOWN_TYPES.get(topic)
            qos = adapted_qos([], self._depth, durability=(
                DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE))
        else:
            qos = adapted_qos(offered, self._depth)
        if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
            self._durable.add(topic)
        self._types[topic] = type_name
        self.received.setdefault(topic, 0)
        self._lost_events.setdefault(topic, 0)
        self._lost_gaps.setdefault(topic, 0)
        # rclpy calls a two-argument callback with the message info too; its annotation
        # names only the one-argument form.
        callback: Callable[..., None] = self._on_message(topic)
        self._recording[topic] = self.create_subscription(
            message_type, topic, callback, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self._on_lost(topic),
                                                       matched=self._on_matched(topic)))
        self._takers[topic] = message_type
        if qos.reliability == ReliabilityPolicy.BEST_EFFORT:
            self.get_logger().warning(f'{topic} has a best-effort publisher: losses there '
                                      'are not retransmitted')
        self.get_logger().info(f'recording {topic} ({type_name})')

    def _add_topic(self, topic: str) -> bool:
        """Put the topic's channel in the bag: its publishers' QoS and type hash, if known."""
        type_name = self._types[topic]
        publishers = self.get_publishers_info_by_topic(topic)
        hashes = [str(p.topic_type_hash) for p in publishers if p.topic_type_hash.version > 0]
        info = TopicInfo(name=topic, msgtype=type_name,
                         offered_qos_profiles=[offered_qos(p) for p in publishers],
                         type_description_hash=hashes[0] if hashes else type_hash(type_name))
        try:
            self.bag.add_topic(info)
        except BagError as err:
            self.fail(err)
            return False
        return True

    def _flush_due(self) -> None:
        if self.failed is None:
            try:
                # Due before the timer's next call: now (and the executor may be late).
                self.bag.flush_due(ahead=self._flush_period)
            except BagError as err:
                self.fail(err)

    def _on_message(self, topic: str) -> Callable[[bytes, dict], None]:
        def on_message(data: bytes, info: dict[str, Any]) -> None:
            self._record(topic, [(data, info)])
            self._take_queued()
            self._report_progress()

        return on_message

    def _record(self, topic: str, taken: list[tuple[bytes, dict[str, Any]]]) -> int:
        """
        Record messages taken from one topic's queue, in the order they were taken.

        :return: how many belong to the recording (after a stop: those sent before it).
        """
        now = time.time_ns()
        if self._stop_ns is not None:
            # Sent after the stop request: not part of this recording.  (A transient-local
            # publisher matched late delivers earlier messages after it: they belong.)
            stop = self._stop_ns
            taken = [(data, info) for data, info in taken if _sent_at(info, now) <= stop]
            if not taken:
                return 0
        self.received[topic] += len(taken)
        self._total += len(taken)
        self._check_sequences(topic, taken)
        if self.failed is not None:
            return len(taken)
        if topic not in self._in_bag:
            # The first message: its publisher is known now, with QoS and type hash.
            if not self._add_topic(topic):
                return len(taken)
            self._in_bag.add(topic)
        if self._sim_time:
            log_time = self.get_clock().now().nanoseconds
            messages = [(data, log_time, info.get('source_timestamp') or 0)
                        for data, info in taken]
        else:
            messages = [(data, info.get('received_timestamp') or now,
                         info.get('source_timestamp') or 0) for data, info in taken]
        try:
            self.bag.write_many(topic, messages,
                                arrived=taken[0][1].get('received_timestamp') or now)
        except BagError as err:
            self.fail(err)
        return len(taken)

    def _take_queued(self) -> bool:
        """
        Record what is queued on every topic now, without a round of the executor each.

        An executor round per message costs several times what recording the message does;
        this is the executor's own take, on the subscriptions' own handles (:func:`take_raw`),
        and each topic's batch is written in one call.

        :return: whether a message was taken.
        """
        self._backlog = False
        any_taken = False
        for _ in range(TAKE_ROUNDS):
            took = False
            for topic, message_type in self._takers.items():
                if self._stop_ns is None and self._stop_time() is not None:
                    # A stop was asked for: the drain takes the rest, within its deadline
                    # (a batch can take long: with a small max_bag_size, a file each).
                    return any_taken
                taken = take_raw(self._recording[topic], message_type, TAKE_BATCH)
                if taken:
                    self._record(topic, taken)
                    took = True
            if not took:
                return any_taken
            any_taken = True
        self._backlog = True
        return any_taken

    def _moved(self) -> bool:
        """Return whether a topic moved a quarter of the queue since the last report."""
        quarter = max(1, self._depth // 4)
        reported = self._reported_by_topic
        return any(sequence - reported.get(topic, 0) >= quarter
                   for topic, sequence in self._sequences.items())

    def _report_progress(self, heartbeat: bool = False) -> None:
        """
        Publish the sequence number last taken per topic, if it moved, on the progress topic.

        Only topics with a lone publisher: then the numbers are that publisher's count of
        its publishes, which it can compare with its own (flow_control.RecorderGate).

        :param heartbeat: also if it did not move, when last said a second ago or more (from
            the discovery timer): so a simulator started later hears of this recorder.
        """
        now = time.monotonic()
        if not heartbeat and now - self._reported_at < PROGRESS_PERIOD and not self._moved():
            return  # said soon, by this or the discovery timer
        # A recorded topic with nothing taken yet says 0: the run's first window holds for it
        # too, however soon the simulator starts after the match.
        taken = [(topic, self._sequences.get(topic, 0))
                 for topic, subscription in sorted(self._recording.items())
                 if topic != PROGRESS_TOPIC and subscription.get_publisher_count() == 1]
        if taken != self._reported or (heartbeat and now - self._reported_at >= 1.0):
            self._reported, self._reported_at = taken, now
            self._reported_by_topic = dict(taken)
            self._progress.publish(progress_message(self.get_fully_qualified_name(),
                                                    self._depth, taken))

    def _on_matched(self, topic: str) -> Callable[[Any], None]:
        def on_matched(status: Any) -> None:
            if status.current_count_change > 0:
                self._matched_at[topic] = time.monotonic()

        return on_matched

    def _on_lost(self, topic: str) -> Callable[[Any], None]:
        def on_lost(status: Any) -> None:
            self._lost_events[topic] += status.total_count_change
            self.get_logger().error(f'{status.total_count_change} messages lost on {topic}')

        return on_lost

    def _check_sequences(self, topic: str, taken: list[tuple[bytes, dict[str, Any]]]) -> None:
        """Count a gap in one publisher's sequence numbers as lost messages."""
        last = self._sequences.get(topic)
        for _, info in taken:
            sequence = info.get('publication_sequence_number')
            if sequence is None:
                continue
            if last is None:
                self._first_sequence[topic] = sequence
                self.get_logger().info(f'first message on {topic} (sequence {sequence})')
            # With several publishers the numbers interleave, so only a lone one is checked.
            elif (sequence > last + 1
                  and self._recording[topic].get_publisher_count() == 1):
                self._lost_gaps[topic] += sequence - last - 1
                self.get_logger().error(f'{sequence - last - 1} messages lost on {topic} '
                                        f'(sequence {last} then {sequence})')
            last = sequence
        if last is not None:
            self._sequences[topic] = last

    def fail(self, err: BagError) -> None:
        """Stop the recording after a write error (the first one is kept and logged)."""
        if self.failed is None:
            self.failed = err
            self.get_logger().error(f'{err}; stopping')


def _sent_at(info: dict[str, Any], default: int) -> int:
    """Return when a message was sent (its source timestamp, else its receive time) [ns]."""
    return info.get('source_timestamp') or info.get('received_timestamp') or default


def _recordable(topic: str) -> bool:
    """Tell whether ``--all`` takes a topic: not hidden ones (a part starting with _)."""
    return not any(part.startswith('_') for part in topic.split('/'))


def main(argv: list[str] | None = None) -> int:
    """Run the recorder until SIGINT or SIGTERM; 0 if the bag holds all it received."""
    # Started as `flapper record`, the help and the errors say so.
    prog = 'recorder' if argv is None else 'flapper record'
    argv = sys.argv[1:] if argv is None else list(argv)
    ros_argv = [sys.argv[0] or 'recorder', *argv]
    own = own_args_or_exit(ros_argv, prog)
    options = parse_args(own[1:], prog)
    # Before the node exists: the queues must hold what --queue-depth says (dds_profile).
    profile = use_reader_profile(MAX_QUEUE_DEPTH)
    node = None
    code = 0
    try:
        # A stop signal only records when it came (init_rclpy): the loop then finalizes the
        # bag with all that arrived before it, rather than the context shutting down under a
        # callback that is writing.
        init_rclpy(ros_argv)
        node = node_or_exit(lambda: Recorder(options), prog)
        if profile is not None:
            # Read when the node's participant was made: no file is left behind.
            profile.unlink(missing_ok=True)
        with executor_for(node) as executor:
            node.spin_until_stopped(executor, first_stop_time)
    except OptionError as err:
        # A usage error: one line, and nothing was created.
        sys.stderr.write(f'{prog}: error: {err}\n')
        code = 2
    except (BagError, ValueError) as err:
        # The bag cannot be created, or an option is out of range: nothing was recorded.
        sys.stderr.write(f'{prog}: error: {err}\n')
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if profile is not None:
            profile.unlink(missing_ok=True)
        if node is not None:
            code = max(code, node.close(), 1 if node.failed else 0)
        # The bag is finalized: a further signal (launch forwards one) must not kill the
        # process as Python finalizes.
        shut_down(node)
    return code


if __name__ == '__main__':
    sys.exit(main())
