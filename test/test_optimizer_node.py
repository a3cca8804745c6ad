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
The ``optimizer`` node as ``ros2 run`` starts it, tuning real target processes over DDS.

Targets: the real ``sim`` node at ``real_time_factor`` 0, and ``noisy_target.py`` (the core's
stepper with Gaussian noise of 1 % of ``F`` on each period's mean).  The optimum is the core's,
located here with scipy's ``minimize_scalar``.  Nothing waits on wall time except the generous
deadlines that turn a hang into a failure.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import steady_mean_thrust
from probes import NodeProbe
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile
from scipy.optimize import minimize_scalar
from std_msgs.msg import Float64

NOISY = str(Path(__file__).with_name('noisy_target.py'))
CONFIG = FlapperConfig()
SCALE = CONFIG.torque_scale        # N*m/rad per unit of K_g
RUN_DEADLINE = 240.0               # a hung run fails with its reason, within pytest's 300 s
PROBE_LINE = re.compile(r'probe (\d+): stiffness = (\S+) -> thrust (\S+)')


@pytest.fixture(scope='module')
def optimum() -> float:
    """K_g of the most thrust at b = 1, located by the core."""
    found = minimize_scalar(
        lambda u: -steady_mean_thrust(CONFIG.with_dimensionless(1.0, math.exp(u))),
        bracket=(math.log(0.5), math.log(1.3), math.log(3.0)), tol=1e-8)
    return math.exp(found.x)


class Watcher(NodeProbe):
    """Subscribes to the optimizer's ~/best and ~/probe and reads the target's parameter."""

    def __init__(self, context) -> None:
        super().__init__(context, 'watcher', deadline=RUN_DEADLINE)
        qos = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.best: list[float] = []
        self.probed: list[float] = []
        self.node.create_subscription(Float64, '/optimizer/best',
                                      lambda m: self.best.append(m.data), qos)
        self.node.create_subscription(Float64, '/optimizer/probe',
                                      lambda m: self.probed.append(m.data), qos)

    def stiffness(self, target: str) -> float:
        value = self.call(GetParameters, f'{target}/get_parameters',
                          GetParameters.Request(names=['stiffness'])).values[0]
        assert value.type == ParameterType.PARAMETER_DOUBLE
        return value.double_value

    def resume(self, target: str) -> None:
        """Un-pause ``target`` (a sim started with ``--paused``)."""
        response = self.pause(False, node=target)
        assert response.success, response.message


PROBE = Watcher


def run_optimizer(spawn, probe: Watcher, *params: str,
                  paused: str | None = None) -> tuple[int, dict | None, str]:
    """
    Run ``optimizer --once`` with ``-p`` ``params``; return (exit code, JSON, log).

    :param paused: a paused sim, resumed once the watcher has the first ``~/probe``: a
        search at real_time_factor 0 takes a second or two, and DDS had not matched the
        watcher with the optimizer's writers within it (seen: the last ``~/best`` never came).
    """
    args = ['--once', '--ros-args'] + [a for p in params for a in ('-p', p)]
    proc = spawn('optimizer', *args)
    if paused is not None:
        probe.spin_until(lambda: probe.probed or proc.poll() is not None)
        probe.resume(paused)
    probe.spin_until(lambda: proc.poll() is not None)
    log = proc.log_path.read_text()
    lines = [line for line in log.splitlines() if line.startswith('{')]
    return proc.returncode, (json.loads(lines[-1]) if lines else None), log


def probes(log: str) -> list[tuple[float, float]]:
    return [(float(m[2]), float(m[3])) for m in PROBE_LINE.finditer(log)]


def assert_each_probe_is_the_cores(log: str) -> None:
    """
    Every probe's thrust is the core's at its own stiffness, not a period of another value.

    After ``settle_periods`` 1 a large change can leave a transient of up to about 2 % in the
    periods averaged, so each thrust must be within 5 % of the core's steady value; and where
    consecutive probes differ by more than 10 % in thrust, within a quarter of that
    difference: a period of the previous value would be off by all of it, the period the
    change fell in by about half.
    """
    found = probes(log)
    assert len(found) >= 5
    expected = [steady_mean_thrust(CONFIG.replace(stiffness=s)) for s, _ in found]
    for i, ((stiffness, thrust), f) in enumerate(zip(found, expected)):
        assert thrust == pytest.approx(f, rel=0.05), stiffness
        if i and abs(f - expected[i - 1]) > 0.1 * f:
            assert abs(thrust - f) < 0.25 * abs(f - expected[i - 1]), stiffness


@pytest.mark.parametrize('start', [0.1, 10.0])
def test_it_finds_the_cores_optimum_on_the_sim(spawn, probe, optimum, start):
    spawn('sim', '--paused', '--ros-args', '-p', 'real_time_factor:=0.0',
          '-p', f'stiffness:={start * SCALE!r}')
    code, result, log = run_optimizer(spawn, probe, paused='/flapper_sim')
    # Converged (0) as a rule, in 68 and 64 periods.  Each change's transient depends on the
    # phase it lands at, and one from K_g = 0.25 to 0.62 was still 0.4 % in the periods
    # averaged: once in 34 runs that cost the search a probe beyond the budget of 80 periods
    # (it needed 84), and it ended with its estimate (1), 0.03 % from the optimum.
    assert code in (0, 1), log
    assert ('converged: stiffness = ' in log) == (code == 0), log
    assert 'within [0, 1e+09] (log scale)' in log  # the sim's descriptor range
    assert 'Traceback' not in log
    assert result['parameter'] == 'stiffness'
    assert result['value'] / SCALE == pytest.approx(optimum, rel=0.02)
    assert result['periods'] <= 80
    assert result['mean_thrust'] == pytest.approx(
        steady_mean_thrust(CONFIG.replace(stiffness=result['value'])), rel=1e-3)
    # One line per probe, then one line of result; the first probe is the start.
    found = probes(log)
    assert found[0][0] == pytest.approx(start * SCALE)
    assert len(re.findall(r'(?:converged|max_periods): stiffness = ', log)) == 1
    # The noise-free sim: each probe's thrust is the core's at its own value.
    assert_each_probe_is_the_cores(log)
    # It leaves the target at the value found, and says so on its topics.
    assert probe.stiffness('/flapper_sim') == result['value']
    probe.spin_until(lambda: probe.best and probe.best[-1] == result['value'],
                     timeout=30.0)
    probe.spin_until(lambda: probe.probed and probe.probed[-1] == result['value'],
                     timeout=30.0)
    # Every probe logged (to 6 digits) was published on ~/probe.
    for value, _ in found:
        assert min(abs(p / value - 1.0) for p in probe.probed) < 1e-5, value


@pytest.mark.parametrize('start', [0.1, 10.0])
def test_within_5_percent_with_1_percent_noise(spawn, probe, optimum, start):
    spawn('python', NOISY, '--noise', '0.01', '--seed', str(int(start * 10)), '--ros-args',
          '-p', f'stiffness:={start * SCALE!r}')
    code, result, log = run_optimizer(spawn, probe, 'target_node:=/noisy_target',
                                      'thrust_topic:=/noisy_target/mean_thrust')
    # Converged (0), or budget spent (1) with the best estimate: both give the JSON.
    assert code in (0, 1), log
    assert ('converged: ' in log) == (code == 0)
    assert result['value'] / SCALE == pytest.approx(optimum, rel=0.05)
    assert result['periods'] <= 80
    assert probe.stiffness('/noisy_target') == result['value']


def test_bounds_come_from_the_descriptor_unless_given(spawn, probe):
    spawn('python', NOISY, '--noise', '0.0')
    # The default maximum would be the descriptor's 1e9; K_g = 0.5 keeps the optimum outside.
    code, result, log = run_optimizer(spawn, probe, 'target_node:=/noisy_target',
                                      'thrust_topic:=/noisy_target/mean_thrust',
                                      f'initial:={0.25 * SCALE!r}', f'maximum:={0.5 * SCALE!r}')
    assert code == 0, log
    assert f'within [0, {0.5 * SCALE:.6g}] (log scale)' in log
    assert result['value'] == pytest.approx(0.5 * SCALE, rel=1e-12)
    assert all(value <= 0.5 * SCALE * (1 + 1e-12) for value, _ in probes(log))


def test_no_period_of_one_value_is_attributed_to_another(spawn, probe):
    # Bursts: 2.5 periods per tick, so the old value's last periods reach the optimizer
    # after the target has answered the change, and a change lands mid-period.
    spawn('python', NOISY, '--noise', '0.0', '--steps', '2500', '--ros-args',
          '-p', f'stiffness:={0.1 * SCALE!r}')
    code, result, log = run_optimizer(spawn, probe, 'target_node:=/noisy_target',
                                      'thrust_topic:=/noisy_target/mean_thrust',
                                      'max_periods:=40')
    assert result is not None, log
    # Climbing from K_g = 0.1, consecutive probes differ by 15 % to 50 % in thrust: a period
    # of the previous value, or the one a change fell in, would be off by that much.
    assert_each_probe_is_the_cores(log)


REFUSED = {
    'missing': "parameter 'missing' does not exist",
    'length': "parameter 'length' is read-only",
    'label': "parameter 'label' is not a double",
    'count': "parameter 'count' is not a double",
}


def test_it_refuses_a_parameter_it_cannot_tune(spawn, probe):
    # One target for an optimizer per parameter, side by side: each refuses before a probe.
    spawn('python', NOISY, '--noise', '0.0')
    runs = {parameter: spawn('optimizer', '--once', '--ros-args',
                             '-p', 'target_node:=/noisy_target', '-p', f'parameter:={parameter}')
            for parameter in REFUSED}
    for parameter, reason in REFUSED.items():
        proc = runs[parameter]
        probe.spin_until(lambda: proc.poll() is not None)
        assert proc.returncode == 1, parameter
        log = proc.log_path.read_text()
        # The JSON line says why, with no estimate (no probe was made).
        result = json.loads([line for line in log.splitlines() if line.startswith('{')][-1])
        assert reason in result['error'] and result['value'] is None, result
        errors = [line for line in log.splitlines() if '[ERROR]' in line]
        assert len(errors) == 1 and reason in errors[0], log
        assert 'Traceback' not in log


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signals_stop_it_cleanly_waiting_and_tuning(spawn, sig):
    waiting = spawn('optimizer', '--ros-args', '-p', 'target_node:=/nobody')
    deadline = time.monotonic() + RUN_DEADLINE
    while 'waiting for /nobody' not in waiting.log_path.read_text():
        assert time.monotonic() < deadline and waiting.poll() is None
        time.sleep(0.05)
    waiting.send_signal(sig)
    assert waiting.wait(timeout=60) == 0
    spawn('python', NOISY, '--noise', '0.0')
    tuning = spawn('optimizer', '--ros-args', '-p', 'target_node:=/noisy_target',
                   '-p', 'thrust_topic:=/noisy_target/mean_thrust')
    while 'probe 1:' not in tuning.log_path.read_text():
        assert time.monotonic() < deadline and tuning.poll() is None
        time.sleep(0.05)
    tuning.send_signal(sig)
    assert tuning.wait(timeout=60) == 0
    for proc in (waiting, tuning):
        assert 'Traceback' not in proc.log_path.read_text()


def test_flapper_optimize_is_the_node(ros_env):
    out = subprocess.run([str(Path(sys.executable).parent / 'flapper'), 'optimize', '--help'],
                         env=ros_env, capture_output=True, text=True)
    assert out.returncode == 0
    assert '--once' in out.stdout


# --- issue 25: nothing waits forever --------------------------------------------------------

def wait_logged(proc, text: str, poll: float = 0.05) -> None:
    deadline = time.monotonic() + RUN_DEADLINE
    while text not in proc.log_path.read_text():
        assert time.monotonic() < deadline and proc.poll() is None, proc.log_path.read_text()
        time.sleep(poll)


def test_a_target_that_does_not_exist_ends_the_search_with_the_reason(spawn, probe):
    code, result, log = run_optimizer(spawn, probe, 'target_node:=/nobody',
                                      'target_timeout:=2.0')
    assert code == 1, log
    assert result['error'] == ('cannot tune /nobody: its parameter services did not appear '
                               'within target_timeout = 2 s (is the node running, under that '
                               'name?)'), result
    assert result['value'] is None and result['periods'] == 0
    assert 'Traceback' not in log


def test_a_paused_target_ends_the_probe_with_the_reason(spawn, probe):
    spawn('sim', '--paused', '--ros-args', '-p', 'real_time_factor:=0.0')
    code, result, log = run_optimizer(spawn, probe, 'probe_timeout:=3.0')
    assert code == 1, log
    assert result['error'].startswith('probe 1 (stiffness = 0.26) not measured within '
                                      'probe_timeout = 3 s (no period): is /flapper_sim '
                                      'paused, or gone?'), result
    assert 'Traceback' not in log


def test_a_target_that_dies_mid_search_ends_it_with_the_reason(spawn, probe):
    # Paced, so that the search is still going when it is killed: a probe takes a period or
    # two (0.5 s each at twice real time); after the kill none comes, and the search ends
    # once probe_timeout has passed.
    sim = spawn('sim', '--ros-args', '-p', 'real_time_factor:=2.0')
    proc = spawn('optimizer', '--once', '--ros-args', '-p', 'probe_timeout:=5.0',
                 '-p', 'settle_periods:=0', '-p', 'average_periods:=1')
    wait_logged(proc, 'probe 1:')
    sim.kill()
    sim.wait()
    probe.spin_until(lambda: proc.poll() is not None)
    log = proc.log_path.read_text()
    assert proc.returncode == 1, log
    result = json.loads([line for line in log.splitlines() if line.startswith('{')][-1])
    # Lost in a probe (no more periods), or in its change (no answer to set_parameters).
    assert ('not measured within probe_timeout = 5 s' in result['error']
            or 'no answer from /flapper_sim/set_parameters' in result['error']), result
    assert result['value'] is not None  # the estimate of the probes made
    assert 'Traceback' not in log


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_once_interrupted_exits_128_plus_the_signal_with_the_json(spawn, sig):
    proc = spawn('optimizer', '--once', '--ros-args', '-p', 'target_node:=/nobody',
                 '-p', 'target_timeout:=600.0')
    wait_logged(proc, 'waiting for /nobody')
    proc.send_signal(sig)
    assert proc.wait(timeout=60) == 128 + sig
    log = proc.log_path.read_text()
    result = json.loads([line for line in log.splitlines() if line.startswith('{')][-1])
    assert result['error'] == f'interrupted by {signal.Signals(sig).name}', result
    assert 'Traceback' not in log


@pytest.mark.parametrize('delay', [0.0, 0.005, 0.01, 0.02, 0.04])
def test_a_signal_as_it_starts_to_spin_exits_cleanly(spawn, delay):
    # The node logs its wait last in its constructor; the executor is made right after.  A
    # signal that raised there left it half made, and its __del__ traced back at exit.
    proc = spawn('optimizer', '--once', '--ros-args', '-p', 'target_node:=/nobody',
                 '-p', 'target_timeout:=600.0')
    wait_logged(proc, 'waiting for /nobody', poll=0.001)
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    log = proc.log_path.read_text()
    result = json.loads([line for line in log.splitlines() if line.startswith('{')][-1])
    assert result['error'] == 'interrupted by SIGTERM', result
    assert 'Traceback' not in log and 'Exception ignored' not in log, log


@pytest.mark.parametrize('option, reason', [
    ('tolerance:=0.0', 'tolerance'),
    ('settle_periods:=-1', 'settle_periods'),
    ('thrust_topic:=bad topic', 'bad topic'),
    ('target_timeout:=abc', 'target_timeout'),
])
def test_an_option_out_of_its_domain_is_one_line_and_exit_2(spawn, option, reason):
    proc = spawn('optimizer', '--once', '--ros-args', '-p', option)
    assert proc.wait(timeout=60) == 2
    log = proc.log_path.read_text()
    errors = [line for line in log.splitlines() if line.startswith('optimizer: error: ')]
    assert len(errors) == 1 and reason in errors[0], log
    assert 'Traceback' not in log
