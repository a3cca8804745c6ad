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
``replay`` as a process: the streams it publishes equal the bag's, byte for byte.

A bag written with rosbags is replayed to a raw subscriber in this process, and to the
recorder, whose bag is then compared with the original; timing is checked only from below
(a message is never sent before it is due), since wall time here is shared and unsteady.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import time

from flapper_ros.analysis.periods import analyze
from flapper_ros.bag.reader import read_messages
from geometry_msgs.msg import WrenchStamped
import pytest
from rcl_interfaces.msg import ParameterEvent
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from synthetic_bags import EPOCH, run_messages, Stretch, write_bag

RATE = 10.0
TOPICS = {'/joint_states': JointState, '/flapper_sim/thrust': WrenchStamped,
          '/flapper_sim/mean_thrust': WrenchStamped, '/parameter_events': ParameterEvent}
RUN = [Stretch(1.0, 2, 1.5), Stretch(1.0, 2, 1.0, {'stiffness': 0.52})]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp('bags') / 'run',
                     run_messages(RUN, samples_per_period=50))


def streams(bag, topics=TOPICS) -> dict[str, list[bytes]]:
    """Return each topic's messages in order, as bytes; parameter events of our sim only."""
    found: dict[str, list[bytes]] = {t: [] for t in topics}
    for message in read_messages(bag, list(topics), decode=False):
        found[message.topic].append(message.data)
    found['/parameter_events'] = ours(found['/parameter_events'])
    return found


def ours(events: list[bytes]) -> list[bytes]:
    # Every node publishes its own parameter events; keep those of the recorded node.
    return [e for e in events if deserialize_message(e, ParameterEvent).node == '/flapper_sim']


def wait_exit(proc: subprocess.Popen, timeout: float = 60.0) -> int:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{proc.args[0]} did not finish; log in {proc.log_path}')


def test_replay_to_a_subscriber(bag, spawn, rclpy_context):
    node = rclpy.create_node('replay_probe', context=rclpy_context)
    received: dict[str, list[bytes]] = {t: [] for t in (*TOPICS, '/clock')}
    for topic, kind in TOPICS.items():
        node.create_subscription(kind, topic, received[topic].append, 1000, raw=True)
    node.create_subscription(Clock, '/clock', received['/clock'].append, 1000, raw=True)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = spawn('replay', str(bag), '--rate', str(RATE), '--wait-for-subscribers',
                 '--clock', '100')
    while proc.poll() is None:
        executor.spin_once(timeout_sec=0.05)
    assert proc.returncode == 0, proc.log_path.read_text()
    deadline = time.monotonic() + 5.0
    expected = streams(bag)
    while time.monotonic() < deadline and any(
            len(received[t]) < len(expected[t]) for t in TOPICS):
        executor.spin_once(timeout_sec=0.05)
    received['/parameter_events'] = ours(received['/parameter_events'])
    for topic in TOPICS:
        assert received[topic] == expected[topic], topic
    # /clock: the bag has none, so it comes from the stamps replayed (simulated time, not
    # the receive time nor the wall clock): each one a stamp of the bag, never going back,
    # the last one the bag's last stamp.
    clocks = [deserialize_message(c, Clock).clock for c in received['/clock']]
    times = [c.sec * 1_000_000_000 + c.nanosec for c in clocks]
    stamps = {m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec
              for m in read_messages(bag, ['/joint_states', '/flapper_sim/thrust',
                                           '/flapper_sim/mean_thrust'])}
    assert times and times == sorted(times) and len(set(times)) == len(times)
    assert set(times) <= stamps and times[-1] == max(stamps) and max(stamps) < EPOCH
    log = proc.log_path.read_text()
    assert f'replaying {bag}' in log and '/clock: from its stamps' in log
    assert re.search(r'/joint_states \(sensor_msgs/msg/JointState\): \d+ messages', log)
    total = sum(1 for _ in read_messages(bag, decode=False))
    assert re.search(rf'replayed {total} messages on 4 topics in [\d.]+ s wall', log), log
    executor.shutdown()
    node.destroy_node()


