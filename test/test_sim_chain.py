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
The N-link flapper in the ``sim`` node (issue 14): ``links`` and ``stiffness_profile``.

As test_sim_node.py: the installed executable in its own process, driven through its real
parameter services.  The joints published are checked against the spring law (effort =
``-N p_i stiffness`` times the joint angle) and the geometry (links of ``L/N``), the mean
thrust against the chain core's periodic steady state (:func:`flapper_ros.core.chain.
chain_mean_thrust`, computed independently of the stepping), and a recorded bag against the
analysis.  Chains run in the viscous fluid of ``config/viscous.yaml`` (K_v = 1/3, flexible)
unless said otherwise.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import re
import signal
import time

from flapper_ros.analysis.periods import analyze
from flapper_ros.core.chain import chain_mean_thrust, chain_model, config_chain
from flapper_ros.core.parameters import FlapperConfig, MAX_LINKS
from flapper_ros.core.urdf import flapper_urdf
from probes import (CONFIG, diagnostics_values, FAST, load_file, NODE, seconds, SimProbe, start,
                    when)
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter, parameter_dict_from_yaml_file

VISCOUS_FILE = CONFIG / 'viscous.yaml'
VISCOUS = {n: Parameter.from_parameter_msg(m).value for n, m in parameter_dict_from_yaml_file(
    str(VISCOUS_FILE), use_wildcard=True).items()}
VISCOUS_CONFIG = FlapperConfig(**{f: VISCOUS[f] for f in FlapperConfig.__dataclass_fields__})
# Measured: from the second period on the node's period means are within 2e-7 (viscous) and
# 7e-7 (granular) of the core's periodic state at 1 ms steps; 1e-4 leaves the chain core
# room to change its numerics without hiding a wrong model (a link more moves F by 10 %).
RTOL = 1e-4


@pytest.fixture(scope='module', autouse=True)
def compiled_chain_kernels():
    """
    Compile the chain's kernels into numba's disk cache before a node needs them.

    On a fresh checkout (or after chain/kernels.py changed) the first chain a process builds
    compiles them, which takes up to a minute on a loaded machine: a node would answer its
    first ``links`` change only then.  Its processes load the cache in about a second.
    """
    for medium in ('granular', 'viscous'):
        chain_mean_thrust(chain_model(medium, 1.0, 1.3, 2), rtol=1e-3)


def chain_thrust(config: FlapperConfig, links: int, profile: tuple[float, ...] = ()) -> float:
    """Return the chain core's steady mean thrust F [N] (periodic orbit, not stepping)."""
    chain = config_chain(config.replace(links=links, stiffness_profile=profile))
    return chain_mean_thrust(chain).mean_thrust * config.force_scale


def states_named(probe: SimProbe, names: list[str], after: float = -1.0) -> list:
    return [m for m in probe.received['/joint_states'] if list(m.name) == names
            and m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec > after]


def hinges(links: int) -> list[str]:
    return [f'hinge_{i}' for i in range(links)] + ['drive']


def test_links_and_profile_at_runtime_change_the_joints(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', '--params-file', str(VISCOUS_FILE), *FAST)
    probe.resume()
    probe.spin_until(lambda: states_named(probe, ['hinge', 'drive']))
    stiffness = VISCOUS['stiffness']

    changed = probe.change('links', 3)
    states = probe.spin_until(lambda: states_named(probe, hinges(3), after=changed + 0.5))
    # Efforts are the springs' torques: -N p_i stiffness times each joint's angle.
    for state in states:
        for i in range(3):
            assert state.effort[i] == pytest.approx(-3 * stiffness * state.position[i],
                                                    rel=1e-12)
    assert any(abs(s.position[1]) > 1e-3 for s in states)  # the chain does bend

    # The markers draw the chain: the driven end, two joints and the tip, L/3 apart.
    def chain_marker():
        for array in probe.received[f'{NODE}/markers']:
            strip = array.markers[0]
            if len(strip.points) == 4:
                return strip
    strip = probe.spin_until(chain_marker)
    for a, b in zip(strip.points, strip.points[1:]):
        assert math.hypot(b.x - a.x, b.y - a.y) == pytest.approx(VISCOUS['length'] / 3)

    changed = probe.change('stiffness_profile', [1.0, 2.0, 4.0])
    states = probe.spin_until(lambda: states_named(probe, hinges(3), after=changed + 0.5))
    for state in states:
        for i, factor in enumerate((1.0, 2.0, 4.0)):
            assert state.effort[i] == pytest.approx(-3 * factor * stiffness * state.position[i],
                                                    rel=1e-12)
    assert probe.get('stiffness_profile') == {'stiffness_profile': [1.0, 2.0, 4.0]}

    # Back to one link: the rod of today, its joints as before.  The clock never went back.
    probe.pause(True)
    assert probe.set_parameter('stiffness_profile', []).successful
    changed = probe.change('links', 1)
    probe.spin_until(lambda: states_named(probe, ['hinge', 'drive'], after=changed))
    stamps = [m.clock.sec * 10**9 + m.clock.nanosec for m in probe.received['/clock']]
    assert stamps == sorted(stamps)


@pytest.mark.parametrize('medium,links', [('viscous', 3), ('viscous', 5), ('granular', 3)])
def test_a_chains_mean_thrust_is_the_cores(spawn, probe, medium, links):
    if medium == 'viscous':
        config, args = VISCOUS_CONFIG, ('--params-file', str(VISCOUS_FILE))
    else:
        config, args = FlapperConfig(), ()
    start(spawn, probe, '--ros-args', *args, *FAST, '-p', f'links:={links}')
    expected = chain_thrust(config, links)
    assert expected > 0
    assert probe.settled_mean(after=2.0, rtol=1e-6) == pytest.approx(expected, rel=RTOL)
    # Not the rod's: distributed flexibility changes the thrust by far more than RTOL.
    assert abs(chain_thrust(config, 1) - expected) > 100 * RTOL * expected


def test_a_profile_gives_the_cores_thrust_for_it(spawn, probe):
    start(spawn, probe, '--ros-args', '--params-file', str(VISCOUS_FILE), *FAST,
          '-p', 'links:=3', '-p', 'stiffness_profile:=[1, 2, 3]')   # integers taken too
    assert probe.get('stiffness_profile') == {'stiffness_profile': [1.0, 2.0, 3.0]}
    expected = chain_thrust(VISCOUS_CONFIG, 3, (1.0, 2.0, 3.0))
    assert probe.settled_mean(after=2.0, rtol=1e-6) == pytest.approx(expected, rel=RTOL)
    assert abs(chain_thrust(VISCOUS_CONFIG, 3) - expected) > 100 * RTOL * expected


REJECTED = [
    ('links', 0, rf'^Parameter links out of range\. Min: 1, Max: {MAX_LINKS}, value: 0$'),
    ('links', MAX_LINKS + 1,
     rf'^Parameter links out of range\. Min: 1, Max: {MAX_LINKS}, value: {MAX_LINKS + 1}$'),
    ('links', 2.0, 'Wrong parameter type'),
    ('stiffness_profile', [1.0, 2.0], r'stiffness_profile needs one factor per link, 3 for '
                                      r'links = 3 .*got 2'),
    ('stiffness_profile', [1.0, -2.0, 3.0], r'stiffness_profile\[1\] must be finite and > 0'),
    ('stiffness_profile', [1.0, math.nan, 3.0], r'stiffness_profile\[1\] must be finite'),
    ('stiffness_profile', [1.0, 0.0, 3.0], r'stiffness_profile\[1\] must be finite and > 0'),
    ('stiffness_profile', [1.0, math.inf, 3.0], r'stiffness_profile\[1\] must be finite'),
    ('stiffness_profile', ['stiff'] * 3, 'Wrong parameter type'),
    ('waveform', 'tanh', 'links > 1 needs waveform sine'),
]


def test_bad_chain_values_are_refused_and_the_sim_goes_on(spawn, probe, tmp_path):
    urdf = pytest.importorskip('urdf_parser_py.urdf')
    start(spawn, probe, '--ros-args', '--params-file', str(VISCOUS_FILE), *FAST,
          '-p', 'links:=3')
    probe.spin_until(lambda: states_named(probe, hinges(3)))
    for name, value, reason in REJECTED:
        result = probe.set_parameter(name, value)
        assert not result.successful, (name, value)
        assert re.search(reason, result.reason), (name, value, result.reason)
    assert probe.get('links', 'stiffness_profile') == {'links': 3, 'stiffness_profile': []}
    # Still running, as three links.
    clock = probe.latest_stamp()
    probe.spin_until(lambda: states_named(probe, hinges(3), after=clock + 1.0))

    # As `ros2 param load` sends a file: one request, checked as a whole.  A new N with its
    # profile loads although the profile alone (or N alone) breaks the rule with the other.
    path = tmp_path / 'chain.yaml'
    path.write_text('/flapper_sim:\n  ros__parameters:\n'
                    '    links: 4\n    stiffness_profile: [1.0, 1.5, 2.0, 2.5]\n')
    results = load_file(probe, path)
    assert [r.successful for r in results] == [True, True], results
    assert probe.get('links', 'stiffness_profile') == {
        'links': 4, 'stiffness_profile': [1.0, 1.5, 2.0, 2.5]}
    clock = probe.latest_stamp()
    (state, *_) = probe.spin_until(lambda: states_named(probe, hinges(4), after=clock + 1.0))
    # The chain's URDF has the joints the sim publishes.
    robot = urdf.URDF.from_xml_string(flapper_urdf(VISCOUS_CONFIG, links=4))
    moving = {j.name: j.type for j in robot.joints if j.type != 'fixed'}
    assert set(moving) == set(state.name)
    assert {moving[name] for name in state.name if name != 'drive'} == {'revolute'}
    # A file wrong as a whole: the profile that breaks the rule is refused, with the rule.
    path.write_text('/**:\n  ros__parameters:\n    links: 2\n'
                    '    stiffness_profile: [1.0, 1.0, 1.0]\n')
    results = load_file(probe, path)
    assert [r.successful for r in results] == [False, False], results
    assert 'needs one factor per link' in results[0].reason
    assert probe.get('links') == {'links': 4}
    path.write_text('/**:\n  ros__parameters:\n    stiffness_profile: []\n    links: 2\n')
    assert [r.successful for r in load_file(probe, path)] == [True, True]
    clock = probe.latest_stamp()
    probe.spin_until(lambda: states_named(probe, hinges(2), after=clock + 1.0))


def test_a_change_of_links_restarts_the_flapper_and_not_the_clock(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', '--params-file', str(VISCOUS_FILE), *FAST,
          '-p', 'step_count:=250')
    assert probe.trigger('step').success
    assert when(probe.trigger('step').message) == (0.5, 0.5)
    assert probe.set_parameter('links', 2).successful
    # The flapper's own time starts again (a reset of its state); the clock goes on.
    response = probe.trigger('step')
    assert when(response.message) == (pytest.approx(0.25), pytest.approx(0.75))
    events = probe.spin_until(lambda: [
        m for m in probe.received['/diagnostics'] for s in m.status
        if s.name == 'flapper_sim: simulation'
        and {kv.key: kv.value for kv in s.values}.get('links') == '2'])
    assert events


def test_a_soft_chains_start_does_not_stop_the_flapper(spawn, probe):
    # Granular, K_g = 0.1, N = 10: the orbit a chain starts on takes seconds to find (see
    # chain.start_orbit).  The flapper goes on meanwhile: while a change to 10 links is
    # checked, and while ~/reset finds the orbit of a stiffness set since.
    def soft(K: float) -> float:  # noqa: N803
        return FlapperConfig().with_dimensionless(1.0, K).stiffness

    def published_during(call, names: list[str]):
        """Return ``call()`` and the states named ``names`` stamped after it began."""
        # A probe reading 7 topics at 500 Hz falls seconds behind on a loaded machine.
        probe.spin_until(lambda: states_named(probe, names), timeout=180.0)
        began = seconds(states_named(probe, names)[-1].header.stamp)
        result = call()
        return result, states_named(probe, names, after=began)

    start(spawn, probe, '--ros-args', '-p', f'stiffness:={soft(0.1)}',
          '-p', 'real_time_factor:=5.0')
    # The orbit takes 7 s of CPU time, and a loaded machine stretches that fourfold or more.
    result, during = published_during(lambda: probe.set_parameter('links', 10, timeout=180.0),
                                      ['hinge', 'drive'])
    assert result.successful, result.reason
    assert len(during) >= 20
    assert probe.set_parameter('stiffness', soft(0.12)).successful
    response, during = published_during(lambda: probe.trigger('reset', timeout=180.0),
                                        hinges(10))
    assert response.success, response.message
    # Before, the reset held the stepping's lock throughout: 2 states came, against 351 now.
    assert len(during) >= 20


def logged(probe: SimProbe, proc, text: str) -> None:
    """Wait until ``text`` is in the log of ``proc`` (which must still run meanwhile)."""
    def seen():
        log = proc.log_path.read_text()
        assert text in log or proc.poll() is None, log
        return text in log
    probe.spin_until(seen, timeout=120.0)


def test_a_chain_bag_is_analysed_against_the_chain_model(spawn, probe, tmp_path):
    bag = tmp_path / 'bag'
    recorder = spawn('recorder', '-o', str(bag))
    logged(probe, recorder, 'into ')
    # As `flapper demo` does: the paused simulator holds its first state until the recorder
    # is matched (the data topics keep no history for late joiners), then runs once the
    # recorder has its first messages.
    sim = start(spawn, probe, '--paused', '--wait-for', '/joint_states', '--wait-for-node',
                'flapper_recorder', '--ros-args', '--params-file', str(VISCOUS_FILE), *FAST,
                '-p', 'links:=3')
    for topic in (f'{NODE}/parameters', '/joint_states'):
        logged(probe, recorder, f'first message on {topic} ')
    probe.resume()
    probe.spin_until(lambda: len(probe.means()) >= 8)
    assert probe.pause(True).success
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=60) == 0, recorder.log_path.read_text()
    expected = chain_thrust(VISCOUS_CONFIG, 3)
    for periods in ('auto', 'joint'):   # the simulator's period means, or theta's crossings
        analysis = analyze(bag, periods=periods)
        (segment,) = analysis.segments
        assert segment.parameters['links'] == 3
        assert segment.model_mean_thrust == pytest.approx(expected, rel=1e-9)
        assert segment.settled
        # Sampled at 100 Hz the period means are the trapezoid rule's (0.3 % at worst).
        tolerance = RTOL if periods == 'auto' else 5e-3
        assert segment.mean_thrust == pytest.approx(expected, rel=tolerance), periods
    assert not analysis.warnings
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=60) == 0


def test_one_link_with_a_profile_is_the_rod_on_the_scaled_spring(spawn, probe):
    from flapper_ros.core.thrust import steady_mean_thrust

    start(spawn, probe, '--ros-args', *FAST, '-p', 'stiffness_profile:=[2.0]')
    states = probe.spin_until(lambda: states_named(probe, ['hinge', 'drive'], after=0.5))
    for state in states:
        assert state.effort[0] == pytest.approx(-2 * 0.26 * state.position[0], rel=1e-12)
    expected = steady_mean_thrust(FlapperConfig(stiffness=0.52))
    assert probe.settled_mean(after=2.0) == pytest.approx(expected, rel=1e-3)


def soft_granular(amplitude: float, stiffness: float) -> tuple[str, ...]:
    return ('-p', f'amplitude:={amplitude}', '-p', f'stiffness:={stiffness}')


def test_a_soft_chains_links_change_is_answered_within_its_bound(spawn, probe):
    # Issue 25: at b = 0.5, K_g = 5e-4 the 10-link orbit takes minutes (or never comes); its
    # search ran in the executor's thread, so nothing else was served and the answer never
    # came.  It is now found in the background within --orbit-time-limit: the node serves
    # its other parameter services meanwhile, /joint_states keeps flowing, and the change is
    # answered, refused with the reason if the orbit was not found in time.
    limit = 3.0
    proc = start(spawn, probe, '--orbit-time-limit', str(limit), '--ros-args',
                 *soft_granular(0.05, 0.0001), '-p', 'real_time_factor:=2.0')
    client = probe._clients[f'{NODE}/set_parameters']
    request = Parameter('links', value=10).to_parameter_msg()
    begun = probe.latest_stamp()
    future = client.call_async(SetParameters.Request(parameters=[request]))
    # Served while the orbit is searched for: a read of the parameters, and states stamped
    # after the request went out.
    assert probe.get('links') == {'links': 1}
    probe.spin_until(lambda: future.done() or len(states_named(
        probe, ['hinge', 'drive'], after=begun)) >= 10)
    # Within `limit` s of CPU time: at a load average of 20 with two busy processes, 3 s of
    # CPU took 60 s of wall time.
    probe.spin_until(future.done, timeout=300.0)
    (result,) = future.result().results
    if not result.successful:
        assert result.reason == (f'the 10-link orbit at K_g 0.0005 did not converge in '
                                 f'{limit:g} s of CPU time'), result.reason
        assert probe.get('links') == {'links': 1}
        # Refused, the flapper went on with what it had.
        after = probe.latest_stamp()
        probe.spin_until(lambda: len(states_named(probe, ['hinge', 'drive'], after=after)) >= 5)
    # A second request for it, interrupted by SIGINT while the orbit is searched for: the node
    # stops at once (it calls the search off), well before the search's own limit.  Judged
    # by the CPU time the node spends from the signal to its exit, not by the wall time it
    # takes: two busy processes beside it stretched a 5 s wait past its end.
    future = client.call_async(SetParameters.Request(parameters=[
        Parameter('links', value=12).to_parameter_msg()]))
    wait_for_log(proc, 'searching for the 12-link orbit')
    code, cpu = stop_and_measure(proc, signal.SIGINT)
    assert code == 0, proc.log_path.read_text()
    assert cpu < 0.5 * limit, (cpu, proc.log_path.read_text())
    assert 'did not converge in' not in proc.log_path.read_text().split('12-link')[-1]


def cpu_seconds(pid: int) -> float:
    """Return the CPU time [s] process ``pid`` has used so far (user and system)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def stop_and_measure(proc, sig: int, timeout: float = 300.0) -> tuple[int, float]:
    """
    Send ``sig`` to ``proc`` and reap it: its exit code, and the CPU time [s] it spent after.

    The CPU time at the exit comes from the kernel's account of the reaped child
    (``wait4``), so the teardown is counted whatever the load.
    """
    before = cpu_seconds(proc.pid)
    proc.send_signal(sig)
    deadline = time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        assert time.monotonic() < deadline, f'no exit within {timeout} s after signal {sig}'
        time.sleep(0.05)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_utime + usage.ru_stime - before


def test_a_chain_that_cannot_start_in_time_stops_the_node_with_the_reason(spawn, tmp_path):
    # Issue 25: `-p links:=10 -p amplitude:=0.5 -p stiffness:=0.002` (b = 5, K_g = 0.01)
    # searched for its orbit at start-up with no bound.
    proc = spawn('sim', '--orbit-time-limit', '2', '--ros-args', '-p', 'links:=10',
                 *soft_granular(0.5, 0.002))
    assert proc.wait(timeout=120.0) == 1
    log = proc.log_path.read_text()
    assert ('cannot start the flapper: the 10-link orbit at K_g 0.01 did not converge in 2 s '
            'of CPU time') in log, log
    assert 'Traceback' not in log


def test_sigint_stops_a_node_while_its_chain_orbit_is_searched_for_at_start(spawn):
    proc = spawn('sim', '--orbit-time-limit', '600', '--ros-args', '-p', 'links:=10',
                 *soft_granular(0.5, 0.002))
    wait_for_log(proc, 'searching for the 10-link orbit at K_g 0.01')
    # Judged by the CPU time from the signal to the exit (a search that went on would spend
    # up to 600 s), not by wall time, which two busy processes beside it stretch.
    code, cpu = stop_and_measure(proc, signal.SIGINT)
    assert code == 0, proc.log_path.read_text()
    assert cpu < 5.0, (cpu, proc.log_path.read_text())


def wait_for_log(proc, text: str, timeout: float = 120.0) -> None:
    """Wait until ``text`` is in the log of ``proc``, which must run meanwhile."""
    deadline = time.monotonic() + timeout
    while text not in proc.log_path.read_text():
        assert proc.poll() is None, proc.log_path.read_text()
        assert time.monotonic() < deadline, f'no {text!r} in: {proc.log_path.read_text()}'
        time.sleep(0.05)


def test_a_soft_chain_at_real_time_keeps_its_ticks_short(spawn, probe):
    # Issue 23: links 10, K_g 0.1 at real_time_factor 1 and 100 Hz stalled about 0.27 s at
    # every snap (twice a period), so the stream had gaps of 0.4 s.  The snaps are worked
    # out ahead now (chain.ahead), and no tick of the pacing thread takes 50 ms.  Asserted in
    # that thread's own CPU time, which the node reports: a tick's wall time on a machine
    # this loaded is the scheduler's, not the snap's, and a gap asserted in wall time would
    # fail for the load alone.  A snap taken in the tick costs 0.25 s of CPU, five times the
    # bound; the ticks of this chain without snaps take about 2 ms.
    soft = FlapperConfig().with_dimensionless(1.0, 0.1).stiffness
    start(spawn, probe, '--orbit-time-limit', '600', '--ros-args', '-p', f'stiffness:={soft}',
          '-p', 'real_time_factor:=1.0')
    # The orbit takes seconds of CPU time, and a loaded machine stretches that tenfold.
    result = probe.set_parameter('links', 10, timeout=600.0)
    assert result.successful, result.reason

    # Three seconds of the chain's stream at 100 Hz: six snaps, the first at its start (its
    # orbit's turning point); then the diagnostics published after them.
    probe.spin_until(lambda: len(states_named(probe, hinges(10))) >= 300, timeout=600.0)
    seen = len([s for a in probe.received['/diagnostics'] for s in a.status
                if s.name == 'flapper_sim: simulation'])
    values = diagnostics_values(probe, after=seen)
    assert values['links'] == '10'
    assert float(values['longest tick CPU [ms]']) < 50.0, {
        k: values[k] for k in ('kernels', 'longest tick CPU [ms]', 'steps', 'lag [s]',
                               'slipped [s]', 'solver failures')}
    stamps = [seconds(m.header.stamp) for m in states_named(probe, hinges(10))]
    assert stamps == sorted(stamps)
