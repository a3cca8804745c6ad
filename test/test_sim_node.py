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
The ``sim`` node as ``ros2 run`` starts it: the installed executable, in its own process.

Every test talks to it as ``ros2 param``, ``ros2 service`` and ``ros2 topic`` would: the
node's SetParameters / GetParameters / DescribeParameters services, its own services, and
real subscriptions.  Tests run it with ``real_time_factor`` 0, so they take as long as the
machine needs and never depend on wall-clock rates.
"""

from __future__ import annotations

import math
from pathlib import Path
import re
import signal
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from flapper_ros.core.parameters import BY_NAME, FlapperConfig, PARAMETERS
from flapper_ros.core.stepper import SolverError, Stepper
from flapper_ros.core.thrust import steady_mean_thrust
from flapper_ros.nodes.sim_node import SimNode
from flapper_ros.nodes.sim_pacing import Pacer
from geometry_msgs.msg import WrenchStamped
from probes import (CONFIG, diagnostics_values, FAST, load_file, nanoseconds, NODE, RTOL,
                    seconds, SimProbe, start, when)
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters
from rclpy.parameter import Parameter, parameter_dict_from_yaml_file
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker


def assert_stops_cleanly(proc, first: int, then: int | None = None) -> None:
    """
    Signal the running sim ``proc`` with ``first``: it must exit 0 with no traceback.

    With ``then``, that signal is repeated every few milliseconds until the process has
    exited: what a terminal's Ctrl-C plus launch's forwarded SIGINT deliver, and more.  The
    sims of tests that are done with them end this way (a process of their own per signal
    case only added start-ups).
    """
    proc.send_signal(first)
    if then is not None:
        deadline = time.monotonic() + 20.0
        while proc.poll() is None and time.monotonic() < deadline:
            proc.send_signal(then)
            time.sleep(0.005)
    assert proc.wait(timeout=60) == 0
    log = proc.log_path.read_text()
    assert 'Traceback' not in log and 'KeyboardInterrupt' not in log, log


def test_default_mean_thrust_is_the_cores_and_diagnostics_show_b_and_k(spawn, probe):
    proc = start(spawn, probe, '--ros-args', *FAST)
    expected = steady_mean_thrust(FlapperConfig())
    assert expected > 0
    found = probe.settled_mean(after=5.0)
    assert found == pytest.approx(expected, rel=RTOL)

    def status():
        for array in probe.received['/diagnostics']:
            for s in array.status:
                if s.name == 'flapper_sim: simulation':
                    return {kv.key: kv.value for kv in s.values}
    values = probe.spin_until(status)
    assert float(values['b']) == pytest.approx(1.0)
    assert float(values['K_g']) == pytest.approx(1.3)
    for key in ('real-time factor achieved', 'publish rate achieved [Hz of wall time]',
                'lag [s]', 'steps', 'solver iterations', 'solver failures'):
        assert key in values, key
    check_descriptors(probe)
    assert_stops_cleanly(proc, signal.SIGTERM)


def test_parameter_and_command_changes_give_the_cores_new_thrust(spawn, probe):
    proc = start(spawn, probe, '--ros-args', *FAST)
    probe.settled_mean(after=2.0)

    # An integer, as `ros2 param set /flapper_sim stiffness 2` sends it.
    changed = probe.change('stiffness', 2)
    assert probe.get('stiffness') == {'stiffness': 2.0}
    config = FlapperConfig(stiffness=2.0)
    assert probe.settled_mean(after=changed + 3.0) == pytest.approx(
        steady_mean_thrust(config), rel=RTOL)

    changed = probe.change('amplitude', 0.05)
    config = config.replace(amplitude=0.05)
    assert probe.settled_mean(after=changed + 3.0) == pytest.approx(
        steady_mean_thrust(config), rel=RTOL)

    # The command topic goes through the same parameter machinery, events included.
    publisher = probe.node.create_publisher(Float64, f'{NODE}/stiffness_cmd', 10)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0)
    publisher.publish(Float64(data=0.5))
    probe.spin_until(lambda: probe.get('stiffness')['stiffness'] == 0.5)
    publisher.publish(Float64(data=-1.0))   # rejected: stays 0.5
    amplitude = probe.node.create_publisher(Float64, f'{NODE}/amplitude_cmd', 10)
    probe.spin_until(lambda: amplitude.get_subscription_count() > 0)
    amplitude.publish(Float64(data=0.08))
    probe.spin_until(lambda: probe.get('amplitude')['amplitude'] == 0.08)
    assert probe.get('stiffness')['stiffness'] == 0.5
    changes = [(p.name, p.value.double_value) for e in probe.received['/parameter_events']
               if e.node == NODE for p in e.changed_parameters]
    assert changes == [('stiffness', 2.0), ('amplitude', 0.05), ('stiffness', 0.5),
                       ('amplitude', 0.08)]
    assert_stops_cleanly(proc, signal.SIGINT)


# rclpy's own message for a value outside a declared FloatingPointRange; ours, for the bounds
# a descriptor cannot express (exclusive ones), reads the same.
OUT_OF_RANGE = r'^Parameter {} out of range Min: {}, Max: {}, value: '

REJECTED = [
    ('stiffness', -1.0, OUT_OF_RANGE.format('stiffness', r'0\.0', r'1000000000\.0')),
    ('stiffness', 0.0, OUT_OF_RANGE.format('stiffness', r'0\.0 \(exclusive\)',
                                           r'1000000000\.0')),
    ('stiffness', math.nan, OUT_OF_RANGE.format('stiffness', r'0\.0', r'1000000000\.0')),
    ('stiffness', math.inf, OUT_OF_RANGE.format('stiffness', r'0\.0', r'1000000000\.0')),
    ('stiffness', 1e12, OUT_OF_RANGE.format('stiffness', r'0\.0', r'1000000000\.0')),
    ('stiffness', 'stiff', 'type'),
    ('amplitude', 0, OUT_OF_RANGE.format('amplitude', r'0\.0 \(exclusive\)', r'1000\.0')),
    ('medium', 'water', "medium must be one of 'granular', 'viscous'"),
    ('radius', 0.2, 'radius must be < length'),
    ('publish_rate', 2000.0, 'publish_rate must be <= 1 / time_step'),
    ('step_count', 0, 'step_count'),
    ('frame_id', '', 'frame_id must be a non-empty string'),
    # Issue 10: each in its own range, but the model cannot run them.
    ('gamma0', math.pi / 2, OUT_OF_RANGE.format('gamma0', r'0\.0 \(exclusive\)',
                                                r'1\.5707963267948966 \(exclusive\)')),
    ('C_F', 1e-320, 'force scale of the granular model'),
    ('frequency', 100.0, 'time_step must resolve the period'),
    # b = 1e4: the driven end would move 63 rod lengths per step (theta = -76 rad on main).
    ('amplitude', 1e3, 'time_step must resolve the stroke'),
]


def test_rejected_values_leave_the_simulation_alone(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', *FAST)
    before = probe.get(*(p.name for p in PARAMETERS))
    for name, value, reason in REJECTED:
        result = probe.set_parameter(name, value)
        assert not result.successful, (name, value)
        assert re.search(reason, result.reason), (name, value, result.reason)
    assert probe.get(*before) == before
    assert not [e for e in probe.received['/parameter_events']
                if e.node == NODE and e.changed_parameters]
    # Rejected while running, too, and the run is the core's own to the last bit.
    probe.resume()
    for name, value, _ in REJECTED:
        assert not probe.set_parameter(name, value).successful
    probe.spin_until(lambda: probe.latest_stamp() >= 1.5)
    _, clock = when(probe.pause(True).message)
    # At full speed a reader may miss any message but the last few (the publisher keeps the
    # last 100): compare every one that arrived, and wait for the last one published.
    last = round(clock * 1000) // 10 * 10_000_000
    received = probe.received['/joint_states']
    probe.spin_until(lambda: any(nanoseconds(m.header.stamp) == last for m in received))
    found = {nanoseconds(m.header.stamp): (m.position[0], m.velocity[0], m.effort[0])
             for m in received}
    stepper = Stepper(FlapperConfig())
    for stamp in sorted(found):
        while stepper.steps < stamp // 1_000_000:
            stepper.step(0.001)
        assert found[stamp] == (stepper.theta, stepper.theta_dot, stepper.spring_torque), stamp


def test_pause_step_and_reset(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', *FAST, '-p', 'initial_angle:=0.25')
    response = probe.trigger('step')
    assert response.success, response.message
    assert response.message.startswith('advanced 1 of 1 steps to t = 0.001 s, clock = 0.001')
    assert probe.set_parameter('step_count', 99).successful
    response = probe.trigger('step')
    assert when(response.message) == (0.1, 0.1)
    # Published as running would: every 10 steps, the last at t = 0.1 s, and the clock.
    states = probe.spin_until(
        lambda: [m for m in probe.received['/joint_states'] if seconds(m.header.stamp) >= 0.1])
    assert nanoseconds(states[-1].header.stamp) == 100_000_000
    probe.spin_until(lambda: probe.latest_stamp() == pytest.approx(0.1, abs=1e-12))
    stamps = [nanoseconds(m.header.stamp) for m in probe.received['/joint_states']]
    assert stamps[-10:] == list(range(10_000_000, 100_000_001, 10_000_000))

    # Running: stepping is refused, pausing stops the clock at a whole step.
    assert probe.pause(False).success
    assert not probe.trigger('step').success
    probe.spin_until(lambda: probe.latest_stamp() > 1.0)
    response = probe.pause(True)
    paused_at, paused_clock = when(response.message)
    assert probe.set_parameter('step_count', 10).successful
    response = probe.trigger('step')
    stepped_to, stepped_clock = when(response.message)
    assert stepped_to == pytest.approx(paused_at + 0.010, abs=1e-9)
    assert stepped_clock == pytest.approx(paused_clock + 0.010, abs=1e-9)

    # Reset: back to t = 0 and the initial angle; the clock goes on.
    response = probe.trigger('reset')
    assert response.success, response.message
    assert when(response.message) == (0.0, stepped_clock)
    clock = stepped_clock
    # In whole nanoseconds: sec + 1e-9 nanosec falls an ulp below the response's decimal
    # clock at some instants (11 whole milliseconds of 2000), and the wait never ended.
    clock_ns = round(clock * 1e9)
    state = probe.spin_until(lambda: [
        m for m in probe.received['/joint_states']
        if nanoseconds(m.header.stamp) >= clock_ns and m.position[0] == 0.25])[-1]
    assert state.name == ['hinge', 'drive']
    response = probe.trigger('step')
    assert when(response.message) == (pytest.approx(0.01), pytest.approx(clock + 0.01))


def test_clock_and_stamps_run_ahead_of_the_wall_in_whole_steps(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', *FAST, '-p', 'time_step:=0.002',
          '-p', 'publish_rate:=50.0', '-p', 'frame_id:=rig')
    probe.resume()
    probe.spin_until(lambda: probe.latest_stamp() > 20.0)
    clocks = [nanoseconds(m.clock) for m in probe.received['/clock']]
    assert clocks == sorted(clocks)
    states = probe.received['/joint_states']
    thrusts = probe.received[f'{NODE}/thrust']
    stamps = [nanoseconds(m.header.stamp) for m in states]
    # One message every 10 steps of 2 ms, with the clock ticking along: all on the 20 ms
    # grid.  (At full speed a slow reader may miss some /clock ticks: it keeps the last 10.)
    assert all(s % 20_000_000 == 0 for s in stamps + clocks)
    assert stamps == sorted(stamps)
    assert {m.header.frame_id for m in states + thrusts} == {'rig'}
    # The rod from the driven end, L long, and the medium's force as an arrow.
    markers = probe.spin_until(lambda: probe.received[f'{NODE}/markers'])[-1].markers
    assert [(m.type, m.header.frame_id) for m in markers] == [
        (Marker.LINE_STRIP, 'rig'), (Marker.ARROW, 'rig')]
    hinge, tip = markers[0].points
    assert math.hypot(tip.x - hinge.x, tip.y - hinge.y) == pytest.approx(0.1)
    means = probe.received[f'{NODE}/mean_thrust']
    # Once per actuation period of 1 s, at the step that completes it.
    ends = [seconds(m.header.stamp) for m in means][:3]
    assert ends == pytest.approx([1.0, 2.0, 3.0], abs=0.0021)
    # The state at t = 0 goes out as the node starts, before this reader may have matched.
    assert [s for s in stamps if s > 0][:3] == [20_000_000, 40_000_000, 60_000_000]


@pytest.mark.parametrize('name', ['flapper.yaml', 'viscous.yaml'])
def test_yaml_files_load_with_params_file(spawn, probe, name):
    path = CONFIG / name
    proc = start(spawn, probe, '--ros-args', '--params-file', str(path), *FAST)
    expected = {n: Parameter.from_parameter_msg(m).value
                for n, m in parameter_dict_from_yaml_file(str(path), use_wildcard=True).items()}
    assert set(expected) == {p.name for p in PARAMETERS}
    expected['real_time_factor'] = 0.0
    assert probe.get(*expected) == expected
    config = FlapperConfig(**{f: expected[f] for f in FlapperConfig.__dataclass_fields__})
    assert config.b == pytest.approx(1.0)
    if name == 'flapper.yaml':
        assert config.K == pytest.approx(1.3)
        assert {n: v for n, v in expected.items() if n != 'real_time_factor'} == {
            p.name: p.default for p in PARAMETERS if p.name != 'real_time_factor'}
    else:
        assert config.medium == 'viscous' and config.K == pytest.approx(1 / 3)
    found = probe.settled_mean(after=5.0)
    assert found == pytest.approx(steady_mean_thrust(config), rel=RTOL)
    assert_stops_cleanly(proc, signal.SIGTERM, signal.SIGTERM)


def check_descriptors(probe: SimProbe) -> None:
    """Check that the node describes its parameters as the table does (parameters.py)."""
    names = [p.name for p in PARAMETERS]
    response = probe.call(DescribeParameters, f'{NODE}/describe_parameters',
                          DescribeParameters.Request(names=names))
    described = {d.name: d for d in response.descriptors}
    stiffness = described['stiffness']
    assert stiffness.type == ParameterType.PARAMETER_DOUBLE
    assert '[N*m/rad]' in stiffness.description
    assert stiffness.additional_constraints == BY_NAME['stiffness'].rule()
    assert stiffness.floating_point_range[0].from_value == 0.0
    assert stiffness.floating_point_range[0].to_value == 1e9
    assert not stiffness.read_only
    assert described['medium'].type == ParameterType.PARAMETER_STRING
    assert described['medium'].additional_constraints == "one of 'granular', 'viscous'"
    assert described['step_count'].type == ParameterType.PARAMETER_INTEGER
    assert described['step_count'].integer_range[0].to_value == 1_000_000


def test_flapper_sim_is_the_same_node(spawn, probe):
    proc = spawn('flapper', 'sim', '--paused', '--ros-args', *FAST, '-p', 'stiffness:=0.5')
    assert probe.get('stiffness') == {'stiffness': 0.5}
    assert probe.trigger('step').success
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 0


def test_integer_start_parameters_are_taken_as_floats(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', *FAST, '-p', 'stiffness:=2',
          '-p', 'frequency:=3')
    values = probe.get('stiffness', 'frequency')
    assert values == {'stiffness': 2.0, 'frequency': 3.0}
    assert all(type(v) is float for v in values.values())  # DOUBLE, as declared


@pytest.mark.parametrize('parameters, reason', [
    (('length:=0.004', 'radius:=0.004'), 'radius must be < length'),
    (('links:=abc',), "Trying to set parameter 'links' to 'abc' of type 'STRING'")])
def test_invalid_start_parameters_exit_2_with_the_reason(spawn, parameters, reason):
    # A usage error (issue 25): one line, exit 2, as a bad option of any node.
    proc = spawn('sim', '--ros-args', *(a for p in parameters for a in ('-p', p)))
    assert proc.wait(timeout=60) == 2
    log = proc.log_path.read_text()
    assert log.startswith(f'sim: error: invalid parameters: {reason}'), log
    assert len(log.splitlines()) == 1, log


# In the test process: the node's pacing, and its faults, which need a broken core to provoke.

def test_pacer_takes_whole_steps_and_gives_up_a_backlog_beyond_its_bound():
    pacer = Pacer(max_lag=0.25)
    pacer.restart(100.0, 0.001, 2.0)
    assert pacer.due(100.0) == 0
    assert pacer.due(100.0104) == 20          # 20.8 ms of sim time due: 20 whole steps
    pacer.took(15)
    assert pacer.lag(100.0104) == pytest.approx(0.005)
    assert pacer.due(100.0104) == 5
    pacer.took(5)
    # 10 s of wall time lost: 500 steps (0.25 s of wall at rtf 2) are caught up, no more.
    assert pacer.due(110.0104) == 500
    assert pacer.slipped == pytest.approx(20.0 - 0.5)
    pacer.took(500)
    assert pacer.due(110.0104) == 0
    pacer.restart(0.0, 0.001, 0.0)
    assert pacer.due(1e6) == sys.maxsize and pacer.lag(1e6) == 0.0


class FakeMonotonic:
    """Stands in for the ``time`` module in the node: a wall clock that moves when told."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now

    def thread_time(self) -> float:
        # The node also measures each tick's CPU time; that clock is not faked.
        return time.thread_time()


