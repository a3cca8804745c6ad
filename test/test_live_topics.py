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
Live topics show the present; recordings from the first step lose nothing at the start.

- A reader that adapts its QoS to the publisher's as ``ros2 topic echo`` does (ros2cli's
  ``EchoVerb.choose_qos``: the ``sensor_data`` profile, made reliable and transient local
  where every publisher is) joining a sim that has run a while gets messages published after
  it joined, stamped at the present; the latched ``~/parameters`` gives the set in force and
  only that.
- ``sim --wait-for`` holds time at 0 until the recorder is matched: the bag starts at step 0
  with no sequence missing whichever process starts first; the hold says what it waits for,
  and gives up after ``--wait-timeout`` naming the topics.
"""

from __future__ import annotations

from functools import partial
import json
from pathlib import Path
import re
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticStatus
from flapper_ros.bag.format import read_metadata_yaml
from flapper_ros.bag.reader import read_messages
from flapper_ros.nodes.flow_control import progress_message, PROGRESS_QOS, PROGRESS_TOPIC
from probes import message_ns, nanoseconds, NODE, NodeProbe, SimProbe, stop, wait_log, when
import pytest
from rcl_interfaces.msg import ParameterEvent
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

DEADLINE = 60.0
STREAMS = ('/joint_states', f'{NODE}/thrust', f'{NODE}/mean_thrust', '/clock')
WAIT_FOR = ('--wait-for', *STREAMS, '/diagnostics')


def echo_qos(node, topic: str) -> QoSProfile:
    """Return the QoS ``ros2 topic echo`` subscribes with, as ros2cli's choose_qos does."""
    qos = QoSProfile(history=qos_profile_sensor_data.history,
                     depth=qos_profile_sensor_data.depth)
    publishers = node.get_publishers_info_by_topic(topic)
    qos.reliability = (ReliabilityPolicy.RELIABLE if all(
        p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
        else ReliabilityPolicy.BEST_EFFORT)
    qos.durability = (DurabilityPolicy.TRANSIENT_LOCAL if all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
        else DurabilityPolicy.VOLATILE)
    return qos


class Echo(NodeProbe):
    """A late reader, as ``ros2 topic echo`` is: (stamp [ns], source time [ns]) per message."""

    def __init__(self, context, topics: dict[str, type]) -> None:
        super().__init__(context, 'echo', deadline=DEADLINE)
        # ros2 topic echo looks at the publishers first: wait until the graph shows them.
        self.spin_until(lambda: all(self.node.get_publishers_info_by_topic(t) for t in topics))
        self.joined_ns = time.time_ns()
        self.got: dict[str, list[tuple[int, int, Any]]] = {t: [] for t in topics}
        self.subscriptions = [
            self.node.create_subscription(kind, topic, self._keep(topic),
                                          echo_qos(self.node, topic))
            for topic, kind in topics.items()]

    def _keep(self, topic: str) -> Callable[..., None]:
        def keep(message, info) -> None:
            self.got[topic].append((message_ns(message), info['source_timestamp'], message))
        return keep


PROBE = partial(SimProbe, deadline=DEADLINE)


def test_a_reader_like_ros2_topic_echo_joining_later_sees_the_present(
        spawn, probe, rclpy_context):
    # Ten simulated seconds a wall second at 100 Hz: the old history (10000 messages) would
    # still have reached back to t = 0 when the echo joins.
    spawn('sim', '--ros-args', '-p', 'real_time_factor:=10.0')
    probe.spin_until(lambda: probe.latest_stamp() >= 20.0, timeout=DEADLINE)
    present = probe.received['/clock'][-1].clock
    echo = Echo(rclpy_context, {'/joint_states': JointState, '/clock': Clock})
    try:
        echo.spin_until(lambda: all(echo.got.values()))
        for topic, got in echo.got.items():
            stamp, source_ns, _ = got[0]
            # Published after the echo joined, at or after the clock it joined at: the
            # present, not a replay (the old QoS gave t = 0 here first).
            assert source_ns >= echo.joined_ns, topic
            assert stamp >= nanoseconds(present), (topic, stamp, nanoseconds(present))
        # Paused at clock C: the next step's message (C + 10 ms at 100 Hz) is the first
        # anything new could be; the echo's next is exactly that, whatever it missed before.
        _, clock = when(probe.pause(True).message)
        paused_ns = round(clock * 1e9)
        assert probe.set_parameter('step_count', 10).successful
        # What was published before the pause, up to its last message, is still arriving.
        last = paused_ns // 10_000_000 * 10_000_000
        echo.spin_until(lambda: all(g[-1][0] == last for g in echo.got.values()))
        before = {t: len(g) for t, g in echo.got.items()}
        stepped = 0

        def has_the_step() -> bool:
            nonlocal stepped
            if all(len(g) > before[t] for t, g in echo.got.items()):
                return True
            if stepped < 50:  # a step until DDS has matched both ways (volatile: no replay)
                assert probe.trigger('step').success
                stepped += 1
            return False
        echo.spin_until(has_the_step)
        for topic, got in echo.got.items():
            stamp = got[before[topic]][0]
            assert paused_ns < stamp <= paused_ns + stepped * 10_000_000, topic
            assert stamp % 10_000_000 == 0, topic
    finally:
        echo.close()


def test_latched_topics_hold_the_state_in_force_only(spawn, probe, rclpy_context):
    spawn('sim', '--paused', '--ros-args', '-p', 'real_time_factor:=0.0')
    for stiffness in (0.3, 0.4, 0.5):
        assert probe.set_parameter('stiffness', stiffness).successful
    # The QoS as the graph shows it: streams volatile, the parameter set latched.
    probe.spin_until(lambda: all(probe.node.get_publishers_info_by_topic(t) for t in STREAMS))
    for topic in (*STREAMS, '/diagnostics', f'{NODE}/markers'):
        (info,) = probe.node.get_publishers_info_by_topic(topic)
        assert info.qos_profile.durability == DurabilityPolicy.VOLATILE, topic
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE, topic
    (info,) = probe.node.get_publishers_info_by_topic(f'{NODE}/parameters')
    # (Discovery does not carry the depth: the echo below shows it is 1.)
    assert info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    echo = Echo(rclpy_context, {f'{NODE}/parameters': ParameterEvent})
    try:
        echo.spin_until(lambda: echo.got[f'{NODE}/parameters'])
        # The set in force, and no older one however long it is waited for: a step later
        # nothing more has come (the step changes no parameter).
        assert probe.trigger('step').success
        end = time.monotonic() + 1.0
        echo.spin_until(lambda: time.monotonic() > end)
        (only,) = echo.got[f'{NODE}/parameters']
        values = {p.name: Parameter.from_parameter_msg(p).value for p in only[2].new_parameters}
        assert values['stiffness'] == 0.5
    finally:
        echo.close()


@pytest.mark.parametrize('order', ['recorder first', 'sim first', 'recorder while held'])
def test_a_recording_begins_at_step_0_whichever_process_starts_first(
        spawn, probe, tmp_path, order):
    bag = tmp_path / 'bag'
    # As sim_record.launch.py starts it: the recorder's subscriptions waited for, which the
    # probe's (subscribed to all of them, and there first) do not stand in for.
    sim_args = ('sim', *WAIT_FOR, '--wait-for-node', 'flapper_recorder', '--ros-args',
                '-p', 'real_time_factor:=5.0')
    if order == 'recorder first':
        recorder = spawn('recorder', '-o', str(bag))
        sim = spawn(*sim_args)
    else:
        sim = spawn(*sim_args)
        if order == 'recorder while held':
            wait_log(probe, sim, 'holding time at 0 until matched: /clock')
        recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, sim, r'subscribers matched \(.*\): starting')
    # Three periods, then the sim stops first: what it published is all the recorder gets.
    wait_log(probe, recorder, f'first message on {NODE}/mean_thrust ')
    assert stop(sim) == 0
    assert stop(recorder) == 0, recorder.log_path.read_text()
    metadata = read_metadata_yaml(bag)
    first = json.loads(metadata.custom_data['flapper_ros.first_sequence'])
    assert all(first[t] == 1 for t in STREAMS), first
    assert first.get('/diagnostics', 1) == 1, first
    assert set(json.loads(metadata.custom_data['flapper_ros.lost']).values()) == {0}
    stamps = [nanoseconds(m.message.header.stamp) for m in read_messages(bag, ['/joint_states'])]
    assert stamps == [i * 10_000_000 for i in range(len(stamps))] and len(stamps) > 100