def test_replay_then_record_gives_the_same_bag(bag, spawn, tmp_path):
    pytest.importorskip('flapper_ros.nodes.recorder')
    copy = tmp_path / 'copy'
    recorder = spawn('recorder', '-o', str(copy), *TOPICS)
    replay = spawn('replay', str(bag), '--rate', str(RATE), '--wait-for-subscribers')
    assert wait_exit(replay) == 0, replay.log_path.read_text()
    # The recorder took every message (it counts them in its log at the end).
    recorder.send_signal(signal.SIGINT)
    assert wait_exit(recorder) == 0, recorder.log_path.read_text()
    assert streams(copy) == streams(bag)
    # Never early: the replayed span is at least the recorded one over the rate.
    sent = [m.publish_time for m in read_messages(copy, ['/joint_states'], decode=False)]
    recorded = [m.log_time for m in read_messages(bag, ['/joint_states'], decode=False)]
    assert sent[-1] - sent[0] >= (recorded[-1] - recorded[0]) / RATE - 5e6
    # And the analysis of the copy is the analysis of the original.
    assert [s.to_dict() for s in analyze(copy).segments] == [
        s.to_dict() for s in analyze(bag).segments]


def test_live_analysis_of_a_replay_is_the_analysis_of_the_bag(bag, spawn, tmp_path):
    # `flapper analyze --live` consumes what is published now: here, the replayed bag.
    out = tmp_path / 'live.json'
    live = spawn('flapper', 'analyze', '--live', '--json', str(out), '--keep',
                 str(tmp_path / 'kept'))
    replay = spawn('replay', str(bag), '--rate', str(RATE), '--wait-for-subscribers')
    assert wait_exit(replay) == 0, replay.log_path.read_text()
    live.send_signal(signal.SIGINT)
    assert wait_exit(live) == 0, live.log_path.read_text()
    assert json.loads(out.read_text())['segments'] == analyze(bag).to_dict()['segments']
    assert (tmp_path / 'kept' / 'metadata.yaml').is_file()


def test_live_analysis_needs_no_bag_argument(spawn, tmp_path, bag):
    both = spawn('flapper', 'analyze', '--live', str(bag))
    assert wait_exit(both) == 2
    alone = spawn('flapper', 'analyze', '--duration', '3', str(bag))
    assert wait_exit(alone) == 2
    assert '--duration and --keep go with --live' in alone.log_path.read_text()


def test_loop_until_sigterm(bag, spawn, rclpy_context):
    node = rclpy.create_node('loop_probe', context=rclpy_context)
    got: list[bytes] = []
    node.create_subscription(WrenchStamped, '/flapper_sim/mean_thrust', got.append, 100,
                             raw=True)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = spawn('replay', str(bag), '--rate', '100', '--loop', '--topics',
                 '/flapper_sim/mean_thrust', '--wait-for-subscribers')
    per_pass = len(streams(bag)['/flapper_sim/mean_thrust'])
    deadline = time.monotonic() + 30.0
    while len(got) < 3 * per_pass and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert len(got) >= 3 * per_pass, 'did not loop'
    assert got[:per_pass] == got[per_pass:2 * per_pass]
    proc.send_signal(signal.SIGTERM)
    assert wait_exit(proc) == 0
    executor.shutdown()
    node.destroy_node()


def test_bad_bag_and_topic(tmp_path, spawn, bag):
    # One line, as every bag tool says it (not a [FATAL] log line), and exit 1.
    proc = spawn('replay', str(tmp_path / 'nowhere'))
    assert wait_exit(proc) == 1
    assert proc.log_path.read_text().splitlines() == [
        f'replay: error: {tmp_path / "nowhere"} does not exist']
    proc = spawn('replay', str(bag), '--topics', '/nothing')
    assert wait_exit(proc) == 1
    (line,) = proc.log_path.read_text().splitlines()
    assert line.startswith('replay: error: ') and 'has no topic /nothing' in line


@pytest.mark.parametrize('args, message', [
    (['--rate', 'inf'], '--rate must be finite and > 0, got inf'),
    (['--rate', '0'], '--rate must be finite and > 0, got 0.0'),
    (['--delay', 'nan'], '--delay must be finite and >= 0 s, got nan'),
    (['--delay', '-1'], '--delay must be finite and >= 0 s, got -1.0'),
    (['--clock', 'inf'], '--clock must be finite and > 0 Hz, got inf'),
    (['--ros-args', '-p', 'x:='], "invalid --ros-args: Failed to parse ROS arguments: Couldn't "
                                  "parse parameter override rule: '-p x:='. Error: error not set"),
    (['--ros-args', 'garbage'], 'unknown --ros-args: garbage'),
])
def test_bad_options_are_one_line_with_status_2(spawn, bag, args, message):
    proc = spawn('replay', str(bag), *args)
    assert wait_exit(proc) == 2
    log = proc.log_path.read_text()
    assert log.splitlines() == [f'replay: error: {message}'], log