def test_pacing_starts_with_the_first_tick_however_late(rclpy_context, monkeypatch):
    # Construction (loading the compiled core) may precede spinning by seconds; none of that
    # counts as simulated time due. Several starts, each first ticked after a slow start.
    from flapper_ros.nodes import sim_stepping

    clock = FakeMonotonic()
    monkeypatch.setattr(sim_stepping, 'time', clock)
    for delay in (0.5, 3.0, 30.0):
        node = SimNode(context=rclpy_context,
                       parameter_overrides=[Parameter('real_time_factor', value=10.0)])
        try:
            clock.now += delay
            node._tick()                       # the first tick: pacing starts here
            assert node._stepper.steps == 0
            clock.now += 0.0125
            node._tick()                       # 12.5 ms of wall at rtf 10: 125 steps
            assert node._stepper.steps == 125
            assert node._pacer.slipped == 0.0
        finally:
            node.destroy_node()


class BrokenCore:
    """The core's stepper, failing as told on one step (a fault no valid input provokes)."""

    def __init__(self, stepper, fail_at: int, how: str) -> None:
        self._stepper, self._fail_at, self._how = stepper, fail_at, how
        self.broken = False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stepper, name)

    @property
    def theta(self) -> float:
        return math.nan if self.broken else self._stepper.theta

    def step(self, dt: float) -> None:
        if self._stepper.steps + 1 == self._fail_at and not self.broken:
            if self._how == 'solver':
                self._stepper.failures += 1
                raise SolverError('Newton iteration diverged (injected)')
            self._stepper.step(dt)
            self.broken = True
            return
        self._stepper.step(dt)

    def reset(self) -> None:
        self.broken = False
        self._fail_at = -1
        self._stepper.reset()