def test_the_hold_says_what_it_waits_for(spawn, probe):
    # Two subscribers of ~/thrust are waited for; the probe is one.
    sim = spawn('sim', '--wait-for', '/joint_states', 'flapper_sim/thrust:2',
                '--wait-timeout', '0', '--ros-args', '-p', 'real_time_factor:=0.0')
    wait_log(probe, sim, 'holding time at 0 until matched: '
                         r'/flapper_sim/thrust [01] of 2, /joint_states [01] of 1')
    probe.spin_until(lambda: probe.node.count_publishers(f'{NODE}/thrust'))
    # Held: no step, and a resume says it is still held, and on what.
    resumed = probe.spin_until(lambda: (m := probe.pause(False).message) and (
        'held until matched: /flapper_sim/thrust 1 of 2, /joint_states 1 of 1' in m) and m)
    assert resumed.startswith('running at t = 0 s, clock = 0.000000000 s'), resumed
    assert probe.pause(True).success
    step = probe.trigger('step')
    assert not step.success and 'time is held at 0 until matched' in step.message
    assert probe.received['/joint_states'] == [] and probe.received['/clock'] == []
    assert sim.poll() is None  # --wait-timeout 0: for ever
    assert stop(sim) == 0


def test_the_hold_waits_for_the_node_named(spawn, probe):
    sim = spawn('sim', '--wait-for', '/joint_states', '--wait-for-node', 'flapper_recorder',
                '--wait-timeout', '0', '--ros-args', '-p', 'real_time_factor:=0.0')
    probe.spin_until(lambda: probe.node.count_publishers('/joint_states'))
    # The probe is matched, the recorder is not there yet: held, saying so.
    held = probe.spin_until(lambda: (m := probe.pause(False).message) and (
        'held until matched: /joint_states 1 of 1 (flapper_recorder among them; not '
        'subscribed yet to /joint_states)' in m) and m)
    assert held.startswith('running at t = 0 s'), held
    assert probe.received['/joint_states'] == []
    spawn('recorder', '-o', str(Path(sim.log_path).parent / 'bag'))
    wait_log(probe, sim, r'subscribers matched \(/joint_states [2-9] of [2-9] '
                         r'\(flapper_recorder among them\)\): starting')
    probe.spin_until(lambda: probe.received['/joint_states'])
    assert nanoseconds(probe.received['/joint_states'][0].header.stamp) == 0


