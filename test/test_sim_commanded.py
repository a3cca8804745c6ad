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
The sim with ``drive_source`` command: its driven end follows ``~/joint_commands``.

Real processes over DDS: the installed ``sim``, commands published from the test process (as
``ros2 topic pub`` or a ros2_control topic hardware would), the ``drive_sine`` controller and
the recorder.  A commanded sine gives the waveform's mean thrust in both media; bad commands
are refused and counted and the run goes on unharmed; past the last command the drive holds.
The controller, paced at ``real_time_factor`` 1, gives a bag whose analysed thrust is the
waveform run's.
"""

from __future__ import annotations

import math
from pathlib import Path
import signal

from diagnostic_msgs.msg import DiagnosticStatus
from flapper_ros.analysis.periods import analyze
from flapper_ros.core.commanded import drive_limits, SPEED_SLACK
from flapper_ros.core.parameters import default_values, FlapperConfig
from flapper_ros.core.sim_settings import SimSettings
from flapper_ros.core.thrust import steady_mean_thrust
from probes import diagnostics_values, FAST, NODE, RTOL, seconds, SimProbe, start, wait_log
import pytest
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

TOPIC = f'{NODE}/joint_commands'
RATE = 100.0        # samples per simulated second
T0 = 1.0 / RATE     # the sine starts at the first sample, from 0 rising
END = 3.5 + T0      # the last sample [s]
SIM_TOPICS = ['/joint_states', f'{NODE}/thrust', f'{NODE}/mean_thrust', f'{NODE}/parameters']


def command(t: float, position: float, velocity: float | None = None) -> JointState:
    msg = JointState(name=['hinge_x', 'drive'], position=[0.0, position])
    if velocity is not None:
        msg.velocity = [0.0, velocity]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round(t * 1e9), 1_000_000_000)
    return msg


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
def test_a_commanded_sine_gives_the_waveforms_thrust_and_bad_commands_are_refused(
        spawn, probe, medium):
    config = FlapperConfig(medium=medium)
    sim = start(spawn, probe, '--paused', '--ros-args', *FAST, '-p', 'drive_source:=command',
                '-p', f'medium:={medium}')
    publisher = probe.node.create_publisher(JointState, TOPIC, QoSProfile(depth=1000))
    probe.spin_until(lambda: publisher.get_subscription_count() > 0)
    a, omega = config.amplitude, config.omega
    good = bad = 0
    k = 1
    while k / RATE <= END + 1e-9:
        t = k / RATE
        phase = omega * (t - T0)
        publisher.publish(command(t, a * math.sin(phase), a * omega * math.cos(phase)))
        good += 1
        if k == 120:
            # Refused, each for its own reason: not finite, beyond the travel, and a jump
            # (the next stamp, at 1 ms, a rod length away from the last sample).
            publisher.publish(command(t + 0.001, math.nan))
            publisher.publish(command(t + 0.001, 2 * a))
            publisher.publish(command(t + 0.001, -a * math.copysign(1.0, math.sin(phase))))
            bad += 3
        k += 1
    probe.spin_until(lambda: int(diagnostics_values(probe)['drive commands accepted'])
                     + int(diagnostics_values(probe)['drive commands refused']) == good + bad)
    values = diagnostics_values(probe)
    assert (int(values['drive commands accepted']), int(values['drive commands refused'])) == (
        good, bad), values
    assert 'too fast' in values['drive last refusal']
    # Logged at most once a wall second: a burst of refusals is one line.
    for _ in range(50):
        publisher.publish(command(END + 1.0, math.nan))
    probe.spin_until(lambda: int(diagnostics_values(probe)['drive commands refused'])
                     == bad + 50)
    bad += 50
    log = sim.log_path.read_text()
    assert 1 <= log.count('command refused') < 10, log
    probe.resume()
    # Three whole cycles of the drive (from its first upward crossing, at T0) and the
    # stretch after the last command.
    probe.spin_until(lambda: probe.received['/joint_states'] and seconds(
        probe.received['/joint_states'][-1].header.stamp) > END + 0.5)
    means = probe.means()
    assert len(means) == 3, means
    assert means[-1] == pytest.approx(steady_mean_thrust(config), rel=RTOL)
    # Stale: past the last command the drive holds its position, at rest.
    last = a * math.sin(omega * (END - T0))
    held = [m for m in probe.received['/joint_states'] if seconds(m.header.stamp) > END + 1e-6]
    assert held
    for m in held:
        i = list(m.name).index('drive')
        assert m.position[i] == pytest.approx(last, abs=1e-12) and m.velocity[i] == 0.0
    values = diagnostics_values(probe, after=len(probe.received['/diagnostics']))
    assert values['drive holding (stale)'] == 'True'
    assert values['solver failures'] == '0'
    status = [s for array in probe.received['/diagnostics'] for s in array.status][-1]
    assert status.level == DiagnosticStatus.OK and status.message == 'running', status


def test_commands_are_ignored_with_a_reason_under_the_waveform(spawn, probe):
    proc = start(spawn, probe, '--paused', '--ros-args', *FAST)
    publisher = probe.node.create_publisher(JointState, TOPIC, QoSProfile(depth=10))
    probe.spin_until(lambda: publisher.get_subscription_count() > 0)
    publisher.publish(command(0.5, 0.01))
    wait_log(probe, proc, 'drive_source is waveform')
    assert diagnostics_values(probe)['drive source'] == 'waveform'


def record(spawn, probe: SimProbe, bag: Path, *sim_args: str):
    """Start the recorder on the sim's topics, then the sim (paused) with ``sim_args``."""
    recorder = spawn('recorder', '-o', str(bag), *SIM_TOPICS)
    wait_log(probe, recorder, 'into ')
    # The data topics keep no history for late joiners: the paused sim holds its first state
    # until the recorder is matched, as `flapper demo` does.
    sim = start(spawn, probe, '--paused', '--wait-for', '/joint_states', '--wait-for-node',
                'flapper_recorder', '--ros-args', *sim_args)
    for topic in (f'{NODE}/parameters', '/joint_states'):
        wait_log(probe, recorder, f'first message on {topic} ')
    return recorder, sim


