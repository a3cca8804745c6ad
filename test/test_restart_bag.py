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
A recording that spans a restart of the simulator, as processes through DDS (issue 25).

The recorder runs throughout; a first sim at ``stiffness`` 0.26 (``K_g`` 1.3) runs 7.3 s of
simulated time and is stopped, by SIGINT or by SIGKILL (which leaves its last period
unfinished and says nothing); a second at 0.052 (``K_g`` 0.26) runs 16 s.  The analysis must
give two segments, each of one run, each labelled with its own run's parameters and
holding exactly the period means that run published (as an independent subscriber saw
them), the first ending at its run's last message; and it must say the bag holds two runs.
Each sim's identity (``run_id``, ``run_started``) is read-only, drawn anew at each start,
and in its ``~/parameters`` and its diagnostics.
"""

from __future__ import annotations

import json
from pathlib import Path
import signal
import subprocess
import sys

from flapper_ros.analysis.periods import analyze
from flapper_ros.analysis.runs import identity
from probes import message_ns, NODE, truth_probe, WAIT_FOR, wait_log, WireProbe
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

DEADLINE = 120.0
FLAPPER = str(Path(sys.executable).with_name('flapper'))
PROBE = truth_probe
SET = f'{NODE}/parameters'
MEAN = f'{NODE}/mean_thrust'
# Each sim holds time at 0 until the recorder and the probe are matched (volatile topics).
UNPACED = ('--paused', *WAIT_FOR, '--ros-args', '-p', 'real_time_factor:=0.0')


def run_ids(probe: WireProbe) -> list[str]:
    """Return the run ids of the sets the probe received, each once, in order."""
    found: list[str] = []
    for event in probe.messages(SET):
        run_id = identity(event)[0]
        if run_id is not None and run_id not in found:
            found.append(run_id)
    return found


def means(probe: WireProbe) -> list[float]:
    return [-m.wrench.force.x for m in probe.messages(MEAN)]


def step(probe: WireProbe, before: int) -> None:
    """Step the sim once its hold is over: its state at 0 follows ``before`` joint states."""
    probe.spin_until(lambda: len(probe.payloads['/joint_states']) > before, 'the state at 0')
    assert probe.call(Trigger, f'{NODE}/step', Trigger.Request()).success


@pytest.mark.parametrize('stop', [signal.SIGINT, signal.SIGKILL], ids=['sigint', 'sigkill'])
def test_a_restart_of_the_sim_gives_each_run_its_own_segment(spawn, probe, tmp_path, stop):
    bag = tmp_path / 'bag'
    recorder = spawn('recorder', '-o', str(bag))
    wait_log(probe, recorder, 'into ')
    first = spawn('sim', *UNPACED, '-p', 'step_count:=7300')
    probe.spin_until(lambda: run_ids(probe), 'the first run id')
    step(probe, 0)
    probe.spin_until(lambda: len(means(probe)) == 7, "the first run's 7 periods")
    # Killed, the sim takes with it what no reader has matched yet: so first every topic
    # the analysis reads is matched by the recorder (it logs its first message).
    for topic in ('/joint_states', f'{NODE}/thrust', MEAN, SET):
        wait_log(probe, recorder, f'first message on {topic} ')
    probe.quiet()
    diagnosed = probe.spin_until(lambda: probe.messages('/diagnostics'), 'diagnostics')
    values = {kv.key: kv.value for kv in diagnosed[-1].status[0].values}
    assert values['run id'] == run_ids(probe)[0] and values['run started'].endswith('Z')
    first.send_signal(stop)
    assert first.wait(timeout=DEADLINE) == (0 if stop == signal.SIGINT else -stop)
    first_means = means(probe)
    last_stamp = max(message_ns(m) for m in probe.messages('/joint_states'))
    assert last_stamp == 7_300_000_000

    second = spawn('sim', *UNPACED, '-p', 'step_count:=16000', '-p', 'stiffness:=0.052')
    probe.spin_until(lambda: len(run_ids(probe)) == 2, 'a second run id')
    step(probe, 731)
    probe.spin_until(lambda: len(means(probe)) == 7 + 16, "the second run's 16 periods")
    probe.quiet()
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE) == 0, recorder.log_path.read_text()
    second.send_signal(signal.SIGINT)
    assert second.wait(timeout=DEADLINE) == 0

    ids = run_ids(probe)
    analysis = analyze(bag, samples=True)
    assert [(r.index, r.run_id) for r in analysis.runs] == [(0, ids[0]), (1, ids[1])]
    a, b = analysis.segments
    assert (a.run, a.run_id, b.run, b.run_id) == (0, ids[0], 1, ids[1])
    assert a.config.K == pytest.approx(1.3) and b.config.K == pytest.approx(0.26)
    assert a.parameters['stiffness'] == 0.26 and b.parameters['stiffness'] == 0.052
    # Exactly each run's own period means, none of the other's.
    assert [p.reported for p in a.periods] == first_means
    assert [p.reported for p in b.periods] == means(probe)[7:]
    # The first run's segment ends at its last message, the second starts from 0.
    assert (a.t_start, a.t_end) == (0.0, pytest.approx(7.3, abs=1e-9))
    assert (b.t_start, b.t_end) == (0.0, pytest.approx(16.0, abs=1e-9))
    for segment in (a, b):
        assert segment.settled
        assert segment.mean_thrust == pytest.approx(segment.model_mean_thrust, rel=2e-4)
    assert not analysis.warnings
    # The table says it, and the CLI (the table's topics only) agrees.
    done = subprocess.run([FLAPPER, 'analyze', str(bag)], capture_output=True, text=True,
                          timeout=DEADLINE)
    assert done.returncode == 0, done.stderr
    assert 'runs: 2 runs of the simulator' in done.stdout
    assert f'run 1 (id {ids[1]}, started ' in done.stdout
    document = json.loads(subprocess.run(
        [FLAPPER, 'analyze', str(bag), '--json'], capture_output=True, text=True,
        timeout=DEADLINE, check=True).stdout)
    assert document['several_runs'] is True
    assert [(s['run_id'], s['K']) for s in document['segments']] == [
        (ids[0], pytest.approx(1.3)), (ids[1], pytest.approx(0.26))]


def test_the_run_identity_is_drawn_at_start_and_read_only(spawn, probe):
    # An override is ignored: the identity is drawn, never configured.
    spawn('sim', *UNPACED, '-p', 'run_id:=mine')
    probe.spin_until(lambda: run_ids(probe), 'the run id')
    (run_id,) = run_ids(probe)
    assert run_id != 'mine' and len(run_id) == 16 and int(run_id, 16) >= 0
    got = probe.call(GetParameters, f'{NODE}/get_parameters',
                     GetParameters.Request(names=['run_id', 'run_started']))
    assert [v.string_value for v in got.values][0] == run_id
    assert got.values[1].string_value.endswith('Z')
    request = SetParameters.Request(parameters=[Parameter('run_id', value='x').to_parameter_msg()])
    (result,) = probe.call(SetParameters, f'{NODE}/set_parameters', request).results
    assert not result.successful and 'read-only' in result.reason