def test_the_hold_waits_for_the_recorders_word_that_it_has_matched(spawn, probe):
    # DDS matches the sim's publisher and a recorder's subscription on each side in its own
    # time; the sim's count sees only its own.  A flapper recorder says which topics its
    # subscriptions have matched (its progress): the hold waits for that word too.
    recorder = rclpy.create_node('fake_recorder', context=probe.node.context)
    probe.executor.add_node(recorder)
    taken: list[tuple[str, int]] = []
    subscription = recorder.create_subscription(JointState, '/joint_states', lambda m: None,
                                                QoSProfile(depth=10))
    progress = recorder.create_publisher(DiagnosticStatus, PROGRESS_TOPIC, PROGRESS_QOS)
    recorder.create_timer(0.05, lambda: progress.publish(
        progress_message(recorder.get_fully_qualified_name(), 10, taken)))
    sim = spawn('sim', '--wait-for', '/joint_states', '--wait-for-node', 'fake_recorder',
                '--wait-timeout', '0', '--ros-args', '-p', 'real_time_factor:=0.0')
    # Both readers matched on their own side too: what the sim sends first reaches them.
    probe.spin_until(lambda: all(s.get_publisher_count() == 1 for s in (
        subscription, *probe.node.subscriptions) if s.topic_name == '/joint_states'))
    held = probe.spin_until(lambda: (m := probe.pause(False).message) and (
        'held until matched: /joint_states 2 of 2 (fake_recorder among them; has not said '
        'it matched /joint_states)' in m) and m)
    assert held.startswith('running at t = 0 s'), held
    assert probe.received['/joint_states'] == []
    taken.append(('/joint_states', 0))
    wait_log(probe, sim, r'subscribers matched \(/joint_states 2 of 2 '
                         r'\(fake_recorder among them\)\): starting')
    probe.spin_until(lambda: probe.received['/joint_states'])
    assert nanoseconds(probe.received['/joint_states'][0].header.stamp) == 0
    assert stop(sim) == 0
    probe.executor.remove_node(recorder)
    recorder.destroy_node()


def test_the_hold_gives_up_naming_what_it_waited_for(spawn, probe):
    sim = spawn('sim', '--wait-for', '/joint_states', 'flapper_sim/thrust:2',
                '--wait-timeout', '2', '--ros-args', '-p', 'real_time_factor:=0.0')
    assert sim.wait(timeout=DEADLINE) == 1
    assert re.search(r'gave up after 2 s waiting for the subscribers of --wait-for: '
                     r'/flapper_sim/thrust [01] of 2, /joint_states [01] of 1 matched '
                     r'\(--wait-timeout 0 waits for ever\)', sim.log_path.read_text())
    assert probe.received['/joint_states'] == []


@pytest.mark.parametrize('args, message', [
    (['--wait-for', '/nowhere'], 'flapper_sim does not publish /nowhere; it publishes /clock'),
    (['--wait-for', '/joint_states:0'], 'TOPIC:COUNT (COUNT an integer >= 1)'),
    (['--wait-timeout', '-1'], '--wait-timeout must be finite and >= 0 s'),
    (['--wait-timeout', 'inf'], '--wait-timeout must be finite and >= 0 s (0: for ever), got inf'),
])
def test_a_bad_wait_for_is_a_usage_error(spawn, args, message):
    sim = spawn('sim', *args)
    assert sim.wait(timeout=DEADLINE) == 2
    log = Path(sim.log_path).read_text()
    assert message in log, log