def stop(probe: SimProbe, *procs) -> None:
    for proc in procs:
        proc.send_signal(signal.SIGINT)
    for proc in procs:
        probe.spin_until(lambda: proc.poll() is not None)
        assert proc.returncode == 0, proc.log_path.read_text()


def test_the_example_controller_paced_in_real_time_matches_the_waveform_run(
        spawn, probe, tmp_path):
    # The waveform run, as fast as possible: 6 periods.
    recorder, sim = record(spawn, probe, tmp_path / 'waveform', *FAST)
    probe.resume()
    probe.spin_until(lambda: len(probe.means()) >= 6)
    stop(probe, recorder, sim)
    waveform = analyze(tmp_path / 'waveform').segments[0].mean_thrust
    assert waveform == pytest.approx(steady_mean_thrust(FlapperConfig()), rel=RTOL)
    for received in probe.received.values():
        received.clear()
    # The commanded run, paced at real_time_factor 1, the controller at 200 Hz.
    recorder, sim = record(spawn, probe, tmp_path / 'command', '-p', 'drive_source:=command',
                           '-p', 'real_time_factor:=1.0')
    controller = spawn('drive_sine', '--ros-args', '-p', 'sample_rate:=200.0')
    wait_log(probe, controller, 'streaming')
    # The controller sends its first second (its lead) on the paused sim's clock, which a
    # step publishes.
    probe.spin_until(lambda: probe.node.count_subscribers('/clock') >= 2)
    assert probe.trigger('step').success

    def accepted():
        if int(diagnostics_values(probe)['drive commands accepted']) >= 200:
            return True
        if not probe.node.count_publishers(TOPIC):
            return False
        assert probe.trigger('step').success  # a clock the controller may have missed
        return False
    probe.spin_until(accepted, timeout=60.0)
    probe.resume()
    # Until three cycles of the drive in a row agree (to 1e-4): on a machine so loaded that
    # the controller stalls for longer than its lead, the drive holds and the cycle around
    # it differs; the analysis takes such a stretch for a transient.

    def settled():
        means = probe.means()[1:]  # the first: the transient from rest
        last = means[-3:]
        return len(last) == 3 and max(last) - min(last) <= 1e-4 * abs(last[-1])
    probe.spin_until(settled, timeout=240.0)
    values = diagnostics_values(probe, after=len(probe.received['/diagnostics']))
    # The recorder first: a bag closed while the controller still streams holds no stretch
    # where the drive ran out of commands.
    stop(probe, recorder)
    stop(probe, controller, sim)
    segment = analyze(tmp_path / 'command').segments[0]
    assert segment.model_mean_thrust is None and 'commanded' in segment.model_error
    periods = ' '.join(f'{p.start:.3f}:{p.mean_thrust:.7g}' for p in segment.periods)
    assert len(segment.steady) >= 2, periods
    assert segment.mean_thrust == pytest.approx(waveform, rel=0.01), (
        periods, segment.transient, values)
    # Without ~/mean_thrust: periods at the drive's own upward zero crossings of y, the
    # thrust samples averaged over each (the trapezoid rule at 100 Hz, 0.3 % off).
    by_drive = analyze(tmp_path / 'command', periods='joint', joint='drive').segments[0]
    assert len(by_drive.steady) >= 2, [p.mean_thrust for p in by_drive.periods]
    assert by_drive.mean_thrust == pytest.approx(waveform, rel=0.01)
    print(f'by the crossings of the drive {by_drive.mean_thrust / waveform - 1:+.2e}')
    print(f'commanded {segment.mean_thrust!r} N over {len(segment.steady)} steady periods, '
          f'waveform {waveform!r} N: {segment.mean_thrust / waveform - 1:+.2e}; retimed '
          f'{values["drive commands late (retimed)"]}, delay {values["drive command delay [s]"]}')


