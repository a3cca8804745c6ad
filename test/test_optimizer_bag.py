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
A bag of an optimisation run: the sim, the optimizer and the recorder as processes, over DDS.

The sim runs at ``real_time_factor`` 0 and ``b = 1`` from ``K_g = 0.5``; the recorder, started
first, records its topics and the optimizer's ``~/probe``; the optimizer tunes the stiffness
on a small budget, the sim paused until the recorder has its first probe.  The bag analyses
into one segment per probe (after the one the sim ran before the search), with each probe's
value, in order, and each segment's steady mean thrust is the core's at that stiffness;
``flapper analyze --plot`` draws the search's convergence from the same numbers.  Nothing
waits on wall time except the deadlines that turn a hang into a failure.
"""

from __future__ import annotations

import json
from pathlib import Path
import signal
import subprocess
import sys
import time

from flapper_ros.analysis.convergence import convergence
from flapper_ros.analysis.periods import analyze
from flapper_ros.bag.reader import read_messages
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import steady_mean_thrust
from geometry_msgs.msg import WrenchStamped
from probes import NodeProbe, seconds, wait_log
import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import DurabilityPolicy, QoSProfile

CONFIG = FlapperConfig()
START = 0.5 * CONFIG.torque_scale  # K_g = 0.5: the search climbs from the start
DEADLINE = 120.0                   # a hung wait fails, within pytest's timeout
FLAPPER = str(Path(sys.executable).with_name('flapper'))
SIM_TOPICS = ['/joint_states', '/flapper_sim/thrust', '/flapper_sim/mean_thrust',
              '/flapper_sim/parameters']
# Periods of the sim recorded after the search's last change, and before its start.
AFTER = 10
BEFORE = 30


class Clock(NodeProbe):
    """Follows the sim's simulated time through its ``~/mean_thrust`` and ``~/parameters``."""

    def __init__(self, context) -> None:
        super().__init__(context, 'clock_watcher', deadline=DEADLINE)
        # ~/mean_thrust is a stream (volatile), ~/parameters latched (transient local).
        self.period_ends: list[float] = []
        self.changes: list[float] = []
        self.node.create_subscription(
            WrenchStamped, '/flapper_sim/mean_thrust',
            lambda m: self.period_ends.append(seconds(m.header.stamp)), QoSProfile(depth=100))
        self.node.create_subscription(
            ParameterEvent, '/flapper_sim/parameters',
            lambda m: self.changes.append(seconds(m.stamp)),
            QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL))


PROBE = Clock


@pytest.fixture
def optimisation_bag(spawn, probe, tmp_path) -> tuple[Path, list[float], str]:
    """Record a short optimizer run; return the bag, the probes it holds and the log."""
    assert CONFIG.b == 1.0
    bag = tmp_path / 'search'
    # /optimizer/probe without a type: subscribed once discovered, matching its latched
    # QoS, so the probes published before the match come with the publisher's history.
    recorder = spawn('recorder', '-o', str(bag), *SIM_TOPICS, '/optimizer/probe')
    wait_log(probe, recorder, 'into ')
    # Held at time 0 until the recorder is matched: the bag has the run from its start.
    sim = spawn('sim', '--wait-for', *SIM_TOPICS[:3], '--wait-for-node', 'flapper_recorder',
                '--ros-args', '-p', 'real_time_factor:=0.0', '-p', f'stiffness:={START!r}')
    for topic in ('/flapper_sim/parameters', '/flapper_sim/mean_thrust'):
        wait_log(probe, recorder, f'first message on {topic} ')
    # At real_time_factor 0 the search takes a second or less: hold the sim until the recorder
    # has the optimizer's first probe, or the optimizer may have exited before the recorder
    # discovered its topic.  Later probes then reach a recorder already matched.
    # Before that, the run from rest settles for the long first segment.
    probe.spin_until(lambda: probe.period_ends and probe.period_ends[-1] >= BEFORE,
                     f'{BEFORE} periods before the search')
    assert probe.pause(True).success
    # Default initial (the value in force) and a budget of about six probes.
    optimizer = spawn('optimizer', '--once', '--ros-args', '-p', 'max_periods:=24')
    wait_log(probe, recorder, 'first message on /optimizer/probe ')
    assert probe.pause(False).success
    probe.spin_until(lambda: optimizer.poll() is not None, 'the optimizer to finish')
    log = optimizer.log_path.read_text()
    assert optimizer.returncode in (0, 1) and 'Traceback' not in log, log
    # The last change, and AFTER periods of the value found, in the bag.
    probe.spin_until(lambda: probe.period_ends and probe.changes
                     and probe.period_ends[-1] >= probe.changes[-1] + AFTER,
                     f'{AFTER} periods after the last change')
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE) == 0, recorder.log_path.read_text()
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=DEADLINE) == 0
    probes = [m.message.data for m in read_messages(bag, ['/optimizer/probe'])]
    return bag, probes, log


