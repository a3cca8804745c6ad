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
- SIGKILL after 6 s at 100 Hz: ``flapper bag repair`` recovers at least 5 s of messages
  (chunks are closed once a second, so 6 s spans several and proves the bound as a longer
  run would); at 1 kHz after 6 s, every message that arrived up to a second before the
  kill, judged by the DDS arrival times an independent subscriber logs.
"""

from __future__ import annotations

import json
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from bag_readers import readers_agree
from flapper_ros.analysis.periods import analyze
from flapper_ros.bag.format import read_metadata_yaml
from flapper_ros.bag.reader import read_messages
from flapper_ros.core.parameters import PARAMETERS
from probes import message_ns, NODE, SIM_TOPICS, truth_probe, WAIT_FOR, wait_log, WireProbe
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

DEADLINE = 120.0
FLAPPER = str(Path(sys.executable).with_name('flapper'))
PROBE = truth_probe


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
    assert first.node == NODE and message_ns(first) == 0
    values = {p.name: Parameter.from_parameter_msg(p).value for p in first.new_parameters}
    assert {row.name for row in PARAMETERS} <= set(values) and 'use_sim_time' in values
    assert values['step_count'] == 250 and values['stiffness'] == pytest.approx(0.26)
    probe.call(Trigger, f'{NODE}/step', Trigger.Request())
    probe.set_parameters(stiffness=0.52)
    probe.spin_until(lambda: len(probe.payloads[f'{NODE}/parameters']) >= 2, 'the change')
    changed = probe.messages(f'{NODE}/parameters')[-1]
    # In force from the step after the 250 taken: stamped with that simulated time.
    assert message_ns(changed) == 250 * 1_000_000
    assert {p.name: Parameter.from_parameter_msg(p).value
            for p in changed.new_parameters}['stiffness'] == 0.52
    probe.call(Trigger, f'{NODE}/reset', Trigger.Request())
    probe.spin_until(lambda: len(probe.payloads[f'{NODE}/parameters']) >= 3, 'the reset')
    assert message_ns(probe.messages(f'{NODE}/parameters')[-1]) == 250 * 1_000_000
    # /diagnostics: simulated time and the frame.  Once a wall second: the first to arrive
    # may be from before the step (stamped 0), or from within it (~/step hands the executor
    # back between slices; under load a slice ended at 220 ms); the clock then stays at the
    # step's end (a reset restarts the flapper, not the clock), so one stamped there comes.

    def stamped_at_the_step() -> bool:
        return any(message_ns(m) == 250 * 1_000_000 for m in probe.messages('/diagnostics'))
    probe.spin_until(stamped_at_the_step, 'diagnostics stamped at the end of the step')
    stamps = [message_ns(m) for m in probe.messages('/diagnostics')]
    # Each at a whole step of the step's 250, in order.
    assert set(stamps) <= {i * 1_000_000 for i in range(251)} and stamps == sorted(stamps)
    assert {m.header.frame_id for m in probe.messages('/diagnostics')} == {'flapper_base'}
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0


@pytest.mark.parametrize('busy', [False, True], ids=['idle', 'busy'])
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
    assert probe.pause(True).success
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
    stamps = [message_ns(m.message) for m in read_messages(bag, ['/joint_states'])]
    assert stamps[0] == 0
    assert stamps == [i * 10_000_000 for i in range(len(stamps))]
    first = json.loads(read_metadata_yaml(bag).custom_data['flapper_ros.first_sequence'])
    assert first['/joint_states'] == 1
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0


def test_a_change_in_the_first_periods_gives_two_labelled_segments(spawn, probe, tmp_path):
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
    assert probe.pause(False).success
    probe.spin_until(lambda: len(probe.payloads[f'{NODE}/mean_thrust']) >= 14, '14 periods')
    assert probe.pause(True).success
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


def test_sigkill_after_6_s_at_100_hz_loses_at_most_a_second(spawn, probe, tmp_path):
    bag = tmp_path / 'killed'
    recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, recorder, 'into ')
    spawn('sim', *WAIT_FOR)  # real time, 100 Hz, from t = 0 for both readers
    probe.spin_until(lambda: len(probe.payloads['/joint_states']) >= 600, '6 s of data')
    recorder.kill()
    recorder.wait(timeout=DEADLINE)
    repair = subprocess.run([FLAPPER, 'bag', 'repair', str(bag)], capture_output=True,
                            text=True, timeout=DEADLINE)
    assert repair.returncode == 0, repair.stderr
    assert (bag / 'killed_0.mcap.orig').is_file()
    counts = readers_agree(bag)
    stamps = [message_ns(m.message) for m in read_messages(bag, ['/joint_states'])]
    # Every message up to 1 s (100 messages) before the kill, from the first one on.
    assert counts['/joint_states'] >= 500
    assert stamps == [i * 10_000_000 for i in range(len(stamps))]
    # Byte for byte what the independent subscriber got.
    recorded = [m.data for m in read_messages(bag, ['/joint_states'], decode=False)]
    assert recorded == probe.payloads['/joint_states'][:len(recorded)]


@pytest.fixture
def joint_probe(rclpy_context):
    """
    Yield a truth probe of ``/joint_states`` alone, all the test compares.

    At 1 kHz the truth probe's three streams (``/joint_states``, ``~/thrust``, ``/clock``)
    were 3000 executor turns a second in this Python process: at a load average of 20 it
    took the 6000th ``/joint_states`` message when the sim had published 20 000 to 31 000,
    and the test took 180 to 350 s (issue 25).
    """
    made = WireProbe(rclpy_context, {'/joint_states': JointState}, 'joint_probe',
                     deadline=120.0)
    yield made
    made.close()


# Under load the 6 s of data can take minutes (below); the rest takes seconds.
@pytest.mark.timeout(600)
def test_sigkill_at_1_khz_loses_at_most_a_second(spawn, joint_probe, tmp_path):
    probe = joint_probe
    bag = tmp_path / 'killed'
    recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, recorder, 'into ')
    spawn('sim', '--ros-args', '-p', 'publish_rate:=1000.0')
    # Paced, the sim gives up simulated time that a loaded machine leaves it no CPU for: at
    # a load average of 19 (two busy processes beside it) it published 50 to 60 messages a
    # wall second, and the 6 s of data took 110 s, past a fixed 120 s budget once (issue 25).
    # So the wait fails only if the data stop coming.
    got = probe.payloads['/joint_states']
    while len(got) < 6000:
        before = len(got)
        probe.spin_until(lambda: len(got) > before, f'more than {before} of the 6 s of data',
                         timeout=60.0)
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
    stamps = [message_ns(m.message) for m in read_messages(bag, ['/joint_states'])]
    assert stamps == [stamps[0] + i * 1_000_000 for i in range(len(stamps))]
    first = re.search(r'first message on /joint_states \(sequence (\d+)\)',
                      recorder.log_path.read_text())
    # The recorder's first message is the bag's first: nothing of the start was lost later.
    assert first and stamps[0] == (int(first.group(1)) - 1) * 1_000_000
    # Byte for byte what the probe got (a starved probe may miss some: matched by stamp).
    seen = {message_ns(m): (data, at) for m, data, at in zip(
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
