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
The Fast DDS profiles: a reader queue holds its depth, not Fast DDS's 5000; a writer's does.

Real DDS: this test's publisher sends 7000 ``/clock`` messages, each acknowledged, to a
reader in another process that made its node after ``use_reader_profile`` (as the
recorder does) with a queue of 10000 and takes nothing until all are sent; then it finds
all 7000 queued.  Fast DDS's default limit would keep 5000 and refuse the rest.  A writer
needs no profile for that: one in another process, transient local with a history of
10000 (the sim's data topics' depth, twice the flow control's window), publishes 7000
before any reader, and a reader that joins later gets all 7000, the oldest first.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from flapper_ros.nodes import dds_profile
import pytest
from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

SENT = 7000
DEADLINE = 240.0
READER = textwrap.dedent("""
    import sys
    from flapper_ros.nodes.dds_profile import use_reader_profile
    profile = use_reader_profile(100000)
    import rclpy
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from flapper_ros.nodes.rclpy_internals import take_raw
    rclpy.init()
    node = rclpy.create_node('profile_reader')
    subscription = node.create_subscription(Clock, '/clock', lambda data: None,
                                            QoSProfile(depth=10000), raw=True)
    profile.unlink()
    print('ready', flush=True)
    sys.stdin.readline()
    count = 0
    while taken := take_raw(subscription, Clock, 1000):
        count += len(taken)
    print(f'queued {count}', flush=True)
    """)


def test_a_reader_queue_holds_more_than_5000(rclpy_context, ros_env):
    import rclpy
    env = {k: v for k, v in ros_env.items() if k not in dds_profile.PROFILE_VARIABLES}
    reader = subprocess.Popen([sys.executable, '-c', READER], env=env, text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert reader.stdout.readline().strip() == 'ready'
        node = rclpy.create_node('profile_writer', context=rclpy_context)
        publisher = node.create_publisher(Clock, '/clock', QoSProfile(depth=SENT))
        deadline = time.monotonic() + DEADLINE
        while publisher.get_subscription_count() < 1:
            assert time.monotonic() < deadline, 'the reader never matched'
            time.sleep(0.01)
        for i in range(SENT):
            message = Clock()
            message.clock.nanosec = i
            publisher.publish(message)
        # Acknowledged: every message is in the reader's queue.
        assert publisher.wait_for_all_acked(Duration(seconds=DEADLINE))
        reader.stdin.write('count\n')
        reader.stdin.flush()
        assert reader.stdout.readline().strip() == f'queued {SENT}'
        assert reader.wait(timeout=DEADLINE) == 0
    finally:
        if reader.poll() is None:
            reader.kill()
            reader.wait()


WRITER = textwrap.dedent("""
    import sys
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rosgraph_msgs.msg import Clock
    rclpy.init()
    node = rclpy.create_node('profile_writer')
    publisher = node.create_publisher(Clock, '/clock', QoSProfile(
        depth=10000, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    for i in range(int(sys.argv[1])):
        message = Clock()
        message.clock.nanosec = i
        publisher.publish(message)
    print('sent', flush=True)
    sys.stdin.readline()
    """)


def test_a_writer_history_holds_its_depth_without_a_profile(rclpy_context, ros_env):
    import rclpy
    from rclpy.qos import DurabilityPolicy
    from flapper_ros.nodes.rclpy_internals import take_raw
    from rclpy.serialization import deserialize_message
    env = {k: v for k, v in ros_env.items() if k not in dds_profile.PROFILE_VARIABLES}
    writer = subprocess.Popen([sys.executable, '-c', WRITER, str(SENT)], env=env, text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert writer.stdout.readline().strip() == 'sent'
        node = rclpy.create_node('profile_late_reader', context=rclpy_context)
        # Taken as they come, so this reader's own queue (5000 here) never fills.
        subscription = node.create_subscription(
            Clock, '/clock', lambda data: None,
            QoSProfile(depth=10000, durability=DurabilityPolicy.TRANSIENT_LOCAL), raw=True)
        stamps: list[int] = []
        deadline = time.monotonic() + DEADLINE
        while len(stamps) < SENT and time.monotonic() < deadline:
            taken = take_raw(subscription, Clock, 1000)
            stamps.extend(deserialize_message(data, Clock).clock.nanosec for data, _ in taken)
            if not taken:
                time.sleep(0.01)
        # The oldest first: the writer's history kept them all.
        assert stamps == list(range(SENT))
        writer.stdin.write('done\n')
        writer.stdin.flush()
        assert writer.wait(timeout=DEADLINE) == 0
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait()


def test_a_users_profile_or_another_middleware_is_left_alone(monkeypatch, tmp_path):
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', str(tmp_path / 'mine.xml'))
    assert dds_profile.use_reader_profile(10) is None
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    assert dds_profile.use_reader_profile(10) is None
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    path = dds_profile.use_reader_profile(1234)
    try:
        assert path is not None and path.read_text() == dds_profile.reader_profile(1234)
        assert '<max_samples>1234</max_samples>' in path.read_text()
    finally:
        path.unlink()
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    path = dds_profile.use_writer_profile()
    try:
        assert path is not None and path.read_text() == dds_profile.writer_profile()
        assert '<nackSupressionDuration>' in path.read_text()
    finally:
        path.unlink()
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    path = dds_profile.use_participant_profile()
    try:
        assert path is not None and path.read_text() == dds_profile.participant_profile()
        assert f'<nanosec>{dds_profile.ANNOUNCEMENT_NS}</nanosec>' in path.read_text()
    finally:
        path.unlink()


SEGMENT = textwrap.dedent("""
    import sys
    from flapper_ros.nodes import dds_profile
    profile = getattr(dds_profile, sys.argv[1])(*map(int, sys.argv[2:]))
    import rclpy
    rclpy.init()
    node = rclpy.create_node('profile_segment')
    profile.unlink()
    # The shared-memory segments this process made (Fast DDS names them fastrtps_<id>).
    sizes = set()
    for line in open('/proc/self/maps'):
        start_end, *_, path = line.split()
        if path.startswith('/dev/shm/fastrtps_') and 'port' not in path:
            start, end = (int(x, 16) for x in start_end.split('-'))
            sizes.add(end - start)
    print(max(sizes), flush=True)
    """)


@pytest.mark.parametrize('call', [('use_reader_profile', '10000'), ('use_writer_profile',),
                                  ('use_participant_profile',)])
def test_the_participant_gets_a_shared_memory_segment_for_bursts(call, ros_env):
    # Fast DDS's default segment (512 kB, 512 messages) drops the messages of a burst beyond
    # it, and the reliable protocol's resends made the recorder's throughput collapse.
    env = {k: v for k, v in ros_env.items() if k not in dds_profile.PROFILE_VARIABLES}
    done = subprocess.run([sys.executable, '-c', SEGMENT, *call], env=env, text=True,
                          capture_output=True, timeout=DEADLINE)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.split()[-1]) >= dds_profile.SHM_SEGMENT
    assert 'Error' not in done.stderr  # Fast DDS's XML parser took all of it