def test_one_segment_per_probe_at_the_cores_thrust(optimisation_bag, tmp_path):
    bag, probes, log = optimisation_bag
    result = json.loads([line for line in log.splitlines() if line.startswith('{')][-1])
    # Every probe, the final value included (the optimizer sets and publishes it last); the
    # first is the value in force, through the search's log scale.
    assert len(probes) >= 4 and probes[-1] == result['value']
    assert probes[0] == pytest.approx(START, rel=1e-12)
    analysis = analyze(bag)
    segments = analysis.segments
    print(f'{len(probes)} probes, {len(segments)} segments; stiffness '
          + ', '.join(f'{s.parameters["stiffness"]:.5g}' for s in segments))
    # The sim's run before the search, then one segment per probe, in order: also the first
    # probe, of the value already in force, which the sim announces again as for a reset.
    assert len(segments) == len(probes) + 1
    assert segments[0].t_start == 0.0 and segments[0].parameters['stiffness'] == START
    assert [s.parameters['stiffness'] for s in segments[1:]] == probes
    assert not [w for w in analysis.warnings if 'no parameter change' in w]
    for segment in segments:
        expected = steady_mean_thrust(CONFIG.replace(stiffness=segment.parameters['stiffness']))
        assert segment.model_mean_thrust == pytest.approx(expected, rel=1e-6)
        # A probe's segment holds the period of the change and settle_periods (1) +
        # average_periods (2) more, or a few more when the optimizer answered late.  After a
        # change the transient falls fast (K_g from 3.1 to 1.5: 19 % off in the period of the
        # change, 1e-5 in the next; from 0.7 to 1.25: 9 %, then 0.13 %), from rest more
        # slowly (7 %, 1.5 %, 0.3 %, 0.05 %), and the analysis drops the periods outside its
        # noise band: 0.5 % bounds what the first periods can leave in a short segment.  The
        # long ones (before and after the search) settle to the criterion's 1e-4.
        assert segment.steady, segment.to_dict()
        long = len(segment.periods) >= AFTER
        assert segment.mean_thrust == pytest.approx(expected, rel=2e-4 if long else 5e-3), (
            segment.index, segment.periods)

    # The figure's numbers are the segments', and it is written.
    search = convergence(analysis)
    assert search is not None
    assert list(search.stiffness) == [s.parameters['stiffness'] for s in segments]
    assert list(search.mean_thrust) == [s.mean_thrust for s in segments]
    out = tmp_path / 'plots'
    started = time.monotonic()
    run = subprocess.run([FLAPPER, 'analyze', str(bag), '--plot', str(out)],
                         capture_output=True, text=True, timeout=DEADLINE)
    print(f'flapper analyze --plot took {time.monotonic() - started:.1f} s')
    assert run.returncode == 0, run.stderr
    assert (out / 'convergence.png').read_bytes().startswith(b'\x89PNG')