@pytest.mark.parametrize('how', ['solver', 'nan'])
def test_a_fault_pauses_reports_and_reset_recovers(rclpy_context, how):
    node = SimNode(context=rclpy_context, paused=True,
                   parameter_overrides=[Parameter('real_time_factor', value=0.0)])
    probe = SimProbe(rclpy_context)
    probe.executor.add_node(node)
    try:
        node._stepper = BrokenCore(node._stepper, fail_at=50, how=how)
        assert probe.set_parameter('step_count', 100).successful
        response = probe.trigger('step')
        assert not response.success
        assert response.message.startswith('advanced 49 of 100 steps')
        reason = 'injected' if how == 'solver' else 'not finite'
        assert reason in response.message

        def error():
            return [s for a in probe.received['/diagnostics'] for s in a.status
                    if s.level == DiagnosticStatus.ERROR]
        status = probe.spin_until(error)[-1]
        assert reason in status.message
        assert not probe.pause(False).success     # a fault holds until reset
        assert not probe.trigger('step').success

        assert probe.trigger('reset').success
        clock = probe.latest_stamp()
        probe.spin_until(lambda: probe.latest_stamp() > clock + 1.0)
        assert probe.pause(True).success
        assert probe.trigger('step').success
    finally:
        probe.close()
        node.destroy_node()


