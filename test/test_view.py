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
``flapper view``: the sim's topics over the Foxglove WebSocket protocol, byte for byte.

Real processes (the sim, the view) on the test's ROS domain, a Foxglove protocol client of
its own (foxglove_client.py, over ``websockets``) and an rclpy subscriber in the test: what
the client gets must be what rclpy gets, decoded by rosbags from the advertised schema.
"""

from __future__ import annotations

from pathlib import Path
import re
import signal
import socket
import struct
import subprocess
from typing import Any, Callable

from executables import executable
from flapper_ros.live.layout import layout_topics, load_layout
from foxglove_client import decoder, FoxgloveClient
from probes import WireProbe
import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

DEADLINE = 120.0
LAYOUT = Path(__file__).resolve().parents[1] / 'foxglove' / 'flapper.json'
PARAMETERS_TOPIC = '/flapper_sim/parameters'
SERVING = re.compile(r'Foxglove WebSocket server on ws://127\.0\.0\.1:(\d+)')


class Probe(WireProbe):
    """An rclpy subscriber beside the view: the wire bytes of what DDS delivers to it."""

    def __init__(self, context: Any) -> None:
        super().__init__(context, {'/joint_states': JointState, PARAMETERS_TOPIC: (
            ParameterEvent, QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))},
            'view_probe', deadline=DEADLINE)

    def publish_bulk(self, size: int) -> None:
        """Publish ``/bulk``, a ``std_msgs/String`` of ``size`` bytes, 100 times a second."""
        publisher = self.node.create_publisher(String, '/bulk', 10)
        message = String(data='x' * size)
        self.node.create_timer(0.01, lambda: publisher.publish(message))

    def stamps(self) -> list[int]:
        return [cdr_stamp(p) for p in self.payloads['/joint_states']]


PROBE = Probe


def stamp(message: Any) -> int:
    """Return a message's header stamp [ns] (an rclpy or a rosbags message)."""
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def cdr_stamp(payload: bytes) -> int:
    """Return the header stamp [ns] of a serialized stamped message, read off its CDR."""
    # After the 4-byte encapsulation header: header.stamp.sec (int32), .nanosec (uint32).
    sec, nanosec = struct.unpack_from('<iI', payload, 4)
    return sec * 1_000_000_000 + nanosec


def start_view(spawn: Callable[..., subprocess.Popen], probe: Probe,
               *args: str) -> tuple[subprocess.Popen, int]:
    """Start ``view --port 0`` and return it with the port it logged."""
    view = spawn('view', '--port', '0', *args)

    def port() -> int | None:
        assert view.poll() is None, view.log_path.read_text()
        found = SERVING.search(view.log_path.read_text())
        return int(found.group(1)) if found else None

    return view, probe.spin_until(port, 'the view to listen')


def contiguous(stamps: list[int], step: int) -> bool:
    return all(b - a == step for a, b in zip(stamps, stamps[1:]))


@pytest.mark.parametrize('busy', [False, True], ids=['idle', 'busy'])
def test_the_client_gets_what_rclpy_gets(spawn, probe, busy):
    if busy:
        for _ in range(2):
            spawn('python3', '-c', 'while True: pass')
    spawn('sim')
    view, port = start_view(spawn, probe)
    probe.spin_until(lambda: probe.payloads['/joint_states'] and probe.payloads[PARAMETERS_TOPIC],
                     'the sim')
    client = FoxgloveClient(port)
    assert client.wait_for(lambda: client.server_info, 'serverInfo')
    # Every topic of the shipped layout is on offer.
    wanted = layout_topics(load_layout(LAYOUT))
    client.wait_for(lambda: wanted <= set(client.by_topic), f'the advertise of {wanted}')
    client.subscribe(['/joint_states', PARAMETERS_TOPIC])
    probe.spin_until(lambda: client.count('/joint_states') >= 150
                     and client.count(PARAMETERS_TOPIC) >= 1, '150 messages over the WebSocket')
    client.close()
    forwarded = client.messages('/joint_states')
    decode = decoder(client.by_topic['/joint_states'])
    decoded = [decode(r.payload) for r in forwarded]
    stamps = [stamp(m) for m in decoded]
    probe.spin_until(lambda: cdr_stamp(probe.payloads['/joint_states'][-1]) >= stamps[-1],
                     'rclpy to get as far')
    by_stamp = {stamp(deserialize_message(p, JointState)): p
                for p in probe.payloads['/joint_states']}
    # The same sequence: every message between the first and the last forwarded, in order,
    # none left out (the 10 ms grid of publish_rate 100), and byte for byte the same.
    expected = [s for s in sorted(by_stamp) if stamps[0] <= s <= stamps[-1]]
    assert stamps == expected
    assert contiguous(stamps, 10_000_000)
    assert [r.payload for r in forwarded] == [by_stamp[s] for s in stamps]
    # And the values rosbags reads from the advertised schema are rclpy's.
    for message in decoded[::10]:
        truth = deserialize_message(by_stamp[stamp(message)], JointState)
        assert list(message.name) == list(truth.name) == ['hinge', 'drive']
        assert message.header.frame_id == truth.header.frame_id == 'flapper_base'
        for field in ('position', 'velocity', 'effort'):
            assert list(getattr(message, field)) == list(getattr(truth, field))
    # The log time of a message is when it arrived, a wall clock time in ns.
    assert all(r.log_time > 1_600_000_000 * 10**9 for r in forwarded)
    # The latched parameters: the set in force, as rclpy has it.
    latest = client.messages(PARAMETERS_TOPIC)[-1].payload
    event = decoder(client.by_topic[PARAMETERS_TOPIC])(latest)
    truth = deserialize_message(probe.payloads[PARAMETERS_TOPIC][-1], ParameterEvent)
    values = {p.name: p.value.double_value for p in event.new_parameters}
    assert values == {p.name: p.value.double_value for p in truth.new_parameters}
    assert values['stiffness'] == 0.26
    view.send_signal(signal.SIGINT)
    assert view.wait(timeout=DEADLINE) == 0, view.log_path.read_text()


