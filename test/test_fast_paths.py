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
The fast paths of issue 23 give today's numbers.

Compiled orbit passes and stroke tables against the Python loops they port, the interpreted
start-up, the scipy-free stationary angle, and sweeps that skip the pool.
"""

import math
import os
import subprocess
import sys

from flapper_ros.cli.startup import few_points
from flapper_ros.core import asymptotics, jit, orbit_pass, stroke, thrust
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.thrust import mean_thrust
from flapper_ros.core.waveform import Waveform
from flapper_ros.studies import sweep as sweep_module
from flapper_ros.studies.sweep import grid, sweep
import numpy as np
import pytest
from scipy.optimize import brentq

# A spread of (b, K) over both media, from slow orbits to stiff swings and long strokes.
SPREAD = [(b, k) for b in (0.05, 1.0, 8.0) for k in (0.03, 0.7, 1.3, 6.0, 40.0)]


def _python_pass(*args):
    """Stand-in for the compiled pass that always declines: the Python path runs."""
    return False, 0.0, 0.0, 0.0, 0.0


def _state(medium, b, k, rtol, wave='sine'):
    try:
        s = mean_thrust(medium, b, k, rtol=rtol, waveform=Waveform.parse(wave))
    except thrust.SolverError as err:
        return str(err)
    return s.mean_thrust, s.theta_amplitude, s.error, s.steps_per_period


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
@pytest.mark.parametrize('wave', ['sine', 'triangle', 'tanh:3'])
def test_compiled_orbit_pass_gives_the_python_paths_numbers_to_the_bit(
        monkeypatch, medium, wave):
    rtol = 1e-5
    fast = {case: _state(medium, *case, rtol, wave) for case in SPREAD}
    monkeypatch.setattr(thrust, 'compiled_pass', _python_pass)
    slow = {case: _state(medium, *case, rtol, wave) for case in SPREAD}
    assert fast == slow


def test_the_compiled_pass_declines_where_a_step_needs_halving_and_python_takes_over():
    # One step for a whole stroke of a stiff spring: neither Newton iteration converges, so
    # the compiled pass must hand the pass back, and the level's result is then the Python
    # pass's (with its halvings), warm start and trace included.
    model = thrust.make_model('granular', 50.0, 100.0)
    steps = thrust.uniform_steps(1)
    level = thrust._Level(model, steps)
    x0 = 0.005
    declined = orbit_pass.compiled_pass(*level.constants, level.t0, x0, level.array, True,
                                        level.warm.copy(), level.trace.copy())
    assert declined[0] is False
    trace, warm = [], {}
    expected = thrust.half_period(model, x0, steps, True, trace, warm)
    assert level.run(x0, forces=True) == expected
    assert level.path() == trace
    assert {k: tuple(row[1:]) for k, row in enumerate(level.warm.tolist()) if row[0]} == warm


STROKE_TABLES = """
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.waveform import Waveform
for k in (0.05, 1.3, 20.0):
    for wave in ('sine', 'triangle'):
        for s in stroke_thrust(k, [0.01, 0.5, 2.0, 30.0], rtol=1e-6,
                               waveform=Waveform.parse(wave)):
            print(repr((s.mean_thrust, s.theta_amplitude, s.error)))