# Issue 10: ros2 param load, start-up pacing, shutdown, ~/step slices, rounded rates.

def test_a_file_valid_as_a_whole_loads_in_one_param_load(spawn, probe, tmp_path):
    start(spawn, probe, '--paused', '--ros-args', *FAST)
    # length first: 0.004 alone breaks radius < length with the old radius 0.005.
    path = tmp_path / 'small.yaml'
    path.write_text('/flapper_sim:\n  ros__parameters:\n'
                    '    length: 0.004\n    radius: 0.001\n    frame_id: small\n')
    results = load_file(probe, path)
    assert [r.successful for r in results] == [True, True, True], results
    assert probe.get('length', 'radius') == {'length': 0.004, 'radius': 0.001}
    # In force together: the diagnostics show the new b and K_g.
    expected = FlapperConfig(length=0.004, radius=0.001)
    count = len(probe.received['/diagnostics'])
    values = diagnostics_values(probe, after=count)
    assert float(values['b']) == pytest.approx(expected.b, rel=1e-5)
    assert float(values['K_g']) == pytest.approx(expected.K, rel=1e-5)
    assert probe.trigger('step').success

    # Valid only with a value that is itself refused: the rest keeps the old, valid values.
    path.write_text('/**:\n  ros__parameters:\n'
                    '    length: 0.1\n    radius: 0.0\n    amplitude: 0.05\n')
    results = load_file(probe, path)
    assert [r.successful for r in results] == [True, False, True], results
    assert re.search(OUT_OF_RANGE.format('radius', r'0\.0 \(exclusive\)', r'1000\.0'),
                     results[1].reason)
    assert probe.get('length', 'radius', 'amplitude') == {
        'length': 0.1, 'radius': 0.001, 'amplitude': 0.05}
    # Invalid as a whole: refused as a whole, the parameter that breaks the rule with it,
    # the other as refused with that one (test_parameter_batches.py has more).
    path.write_text('/**:\n  ros__parameters:\n    radius: 0.2\n    stiffness: 0.3\n')
    results = load_file(probe, path)
    assert [r.successful for r in results] == [False, False]
    assert 'radius must be < length' in results[0].reason
    assert results[1].reason.startswith('refused with radius: radius must be < length')
    assert probe.get('radius', 'stiffness') == {'radius': 0.001, 'stiffness': 0.26}
    assert probe.trigger('step').success