def test_a_chain_takes_no_commands():
    values = {**default_values(), 'links': 3, 'drive_source': 'command'}
    with pytest.raises(ValueError, match='drive_source command needs links = 1'):
        SimSettings.from_values(values)


def test_drive_source_switches_at_runtime(spawn, probe):
    start(spawn, probe, '--ros-args', *FAST)
    probe.spin_until(lambda: len(probe.means()) >= 2)
    # The switch restarts the flapper, its drive at rest at 0, in force from the present.
    clock = probe.change('drive_source', 'command')
    probe.spin_until(lambda: diagnostics_values(probe)['drive source'] == 'command')

    def after():
        return [m for m in probe.received['/joint_states']
                if seconds(m.header.stamp) > clock + 0.05]
    probe.spin_until(lambda: len(after()) >= 10)
    for m in after():
        i = list(m.name).index('drive')
        assert (m.position[i], m.velocity[i]) == (0.0, 0.0)
    # One unstamped command, as `ros2 topic pub --once TOPIC sensor_msgs/msg/JointState
    # "{name: [drive], position: [0.05]}"` sends: reached from rest within the velocity
    # limit, then held.
    publisher = probe.node.create_publisher(JointState, TOPIC, QoSProfile(depth=10))
    probe.spin_until(lambda: publisher.get_subscription_count() > 0)
    publisher.publish(JointState(name=['drive'], position=[0.05]))

    def drive():
        return [(m.position[m.name.index('drive')], m.velocity[m.name.index('drive')])
                for m in probe.received['/joint_states']]
    probe.spin_until(lambda: drive() and drive()[-1] == (0.05, 0.0))
    limit = drive_limits(FlapperConfig()).velocity
    assert max(abs(v) for _, v in drive()) <= limit * (1 + SPEED_SLACK)
    values = diagnostics_values(probe, after=len(probe.received['/diagnostics']))
    assert values['drive commands late (retimed)'] == '1'
    # And back: the waveform drives it again.
    clock = probe.change('drive_source', 'waveform')
    probe.spin_until(lambda: len(probe.means(after=clock)) >= 2)
    assert probe.means(after=clock)[-1] == pytest.approx(
        steady_mean_thrust(FlapperConfig()), rel=0.05)
