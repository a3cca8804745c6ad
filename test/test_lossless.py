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
Unpaced, the simulator never outruns a recorder; paced, nothing holds it back; none stalls it.

Real processes through DDS: ``sim`` with ``real_time_factor`` 0 beside ``recorder`` (and a
CPU-bound neighbour), for many more messages per topic than the recorder's queues hold (made
small), so that without flow control the recorder would lose some.  The bag is counted
by every reader there is (mcap's, rosbags', ours: bag_readers.readers_agree), and its
``joint_states`` stamps lie on the publishing grid with none missing up to the sim's last
``/clock``.  A stand-in recorder (this test's node, on the progress topic) that never takes
anything holds the unpaced sim, not a paced one, and is dropped after its stall; a recorder
killed mid-run holds the sim only until then.
"""

from __future__ import annotations

import json
import signal

from bag_readers import readers_agree
from diagnostic_msgs.msg import DiagnosticStatus
from flapper_ros.bag.format import read_metadata_yaml
from flapper_ros.bag.reader import read_messages
from flapper_ros.nodes.flow_control import progress_message, PROGRESS_QOS, PROGRESS_TOPIC
from probes import NodeProbe, wait_log
import pytest
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock

NODE = '/flapper_sim'
DEADLINE = 240.0
# The recorder's queues, made small (--queue-depth): a run of many more sets than they hold
# outruns a recorder that is not waited for, at once (the sim's history holds 10000).
QUEUE = 200
# Sets of messages a run publishes: more than 10 queues full (checked), with room to spare.
SETS = 2500


class Probe(NodeProbe):
    """This test's node: the sim's /clock, its services, and a stand-in recorder's voice."""

    def __init__(self, context) -> None:
        super().__init__(context, 'lossless_probe', deadline=DEADLINE)
        self.clock_ns = -1
        self.node.create_subscription(Clock, '/clock', self._on_clock, 10, raw=True)
        self.progress = self.node.create_publisher(DiagnosticStatus, PROGRESS_TOPIC,
                                                   PROGRESS_QOS)

    def _on_clock(self, data: bytes) -> None:
        clock = deserialize_message(data, Clock).clock
        self.clock_ns = max(self.clock_ns, clock.sec * 1_000_000_000 + clock.nanosec)

    def activity(self) -> int:
        """Return the last /clock [ns]: :meth:`quiet` waits until it stands still."""
        return self.clock_ns


PROBE = Probe


def start_recording(spawn, probe: Probe, bag, rate: float, *recorder_args: str):
    """Start the recorder, then the sim unpaced and paused; return both once matched."""
    recorder = spawn('recorder', '-o', str(bag), *recorder_args)
    wait_log(probe, recorder, 'into ')
    sim = spawn('sim', '--paused', '--ros-args', '-p', 'real_time_factor:=0.0',
                '-p', f'publish_rate:={rate}')
    # The recorder says where it is once a second, and at once when it takes something.
    wait_log(probe, sim, 'recorder /flapper_recorder is recording')
    return recorder, sim


@pytest.mark.parametrize('rate', [100.0, 1000.0], ids=['100Hz', '1kHz'])
def test_unpaced_recording_beside_a_busy_process_loses_nothing(spawn, probe, tmp_path, rate):
    spawn('python', '-c', 'while True: pass')  # killed by the fixture
    bag = tmp_path / 'bag'
    recorder, sim = start_recording(spawn, probe, bag, rate, '--queue-depth', str(QUEUE))
    period = round(1e9 / rate)
    assert probe.pause(False).success
    probe.spin_until(lambda: probe.clock_ns >= SETS * period, f'{SETS} sets of messages')
    assert probe.pause(True).success
    probe.quiet()
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE) == 0, recorder.log_path.read_text()
    counts = readers_agree(bag)
    custom = read_metadata_yaml(bag).custom_data
    lost = json.loads(custom['flapper_ros.lost'])
    assert not any(lost.values()), lost
    assert json.loads(custom['flapper_ros.received']) == {
        t: counts.get(t, 0) for t in json.loads(custom['flapper_ros.received'])}
    stamps = []
    for message in read_messages(bag, ['/joint_states']):
        stamp = message.message.header.stamp
        stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
    # Every set from the recorder's first to the sim's last: none missing, none twice.
    assert stamps == list(range(stamps[0], probe.clock_ns + 1, period))
    assert len(stamps) > 10 * QUEUE  # many times what the queues hold
    assert counts[f'{NODE}/thrust'] == counts['/joint_states']
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0


def test_a_stalled_recorder_holds_only_the_unpaced_sim_and_not_for_ever(spawn, probe):
    # Real time factor 5: paced, quick.
    sim = spawn('sim', '--paused', '--ros-args', '-p', 'real_time_factor:=5.0')
    name = '/stand_in_recorder'
    # Taken the first message (the state at start) of queues 4 deep: a window of 2 sets.
    stalled = progress_message(name, 4, [('/joint_states', 1), (f'{NODE}/thrust', 1)])

    def announced():
        probe.progress.publish(stalled)
        return 'recorder /stand_in_recorder is recording' in sim.log_path.read_text()
    probe.spin_until(announced, 'the sim to hear the stand-in recorder')
    assert probe.pause(False).success
    # Paced: real time first, whatever the recorder says.
    probe.spin_until(lambda: probe.clock_ns >= 2_000_000_000, '2 s of simulated time')
    probe.set_parameters(real_time_factor=0.0)
    # Unpaced: held within the window, until the stall is given up, logged; then it goes on.
    wait_log(probe, sim, rf'recorder {name} said nothing new for 5 s while the simulator '
                         'waited for it: no longer waiting for it')
    held = probe.clock_ns
    probe.spin_until(lambda: probe.clock_ns >= held + 10_000_000_000, '10 s more')
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0


def test_a_killed_recorder_stalls_the_unpaced_sim_only_for_a_while(spawn, probe, tmp_path):
    recorder, sim = start_recording(spawn, probe, tmp_path / 'bag', 1000.0)
    assert probe.pause(False).success
    probe.spin_until(lambda: probe.clock_ns >= 1_000_000_000, '1 s of simulated time')
    recorder.kill()
    recorder.wait(timeout=DEADLINE)
    wait_log(probe, sim, 'recorder /flapper_recorder (has gone|said nothing new).*no longer '
                         'waiting for it')
    gone = probe.clock_ns
    # Its queues held at most 10000 messages: 10 s at 1 kHz is beyond any window it had.
    probe.spin_until(lambda: probe.clock_ns >= gone + 10_000_000_000, '10 s more')
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0