def test_no_simulated_time_is_given_up_at_start_up(spawn, probe):
    # Pacing counts from the first timer tick, after the compiled core is loaded: the
    # first diagnostics of each start report nothing slipped, and nothing in the log.
    for _ in range(2):
        proc = start(spawn, probe, '--ros-args', '-p', 'real_time_factor:=10.0',
                     '-p', 'time_step:=0.01', '-p', 'publish_rate:=10.0')
        probe.received['/diagnostics'].clear()
        values = diagnostics_values(probe)
        publishers = probe.node.get_publishers_info_by_topic('/diagnostics')
        assert float(values['real-time factor requested']) == 10.0, (values, publishers)
        assert float(values['slipped [s]']) == 0.0, values
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
        assert 'cannot keep up' not in proc.log_path.read_text()
        # Until its publishers are gone, this probe could count the old node's as matched.
        probe.spin_until(lambda: probe.node.count_publishers('/diagnostics') == 0)


def test_a_long_step_call_leaves_the_services_responsive(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', *FAST, '-p', 'publish_rate:=1.0')
    assert probe.set_parameter('step_count', 1_000_000).successful
    client = probe.node.create_client(Trigger, f'{NODE}/step')
    probe.spin_until(client.service_is_ready)
    stepping = client.call_async(Trigger.Request())
    # A million steps take many seconds; parameter services answer meanwhile.
    probe.spin_until(lambda: probe.latest_stamp() >= 2.0)
    assert probe.get('step_count') == {'step_count': 1_000_000}
    assert probe.set_parameter('stiffness', 0.3).successful
    assert not stepping.done()
    # ~/reset stops it at the next slice; the answer says how far it got.
    assert probe.trigger('reset').success
    response = probe.spin_until(stepping.done) and stepping.result()
    assert not response.success
    assert re.match(r'advanced \d+ of 1000000 steps .*stopped by a reset', response.message)
    # A count spanning several slices runs to the end and answers then.
    assert probe.set_parameter('step_count', 20_000).successful
    response = probe.trigger('step')
    assert response.success, response.message
    assert when(response.message)[0] == pytest.approx(20.0)


def test_a_rounded_publish_rate_is_logged_and_in_the_diagnostics(spawn, probe):
    # 300 Hz at 1 ms steps: every 3 steps, i.e. 333.333 Hz of simulated time.
    proc = start(spawn, probe, '--ros-args', *FAST, '-p', 'publish_rate:=300.0')
    values = diagnostics_values(probe)
    assert float(values['publish rate requested [Hz of sim time]']) == 300.0
    assert float(values['publish rate effective [Hz of sim time]']) == pytest.approx(
        1000.0 / 3.0, rel=1e-5)
    assert 'publishing every 3 steps, 333.333 Hz' in proc.log_path.read_text()
    stamps = [nanoseconds(m.header.stamp) for m in probe.received['/joint_states']]
    assert all(s % 3_000_000 == 0 for s in stamps)
    assert_stops_cleanly(proc, signal.SIGINT, signal.SIGINT)


def test_a_state_beyond_the_models_bounds_faults_and_reset_recovers(rclpy_context):
    # The stepper of b = 1e4, K_g = 1e-3 at 1 ms steps (validation refuses it now; put in
    # place directly, as a stepper the node could meet): its first step lands at -76 rad.
    node = SimNode(context=rclpy_context, paused=True,
                   parameter_overrides=[Parameter('real_time_factor', value=0.0)])
    probe = SimProbe(rclpy_context)
    probe.executor.add_node(node)
    try:
        node._stepper = Stepper(FlapperConfig(amplitude=1e3, stiffness=2e-4))
        response = probe.trigger('step')
        assert not response.success
        assert response.message.startswith('advanced 0 of 1 steps')
        assert 'the torque balance allows' in response.message
        status = probe.spin_until(lambda: [
            s for a in probe.received['/diagnostics'] for s in a.status
            if s.level == DiagnosticStatus.ERROR])[-1]
        assert 'the torque balance allows' in status.message
        assert not [m for m in probe.received['/joint_states'] if abs(m.position[0]) > 1.6]
        assert probe.trigger('reset').success   # the node's own, valid settings again
        assert probe.trigger('step').success
    finally:
        probe.close()
        node.destroy_node()


def test_waveform_parameters_give_the_cores_thrust_for_that_drive(spawn, probe):
    # Issue 13: the drive waveform is a parameter like any other, at start-up and at runtime.
    proc = start(spawn, probe, '--ros-args', *FAST, '-p', 'waveform:=tanh', '-p',
                 'waveform_shape:=3.0')
    config = FlapperConfig(waveform='tanh', waveform_shape=3.0)
    assert probe.settled_mean(after=2.0) == pytest.approx(steady_mean_thrust(config),
                                                          rel=RTOL)
    changed = probe.change('waveform', 'triangle')
    config = config.replace(waveform='triangle')
    assert probe.settled_mean(after=changed + 3.0) == pytest.approx(
        steady_mean_thrust(config), rel=RTOL)
    assert steady_mean_thrust(config) < steady_mean_thrust(FlapperConfig())
    assert_stops_cleanly(proc, signal.SIGINT, signal.SIGTERM)


# Issue 15: the timer is re-armed to the wall instant of the next message.

class StampLog:
    """Stands in for a publisher of ``kind``: keeps the stamp [ns] of every message published."""

    def __init__(self, kind: Any) -> None:
        self.kind = kind
        self.stamps: list[int] = []

    def publish(self, msg: Any) -> None:
        # The node publishes its data serialised, as Publisher.publish accepts.
        if isinstance(msg, bytes):
            msg = deserialize_message(msg, self.kind)
        self.stamps.append(nanoseconds(msg.header.stamp))


def rearmed_ns(node: SimNode) -> int:
    """Return the delay to which the node's tick re-armed its timer [ns]."""
    return node._alarm.delay_ns


def test_each_message_is_published_once_at_its_wall_instant(rclpy_context, monkeypatch):
    from flapper_ros.nodes import sim_stepping

    clock = FakeMonotonic()
    monkeypatch.setattr(sim_stepping, 'time', clock)
    node = SimNode(context=rclpy_context, parameter_overrides=[
        Parameter('real_time_factor', value=1.0), Parameter('publish_rate', value=100.0),
        Parameter('time_step', value=0.001)])
    try:
        joints, thrusts = StampLog(JointState), StampLog(WrenchStamped)
        node._joint_pub, node._thrust_pub = joints, thrusts
        node._tick()                                   # pacing starts: nothing due yet
        assert node._stepper.steps == 0
        assert rearmed_ns(node) == pytest.approx(10_000_000, abs=2000)  # 10 steps on
        clock.now += 0.010                             # woken on time
        node._tick()
        assert node._stepper.steps == 10 and joints.stamps == [10_000_000]
        assert rearmed_ns(node) == pytest.approx(10_000_000, abs=2000)
        clock.now += 0.0103                            # woken 0.3 ms late
        node._tick()
        assert node._stepper.steps == 20
        assert rearmed_ns(node) == pytest.approx(9_700_000, abs=2000)  # back on the grid
        clock.now += 0.0250                            # a late wake: two messages due
        node._tick()
        assert node._stepper.steps == 45
        assert rearmed_ns(node) == pytest.approx(4_700_000, abs=2000)
        clock.now += 0.0047
        node._tick()
        # Every message once, on the step grid, stamps exact; thrust alongside.
        assert joints.stamps == [10_000_000, 20_000_000, 30_000_000, 40_000_000, 50_000_000]
        assert thrusts.stamps == joints.stamps
    finally:
        node.destroy_node()


def test_messages_due_faster_than_1_khz_go_out_once_a_millisecond(rclpy_context, monkeypatch):
    from flapper_ros.nodes import sim_stepping

    clock = FakeMonotonic()
    monkeypatch.setattr(sim_stepping, 'time', clock)
    # 1 kHz of simulated time at rtf 4: 4 kHz of wall time, 4 messages per 1 ms wake.
    node = SimNode(context=rclpy_context, parameter_overrides=[
        Parameter('real_time_factor', value=4.0), Parameter('publish_rate', value=1000.0),
        Parameter('time_step', value=0.001)])
    try:
        joints = node._joint_pub = StampLog(JointState)
        node._tick()
        for k in range(50):
            assert rearmed_ns(node) == pytest.approx(1_000_000, abs=2000), k
            clock.now += rearmed_ns(node) / 1e9
            node._tick()
        stamps = joints.stamps
        assert stamps == [1_000_000 * k for k in range(1, 201)]
    finally:
        node.destroy_node()


def fifo_permitted() -> bool:
    """Whether this process may put a thread at SCHED_FIFO (tried on a scratch thread)."""
    import os
    import threading
    permitted = []

    def attempt() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            permitted.append(True)
        except OSError:
            permitted.append(False)
    thread = threading.Thread(target=attempt)
    thread.start()
    thread.join()
    return permitted[0]


def test_the_pacing_thread_is_real_time_only_while_paced_and_keeping_up(rclpy_context):
    import os
    # Its policy as the kernel reports it (field 41 of /proc/<tid>/stat).
    node = SimNode(context=rclpy_context, parameter_overrides=[
        Parameter('real_time_factor', value=1.0), Parameter('publish_rate', value=100.0)])
    probe = SimProbe(rclpy_context)
    probe.executor.add_node(node)
    thread = node._alarm._thread

    def policy() -> int:
        stat = Path(f'/proc/self/task/{thread.native_id}/stat').read_text()
        return int(stat.rsplit(')', 1)[1].split()[38])
    try:
        paced = os.SCHED_FIFO if fifo_permitted() else os.SCHED_OTHER
        probe.spin_until(lambda: thread.native_id is not None and node._stepper.steps > 100)
        probe.spin_until(lambda: policy() == paced)
        # Flat out it would take a core from everything else: normal priority.
        assert probe.set_parameter('real_time_factor', 0.0).successful
        probe.spin_until(lambda: policy() == os.SCHED_OTHER and node._stepper.steps > 5000)
        assert probe.set_parameter('real_time_factor', 1.0).successful
        probe.spin_until(lambda: policy() == paced)
    finally:
        probe.close()
        node.destroy_node()


@pytest.mark.parametrize('content', [None, 'garbage: [\n  - :: x\n', '\x00\xff\xfe'])
def test_a_params_file_missing_or_not_yaml_is_one_line_and_exit_2(spawn, tmp_path, content):
    # Issue 25: rcl's parse error came out of remove_ros_args as a traceback.
    path = tmp_path / 'params.yaml'
    if content is not None:
        path.write_bytes(content.encode('latin-1'))
    proc = spawn('sim', '--ros-args', '--params-file', str(path))
    assert proc.wait(timeout=60) == 2
    log = proc.log_path.read_text()
    assert log.startswith('sim: error: invalid --ros-args: Failed to parse ROS arguments: '
                          f"Couldn't parse params file: '--params-file {path}'. Error: "), log
    assert len(log.splitlines()) == 1 and '/project/src' not in log, log
