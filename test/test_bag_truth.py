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
Bags that hold the whole truth: the simulator and the recorder as processes, through DDS.

- The simulator describes itself on the latched ``~/parameters`` (every parameter, stamped
  with the simulated time from which it applies) and stamps ``/diagnostics``.
- A recorder started before the simulator records what an independent subscriber, created at
  the same moment with the same QoS, receives: equal counts on every topic the simulator
  publishes, from its first message on, also with the CPU kept busy beside it.
- A parameter change in the first periods at ``real_time_factor`` 0 is analysed into two
  segments, each labelled with the parameters it ran with.
- SIGKILL after 15 s at 100 Hz: ``flapper bag repair`` recovers at least 14 s of messages;
  at 1 kHz after 6 s, every message that arrived up to a second before the kill, judged by
  the DDS arrival times an independent subscriber logs.
"""

from __future__ import annotations

import json
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any, Callable

from bag_readers import readers_agree
from diagnostic_msgs.msg import DiagnosticArray
from flapper_ros.analysis.periods import analyze
from flapper_ros.bag.format import read_metadata_yaml
from flapper_ros.bag.reader import read_messages
from flapper_ros.core.parameters import PARAMETERS
from geometry_msgs.msg import WrenchStamped
import pytest
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from service_calls import call
from std_srvs.srv import SetBool, Trigger

NODE = '/flapper_sim'
DEADLINE = 120.0
# What the simulator publishes, and how the recorder subscribes to it at start (the probe
# subscribes the same way): transient local where the simulator latches (~/parameters).
SIM_TOPICS = {
    '/joint_states': (JointState, False), f'{NODE}/thrust': (WrenchStamped, False),
    f'{NODE}/mean_thrust': (WrenchStamped, False), f'{NODE}/parameters': (ParameterEvent, True),
    '/clock': (Clock, False), '/diagnostics': (DiagnosticArray, False)}
# The sim holds time at 0 until the recorder and the probe are matched on its volatile topics.
WAIT_FOR = ('--wait-for', *(f'{t}:2' for t, (_, durable) in SIM_TOPICS.items() if not durable))
FLAPPER = str(Path(sys.executable).with_name('flapper'))


class Probe:
    """An independent subscriber (wire bytes and arrival order) and a client of the sim."""

    def __init__(self, context) -> None:
        self.node = rclpy.create_node('truth_probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.payloads: dict[str, list[bytes]] = {t: [] for t in SIM_TOPICS}
        # When DDS delivered each message to this reader (system clock, ns), as the
        # recorder's log_time is: set on arrival, however late this process takes it.
        self.received_ns: dict[str, list[int]] = {t: [] for t in SIM_TOPICS}
        for topic, (kind, durable) in SIM_TOPICS.items():
            qos = QoSProfile(depth=10000, durability=DurabilityPolicy.TRANSIENT_LOCAL
                             if durable else DurabilityPolicy.VOLATILE)
            self.node.create_subscription(kind, topic, self._taker(topic), qos, raw=True)
        self._clients: dict[str, Any] = {}

    def _taker(self, topic: str) -> Callable[..., None]:
        def take(data: bytes, info: dict[str, Any]) -> None:
            self.payloads[topic].append(data)
            self.received_ns[topic].append(info['received_timestamp'])
        return take

    @property
    def counts(self) -> dict[str, int]:
        return {t: len(p) for t, p in self.payloads.items()}

    def messages(self, topic: str) -> list:
        from rclpy.serialization import deserialize_message
        return [deserialize_message(p, SIM_TOPICS[topic][0]) for p in self.payloads[topic]]

    def spin_until(self, done: Callable[[], Any], what: str) -> Any:
        deadline = time.monotonic() + DEADLINE
        while not (result := done()):
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            self.executor.spin_once(timeout_sec=0.02)
        return result

    def call(self, kind, name: str, request) -> Any:
        if name not in self._clients:
            self._clients[name] = self.node.create_client(kind, name)
        return call(self.executor, self._clients[name], request)

    def set_parameters(self, **values: Any) -> None:
        request = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        results = self.call(SetParameters, f'{NODE}/set_parameters', request).results
        assert all(r.successful for r in results), results

    def pause(self, paused: bool) -> None:
        assert self.call(SetBool, f'{NODE}/pause', SetBool.Request(data=paused)).success

    def quiet(self, seconds: float = 0.5) -> None:
        """Spin until nothing new has arrived for ``seconds`` (the sim is paused)."""
        last = [self.counts, time.monotonic()]

        def still():
            if self.counts != last[0]:
                last[:] = [self.counts, time.monotonic()]
            return time.monotonic() - last[1] > seconds
        self.spin_until(still, 'the topics to fall quiet')

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def probe(rclpy_context):
    probe = Probe(rclpy_context)
    yield probe
    probe.close()


def wait_log(probe: Probe, proc, text: str) -> None:
    def seen():
        log = proc.log_path.read_text()
        assert text in log or proc.poll() is None, f'{proc.args} exited:\n{log}'
        return text in log
    probe.spin_until(seen, f'{text!r} in {proc.log_path.name}')


def stamp_ns(message) -> int:
    stamp = message.stamp if isinstance(message, ParameterEvent) else message.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def received(recorder) -> dict[str, int]:
    lines = [line for line in recorder.log_path.read_text().splitlines() if 'received: ' in line]
    assert lines, recorder.log_path.read_text()
    return json.loads(lines[-1].split('received: ', 1)[1])


def test_the_simulator_describes_itself(spawn, probe):
    sim = spawn('sim', '--paused', '--ros-args', '-p', 'real_time_factor:=0.0',
                '-p', 'step_count:=250')
    # Latched: a reader that matches after the start still gets the set in force.
    probe.spin_until(lambda: probe.payloads[f'{NODE}/parameters'], 'the parameter set')
    first = probe.messages(f'{NODE}/parameters')[-1]
    assert first.node == NODE and stamp_ns(first) == 0
    values = {p.name: Parameter.from_parameter_msg(p).value for p in first.new_parameters}
    assert {row.name for row in PARAMETERS} <= set(values) and 'use_sim_time' in values
    assert values['step_count'] == 250 and values['stiffness'] == pytest.approx(0.26)
    probe.call(Trigger, f'{NODE}/step', Trigger.Request())
    probe.set_parameters(stiffness=0.52)
    probe.spin_until(lambda: len(probe.payloads[f'{NODE}/parameters']) >= 2, 'the change')
    changed = probe.messages(f'{NODE}/parameters')[-1]
    # In force from the step after the 250 taken: stamped with that simulated time.
    assert stamp_ns(changed) == 250 * 1_000_000
    assert {p.name: Parameter.from_parameter_msg(p).value
            for p in changed.new_parameters}['stiffness'] == 0.52
    probe.call(Trigger, f'{NODE}/reset', Trigger.Request())
    probe.spin_until(lambda: len(probe.payloads[f'{NODE}/parameters']) >= 3, 'the reset')
    assert stamp_ns(probe.messages(f'{NODE}/parameters')[-1]) == 250 * 1_000_000
    # /diagnostics: simulated time and the frame.  Once a wall second: the first to arrive
    # may be from before the step (stamped 0); the clock then stays at the step's end (a
    # reset restarts the flapper, not the clock), so one stamped there comes.

    def stamped_at_the_step() -> bool:
        return any(stamp_ns(m) == 250 * 1_000_000 for m in probe.messages('/diagnostics'))
    probe.spin_until(stamped_at_the_step, 'diagnostics stamped at the end of the step')
    stamps = [stamp_ns(m) for m in probe.messages('/diagnostics')]
    assert set(stamps) <= {0, 250 * 1_000_000} and stamps == sorted(stamps)
    assert {m.header.frame_id for m in probe.messages('/diagnostics')} == {'flapper_base'}
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0


@pytest.mark.parametrize('busy', [False, False, True], ids=['run1', 'run2', 'busy'])
def test_recorder_started_before_the_sim_misses_nothing(spawn, probe, tmp_path, busy):
    if busy:
        # A CPU-bound process beside them, as on a loaded machine.
        spawn('python', '-c', 'while True: pass')
    bag = tmp_path / 'bag'
    recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, recorder, 'into ')
    # The sim holds time at 0 until both readers are matched: the start of the run, which
    # the recorder must have, reaches both (the topics are volatile: nothing is replayed).
    sim = spawn('sim', *WAIT_FOR)
    probe.spin_until(lambda: len(probe.payloads['/joint_states']) >= 300, '3 s of data')
    for topic in SIM_TOPICS:
        wait_log(probe, recorder, f'first message on {topic} ')
    probe.pause(True)
    probe.quiet()
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE) == 0, recorder.log_path.read_text()
    counts = readers_agree(bag)
    # /diagnostics goes on once a wall second while paused: the recorder, stopped after the
    # probe last spun, may hold one or two more, after the same ones.
    ticking = '/diagnostics'
    steady = {t: n for t, n in probe.counts.items() if t != ticking}
    assert {t: counts.get(t, 0) for t in steady} == steady
    assert {t: received(recorder)[t] for t in steady} == steady
    assert 0 <= counts.get(ticking, 0) - probe.counts[ticking] <= 2
    payloads: dict[str, list[bytes]] = {}
    for message in read_messages(bag, list(SIM_TOPICS), decode=False):
        payloads.setdefault(message.topic, []).append(message.data)
    for topic in SIM_TOPICS:
        seen = probe.payloads[topic]
        assert payloads.get(topic, [])[:len(seen)] == seen, topic
        if topic != ticking:
            assert len(payloads.get(topic, [])) == len(seen), topic
    # From the very first message the simulator published (t = 0, once both matched), with
    # no gap in the 10 ms grid.
    stamps = [stamp_ns(m.message) for m in read_messages(bag, ['/joint_states'])]
    assert stamps[0] == 0
    assert stamps == [i * 10_000_000 for i in range(len(stamps))]
    first = json.loads(read_metadata_yaml(bag).custom_data['flapper_ros.first_sequence'])
    assert first['/joint_states'] == 1
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0


@pytest.mark.parametrize('run', [1, 2])
def test_a_change_in_the_first_periods_gives_two_labelled_segments(spawn, probe, tmp_path,
                                                                   run):
    bag = tmp_path / 'bag'
    recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, recorder, 'into ')
    sim = spawn('sim', '--paused', *WAIT_FOR, '--ros-args', '-p', 'real_time_factor:=0.0',
                '-p', 'step_count:=1500')
    # As `flapper demo` does: the sim holds time at 0 until the recorder is matched; start
    # once the recorder has its first messages (the latched ~/parameters, which holds only
    # the last set, and the state at 0 published when the hold ended).
    for topic in ('/joint_states', f'{NODE}/parameters', '/diagnostics'):
        wait_log(probe, recorder, f'first message on {topic} ')
    # 1.5 periods at K_g = 1.3, then K_g = 2.6 from t = 1.5 s: the change falls in the
    # second period, long before a snapshot fetched in wall time could see the old value.
    probe.call(Trigger, f'{NODE}/step', Trigger.Request())
    probe.set_parameters(stiffness=0.52)
    probe.pause(False)
    probe.spin_until(lambda: len(probe.payloads[f'{NODE}/mean_thrust']) >= 14, '14 periods')
    probe.pause(True)
    probe.quiet()
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE) == 0, recorder.log_path.read_text()
    analysis = analyze(bag)
    assert analysis.parameters_source.startswith("the simulator's /flapper_sim/parameters")
    first, second = analysis.segments
    assert first.parameters['stiffness'] == 0.26 and second.parameters['stiffness'] == 0.52
    assert (first.t_start, first.t_end, second.t_start) == (0.0, 1.5, 1.5)
    assert second.changed == {'stiffness': 0.52}
    # Nothing of the second regime is dropped silently: every period after the change
    # counts, the one holding it is the only one not steady, and the model agrees.
    assert second.settled and second.transient <= 1 + 2
    assert second.mean_thrust == pytest.approx(second.model_mean_thrust, rel=1e-4 + 1e-6)
    assert not analysis.warnings
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0


def test_sigkill_after_15_s_at_100_hz_loses_at_most_a_second(spawn, probe, tmp_path):
    bag = tmp_path / 'killed'
    recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, recorder, 'into ')
    spawn('sim', *WAIT_FOR)  # real time, 100 Hz, from t = 0 for both readers
    probe.spin_until(lambda: len(probe.payloads['/joint_states']) >= 1500, '15 s of data')
    recorder.kill()
    recorder.wait(timeout=DEADLINE)
    repair = subprocess.run([FLAPPER, 'bag', 'repair', str(bag)], capture_output=True,
                            text=True, timeout=DEADLINE)
    assert repair.returncode == 0, repair.stderr
    assert (bag / 'killed_0.mcap.orig').is_file()
    counts = readers_agree(bag)
    stamps = [stamp_ns(m.message) for m in read_messages(bag, ['/joint_states'])]
    # Every message up to 1 s (100 messages) before the kill, from the first one on.
    assert counts['/joint_states'] >= 1400
    assert stamps == [i * 10_000_000 for i in range(len(stamps))]
    # Byte for byte what the independent subscriber got.
    recorded = [m.data for m in read_messages(bag, ['/joint_states'], decode=False)]
    assert recorded == probe.payloads['/joint_states'][:len(recorded)]


def test_sigkill_at_1_khz_loses_at_most_a_second(spawn, probe, tmp_path):
    bag = tmp_path / 'killed'
    recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, recorder, 'into ')
    spawn('sim', '--ros-args', '-p', 'publish_rate:=1000.0')
    probe.spin_until(lambda: len(probe.payloads['/joint_states']) >= 6000, '6 s of data')
    killed = time.time_ns()
    recorder.kill()
    recorder.wait(timeout=DEADLINE)
    arrivals = probe.received_ns['/joint_states']
    # What DDS had delivered to the probe by the kill, the probe may not have taken yet.
    probe.spin_until(lambda: arrivals[-1] > killed, 'the probe to catch up with the kill')
    repair = subprocess.run([FLAPPER, 'bag', 'repair', str(bag)], capture_output=True,
                            text=True, timeout=DEADLINE)
    assert repair.returncode == 0, repair.stderr
    readers_agree(bag)
    recorded = [m.data for m in read_messages(bag, ['/joint_states'], decode=False)]
    # Without --wait-for neither reader need start at t = 0 (the topics are volatile); from
    # its first message on the bag has no gap in the 1 ms grid, and is byte for byte what
    # the probe got.
    stamps = [stamp_ns(m.message) for m in read_messages(bag, ['/joint_states'])]
    assert stamps == [stamps[0] + i * 1_000_000 for i in range(len(stamps))]
    first = re.search(r'first message on /joint_states \(sequence (\d+)\)',
                      recorder.log_path.read_text())
    # The recorder's first message is the bag's first: nothing of the start was lost later.
    assert first and stamps[0] == (int(first.group(1)) - 1) * 1_000_000
    # Byte for byte what the probe got (a starved probe may miss some: matched by stamp).
    seen = {stamp_ns(m): (data, at) for m, data, at in zip(
        probe.messages('/joint_states'), probe.payloads['/joint_states'], arrivals)}
    assert all(seen[stamp][0] == data for stamp, data in zip(stamps, recorded)
               if stamp in seen)
    # Every message that had arrived a second before the kill is in the bag: the first one
    # missing that the probe has (or, if it has none of them, the last one kept that it
    # has) arrived less than a second before it.  A starved probe misses some of either.
    missing = [s for s in seen if s > stamps[-1]]
    after = seen[min(missing)] if missing else seen[max(s for s in seen if s <= stamps[-1])]
    gap = killed - after[1]
    print(f'recovered {len(recorded)} messages from t = {stamps[0] / 1e9:.3f} s; the probe '
          f'had {sum(t <= killed for t in arrivals)}; the first missing one arrived '
          f'{gap / 1e9:.3f} s before the kill')
    assert gap <= 1_000_000_000