def test_a_port_in_use_is_one_line_and_exit_1(spawn, probe, ros_env):
    spawn('sim')
    probe.spin_until(lambda: probe.payloads['/joint_states'], 'the sim')
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([executable('view'), '--port', str(port)], env=ros_env,
                              capture_output=True, text=True, timeout=DEADLINE)
    assert done.returncode == 1, done
    assert done.stderr.count('\n') == 1 and done.stdout == '', done
    assert f'port {port} on 127.0.0.1 is in use' in done.stderr and '--port' in done.stderr
    # The sim goes on.
    before = len(probe.payloads['/joint_states'])
    probe.spin_until(lambda: len(probe.payloads['/joint_states']) > before + 50, 'more data')
    bad = subprocess.run([executable('flapper'), 'view', '--port', '70000'], env=ros_env,
                         capture_output=True, text=True, timeout=DEADLINE)
    assert bad.returncode == 2 and '--port must be in [0, 65535]' in bad.stderr, bad


def test_a_slow_client_loses_its_own_messages_only(spawn, probe):
    spawn('sim', '--ros-args', '-p', 'publish_rate:=1000.0')
    # Up to 6.4 MB/s more: a client that stops reading backs up the server's socket buffer
    # (grown by the kernel to 4 MB, whatever the client's window) and then its queue within
    # a second or two, not in the minute that the sim's 0.3 MB/s would take.
    probe.publish_bulk(65536)
    view, port = start_view(spawn, probe)
    probe.spin_until(lambda: probe.payloads['/joint_states'], 'the sim')
    fast = FoxgloveClient(port)
    fast.subscribe(['/joint_states'])
    slow = FoxgloveClient(port, receive_buffer=4096, max_queue=2)
    slow.wait_for(lambda: '/flapper_sim/markers' in slow.by_topic and '/bulk' in slow.by_topic,
                  'every topic advertised')
    slow.subscribe()  # everything
    probe.spin_until(lambda: slow.count('/joint_states') > 0 and fast.count('/joint_states'),
                     'both clients to get data')
    slow.pause()
    start = fast.count('/joint_states')
    # 3 s of the sim's time, 300 /bulk messages: 19 MB for the slow client.
    probe.spin_until(lambda: fast.count('/joint_states') > start + 3000, '3000 more messages')
    slow.resume()
    caught_up = stamp_of(fast.messages('/joint_states')[-1])
    slow.wait_for(lambda: stamp_of(slow.messages('/joint_states')[-1]) >= caught_up,
                  'the slow client to catch up')
    fast.close()
    slow.close()
    fast_stamps = [stamp_of(r) for r in fast.messages('/joint_states')]
    slow_stamps = [stamp_of(r) for r in slow.messages('/joint_states')]
    # The fast client and rclpy (a recorder would be one) lost nothing: every 1 ms step.
    assert contiguous(fast_stamps, 1_000_000)
    probe.spin_until(lambda: cdr_stamp(probe.payloads['/joint_states'][-1]) >= fast_stamps[-1],
                     'rclpy to get as far')
    truth = [s for s in probe.stamps() if fast_stamps[0] <= s <= fast_stamps[-1]]
    assert truth == fast_stamps
    # The slow client lost messages, in the stretch it did not read.
    window = [s for s in slow_stamps if fast_stamps[0] <= s <= fast_stamps[-1]]
    assert not contiguous(window, 1_000_000)
    assert len(window) < len(fast_stamps)
    assert view.poll() is None
    view.send_signal(signal.SIGINT)
    assert view.wait(timeout=DEADLINE) == 0, view.log_path.read_text()


def stamp_of(received: Any) -> int:
    return cdr_stamp(received.payload)


def test_clients_that_come_and_go_leave_the_view_serving(spawn, probe):
    spawn('sim')
    # However slowly this machine runs the clients, none outlives the subscription.
    view, port = start_view(spawn, probe, '--linger', '1000')
    probe.spin_until(lambda: probe.payloads['/joint_states'], 'the sim')
    for attempt in range(30):
        client = FoxgloveClient(port)
        client.wait_for(lambda: '/joint_states' in client.by_topic, 'the advertise')
        client.subscribe()  # everything
        if attempt % 3 == 0:
            client.wait_for(lambda: client.count('/joint_states'), 'a message')
            client.close()
        elif attempt % 3 == 1:
            client.abort()  # no close handshake
        else:
            client.close()  # at once, subscriptions in flight
    last = FoxgloveClient(port)
    last.subscribe(['/joint_states'])
    probe.spin_until(lambda: last.count('/joint_states') >= 100, '100 messages')
    last.close()
    stamps = [stamp_of(r) for r in last.messages('/joint_states')]
    assert contiguous(stamps, 10_000_000)
    # One ROS subscription for all those clients (kept for the next one, not remade). The
    # probe's graph learns which node owns an endpoint from a discovery message of its own,
    # which may come late on a loaded machine: wait for it, then the log says it was one.

    def mine() -> list[Any]:
        return [e for e in probe.node.get_subscriptions_info_by_topic('/joint_states')
                if e.node_name == 'flapper_view']

    probe.spin_until(mine, "the view's subscription in the graph")
    assert len(mine()) == 1
    assert view.poll() is None
    view.send_signal(signal.SIGINT)
    assert view.wait(timeout=DEADLINE) == 0, view.log_path.read_text()
    log = view.log_path.read_text()
    assert log.count('a client watches /joint_states: subscribed') == 1, log