"""


def test_compiled_stroke_tables_give_the_interpreted_kernels_numbers_to_the_bit():
    # The stroke table's nodes are one kernel: machine code and its Python agree bit for bit.
    runs = []
    for no_jit in (False, True):
        env = {k: v for k, v in os.environ.items() if k != 'FLAPPER_NO_JIT'}
        if no_jit:
            env['FLAPPER_NO_JIT'] = '1'
        done = subprocess.run([sys.executable, '-c', STROKE_TABLES], env=env,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr
        runs.append(done.stdout)
    assert runs[0] == runs[1]
    assert len(runs[0].splitlines()) == 24


def test_a_stroke_node_without_a_balance_says_where():
    # Beyond the stationary angle the spring's torque exceeds what the medium can hold.
    model = thrust.make_model('granular', 1.0, 1.3)
    table = stroke._Stroke.__new__(stroke._Stroke)
    table.model = model
    with pytest.raises(thrust.SolverError):
        table._solve(np.array([0.1, 0.2, 3.0]), None)


def test_stroke_and_compiled_core_agree_at_their_stated_accuracy_across_b_and_k():
    # The sweep chooses the stroke method for many b at one K, the core otherwise: the
    # two must agree to the rtol asked (relative, with the floor 1e-3 J_max).
    rtol = 1e-4
    floor = 1e-3 * 0.5 * (1.0 + 1.82 * math.cos(math.radians(13.8)))
    for k in (0.05, 0.4, 1.3, 5.0, 20.0):
        bs = [0.05, 0.3, 1.0, 4.0, 15.0]
        for b, state in zip(bs, stroke_thrust(k, bs, rtol=rtol)):
            core = mean_thrust('granular', b, k, rtol=rtol).mean_thrust
            assert abs(state.mean_thrust - core) <= 2.0 * rtol * max(abs(core), floor), (b, k)


@pytest.mark.parametrize('k', [1e-12, 1e-3, 0.3, 1.3, 9.0, 1e4, 1e12])
def test_stationary_angle_without_scipy_is_brents_root(k):
    theta = asymptotics.steady_angle(k)
    root = brentq(asymptotics.steady_torque_balance, 0.0, math.pi / 2, args=(k, 1.82,
                  math.radians(13.8)), xtol=1e-15, rtol=1e-15)
    assert theta == pytest.approx(root, rel=4e-15, abs=1e-15)
    assert 0.0 < theta < math.pi / 2


@pytest.mark.parametrize('argv, interpreted', [
    ('-b 1 -K 1.3', True), ('-b 1 -K 1.3 --rtol 1e-4', True), ('-b 1 -K 0.1 1.3 10', True),
    ('-b 1 -K 0.1 0.2 0.5 1 2 5 --rtol 1e-6', False),
    ('-b 1 -K ' + ' '.join(['1'] * 17) + ' --rtol 1e-4', True),
    ('-b 1 -K ' + ' '.join(['1'] * 40) + ' --rtol 1e-4', False),
    ('-b 1 -K 1 --links 2', False), ('-b 1 -K 1 --lin 2', False),
    ('-b 1 -K 1 --stiffness-profile 1,2', False), ('-b 200 -K 1', False),
    ('--length 0.1 --stiffness 0.26', True), ('-b 1 -K 1 --rtol=1e-4', True),
    ('-b 1 -K 1 --rtol 0', False),
])
def test_start_up_chooses_interpreted_kernels_for_little_work(argv, interpreted):
    assert few_points(argv.split()) is interpreted


def _modules_after(args):
    code = ('import sys; from flapper_ros.cli.main import main; main(sys.argv[1:]); '
            "print('numba' in sys.modules, 'scipy' in sys.modules, file=sys.stderr)")
    done = subprocess.run([sys.executable, '-c', code, 'thrust', *args], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout, done.stderr.split()[-2:]


@pytest.mark.skipif(not jit.ENABLED, reason='numba not installed or disabled')
def test_one_point_imports_neither_numba_nor_scipy_and_prints_the_compiled_numbers():
    out, loaded = _modules_after(['-b', '1', '-K', '1.3', '--json'])
    assert loaded == ['False', 'False']
    assert f"{mean_thrust('granular', 1.0, 1.3).mean_thrust!r}" in out
    # Many points, and chains, compile; the inherited environment carries no FLAPPER_NO_JIT.
    out, loaded = _modules_after(['-b', '1', '-K', *map(str, range(1, 12)), '--json'])
    assert loaded[0] == 'True'
    assert f"{mean_thrust('granular', 1.0, 11.0).mean_thrust!r}" in out


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason='one core: no pool by default')
def test_a_small_sweep_runs_in_this_process_and_a_large_one_in_a_pool(monkeypatch):
    def no_pool(workers):
        raise AssertionError(f'a pool of {workers} was started')

    monkeypatch.setattr(sweep_module, 'process_pool', no_pool)
    rows = sweep(grid('granular', 1.0, [0.5, 1.3, 3.0]), rtol=1e-4, progress=False)
    assert [r['mean_thrust'] for r in rows] == [
        mean_thrust('granular', 1.0, k, rtol=1e-4).mean_thrust for k in (0.5, 1.3, 3.0)]
    big = grid('granular', [0.5 + i for i in range(60)], [0.1 * (j + 1) for j in range(40)])
    with pytest.raises(AssertionError, match='pool of'):
        sweep(big, rtol=1e-4, progress=False)


def test_flapper_compile_says_so_when_there_is_nothing_to_compile():
    # The compiling run itself takes a minute of CPU (bench territory); without numba the
    # command must still succeed and say why it did nothing.
    env = dict(os.environ, FLAPPER_NO_JIT='1')
    done = subprocess.run([sys.executable, '-m', 'flapper_ros.cli.main', 'compile'], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert 'nothing to compile' in done.stdout
