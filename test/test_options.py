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

"""The shared option groups and the exit statuses of the commands."""

from __future__ import annotations

import gc
import json
import os
import signal
import subprocess
import sys
import time

from flapper_ros.cli import sweep as sweep_cli
from flapper_ros.cli import thrust as thrust_cli
from flapper_ros.cli.exits import run_command
from flapper_ros.cli.main import main as flapper
from flapper_ros.cli.options import model_values
from flapper_ros.core.errors import ConfigurationError, SolverError
from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, Medium, RATIO
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.params_file import ParamsFileError
from flapper_ros.core.thrust import mean_thrust
import pytest

MODEL = ('medium', 'ratio', 'gamma0', 'drag_ratio', 'rtol')


def test_thrust_and_sweep_share_the_model_options_and_their_defaults():
    single = thrust_cli._parser().parse_args(['-b', '1', '-K', '2'])
    grid = sweep_cli.parser().parse_args(['-b', '1', '-K', '2'])
    assert {k: getattr(single, k) for k in MODEL} == {k: getattr(grid, k) for k in MODEL}
    assert single.rtol == mean_thrust.__kwdefaults__['rtol']
    axes = model_values(grid)
    assert axes == {'medium': [Medium.GRANULAR], 'b': [1.0], 'K': [2.0], 'links': [1],
                    'ratio': [RATIO], 'gamma0': [GAMMA0], 'drag_ratio': [DRAG_RATIO]}


def test_the_medium_defaults_come_from_one_place():
    config = FlapperConfig()
    assert config.C_S / config.C_F == RATIO and config.gamma0 == GAMMA0
    assert config.drag_ratio == DRAG_RATIO and config.medium == Medium.GRANULAR
    assert (GranularMedium().ratio, GranularMedium().gamma0) == (RATIO, GAMMA0)
    assert mean_thrust.__kwdefaults__['ratio'] == RATIO
    assert f'default {RATIO:g}' in thrust_cli._parser().format_help()


def test_medium_is_a_string_enum_with_its_flags():
    assert Medium('viscous') is Medium.VISCOUS and Medium.GRANULAR == 'granular'
    assert Medium.GRANULAR.strokes and not Medium.VISCOUS.strokes
    assert (Medium.GRANULAR.k_name, Medium.VISCOUS.k_name) == ('K_g', 'K_v')
    with pytest.raises(ConfigurationError, match="medium must be 'granular' or 'viscous'"):
        Medium.of('sand')


@pytest.mark.parametrize('error,status', [
    # A ValueError of the package's (ParamsFileError's ancestry): a bare one is a bug now
    # (test_errors.py).
    (ConfigurationError('bad value'), 2), (ParamsFileError('bad value'), 2),
    (SolverError('no balance'), 1), (OSError(28, 'No space left on device', 'out.csv'), 1),
])
def test_usage_errors_exit_2_and_failures_1_in_one_line(capsys, error, status):
    def body() -> int:
        raise error

    assert run_command('flapper test', body) == status
    err = capsys.readouterr().err
    assert err.startswith('flapper test: error: ') and err.count('\n') == 1


def test_a_file_that_cannot_be_written_is_a_failure_not_a_usage_error(tmp_path, capsys):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    out = blocker / 'grid.csv'  # below a regular file: no directory can be made there
    argv = ['--medium', 'viscous', '-b', '1', '-K', '10', '--no-progress', '--workers', '1']
    assert sweep_cli.main([*argv, '--out', str(out)]) == 1
    assert capsys.readouterr().err.startswith('flapper sweep: error: ')


def test_help_documents_the_exit_statuses(capsys):
    assert flapper(['--help']) == 0
    text = capsys.readouterr().out
    assert '0 success, 1 failure' in text and '2 usage error' in text and '130 SIGINT' in text


@pytest.fixture
def own_signals():
    """Give the handlers back: run_command leaves them ignored once interrupted."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGALRM)}
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)


def _lose_an_interrupt() -> None:
    # What a finalizer does to an exception raised in it: print it and drop it.
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(60)  # the handler raises in here
    except KeyboardInterrupt:
        pass


def test_a_lost_interrupt_is_raised_again(own_signals, capsys):
    finished = []

    def body() -> int:
        _lose_an_interrupt()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the retry must end this
            time.sleep(0.01)
        finished.append(True)
        return 0

    assert run_command('flapper test', body) == 128 + signal.SIGTERM
    assert finished == []
    assert capsys.readouterr().err == 'flapper test: interrupted by SIGTERM\n'


# `flapper urdf` as the console script runs it (sys.argv), then the heap's freeze count.
WHOLE_PROCESS = ('import gc, sys\n{first}\nfrom flapper_ros.cli.main import main\n'
                 "sys.argv = ['flapper', 'urdf']\nstatus = main()\n"
                 'sys.stderr.write(f"{{status}} {{gc.get_freeze_count()}}")')


@pytest.mark.parametrize('first, frozen', [('', True), ('import rclpy', False)])
def test_the_console_command_leaves_its_heap_to_the_exit_unless_rclpy_is_loaded(
        first, frozen):
    # Frozen, the interpreter's last collections skip it (0.4 to 1.4 s of flapper figures'
    # exit); rclpy's handles are left to them.
    done = subprocess.run([sys.executable, '-c', WHOLE_PROCESS.format(first=first)],
                          capture_output=True, text=True, timeout=120)
    status, count = done.stderr.split()
    assert status == '0' and '<robot' in done.stdout, done.stderr
    assert (int(count) > 0) == frozen, done.stderr


def test_a_command_called_as_a_function_leaves_the_heap_alone(capsys):
    before = gc.get_freeze_count()
    assert flapper(['urdf']) == 0
    assert '<robot' in capsys.readouterr().out
    assert gc.get_freeze_count() == before


class _Finalized:
    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(60)  # the handler raises in here: out of a finalizer, it is unraisable


def test_an_interrupt_lost_in_a_finalizer_is_not_reported_as_a_traceback(
        own_signals, capsys, monkeypatch):
    # A fresh-clone run: Ctrl-C during `flapper thrust --links 10` printed "Exception
    # ignored in: <function ObjectRef.__del__>" and the KeyboardInterrupt's traceback, raised
    # in an llvmlite finalizer, before "interrupted by SIGINT".
    reported = []
    monkeypatch.setattr(sys, 'unraisablehook', reported.append)

    def body() -> int:
        _Finalized()  # freed at once: the interrupt is raised in its __del__, and lost
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the retry must end this
            time.sleep(0.01)
        return 0

    assert run_command('flapper test', body) == 128 + signal.SIGTERM
    assert reported == []
    assert capsys.readouterr().err == 'flapper test: interrupted by SIGTERM\n'
    assert sys.unraisablehook == reported.append  # given back


def test_an_interrupted_command_that_still_finishes_reports_the_signal(own_signals, capsys):
    def body() -> int:
        _lose_an_interrupt()
        return 0  # before the retry comes

    assert run_command('flapper test', body) == 128 + signal.SIGTERM
    assert 'interrupted by SIGTERM' in capsys.readouterr().err


def test_a_signal_during_the_cleanup_is_ignored(own_signals):
    cleaned = []

    def body() -> int:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(60)
        finally:
            os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C
            time.sleep(0.05)
            cleaned.append(True)
        return 0

    assert run_command('flapper test', body) == 128 + signal.SIGINT
    assert cleaned == [True]


@pytest.mark.parametrize('text', ['tanh:', 'tanh: ', 'sine:2', 'triangle:1'])
def test_a_waveform_with_a_colon_needs_tanh_and_its_shape(capsys, text):
    with pytest.raises(SystemExit) as exit_info:
        thrust_cli._parser().parse_args(['-b', '1', '-K', '1', '--waveform', text])
    assert exit_info.value.code == 2
    assert f'a waveform is NAME or tanh:SHAPE (a number after the colon), got {text!r}' in \
        capsys.readouterr().err


# --- issue 25: sizes checked before allocating, time limits, one line each ---------------

def usage_error(capsys, main, argv: list[str]) -> str:
    """Run a command expecting a usage error (exit 2); return its last line of stderr."""
    with pytest.raises(SystemExit) as exited:
        main(argv)
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    return err.splitlines()[-1]


def test_a_range_of_a_billion_values_is_refused_before_it_is_made(capsys):
    # It asked numpy for 7.45 GiB.
    line = usage_error(capsys, sweep_cli.main, ['-b', '0.1:1:1000000000', '-K', '1'])
    assert line == ('flapper sweep: error: argument -b: a range may span at most 1000000 '
                    "values, got 1000000000 in '0.1:1:1000000000'")


def test_a_grid_of_too_many_points_is_refused_before_it_is_made(capsys):
    argv = ['-b', '0.1:1:1000', '-K', '0.1:1:1000', '--ratio', '1:2:10', '--no-progress']
    assert sweep_cli.main(argv) == 2
    assert capsys.readouterr().err == ('flapper sweep: error: a grid may hold at most 1000000 '
                                       'points, these options span 10000000\n')


def test_thrust_of_a_b_beyond_any_resolution_fails_at_once(capsys):
    # b = 1e308 doubled its step count forever (8 |b| is inf).
    assert thrust_cli.main(['-b', '1e308', '-K', '1.3']) == 1
    assert capsys.readouterr().err == (
        'flapper thrust: error: b = 1e+308 needs more than 16384 steps a half period (8 |b| '
        "times the peak speed, to resolve the driven end's travel)\n")


def test_thrust_of_a_vanishing_stiffness_answers(capsys):
    # K_g = 1e-300 answered with scipy's "f(a) and f(b) must have different signs".
    assert thrust_cli.main(['-b', '1', '-K', '1e-300', '--json']) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert abs(row['mean_thrust']) < 1e-6  # a rod on no spring gives no thrust


def test_thrust_stops_at_its_time_limit_naming_the_point(capsys):
    # A 2-link chain at b = 8, K = 0.01 ran for more than 90 s.
    assert thrust_cli.main(['--links', '2', '-b', '8', '-K', '0.01', '--time-limit', '0.5']) == 1
    assert capsys.readouterr().err == ('flapper thrust: error: b = 8, K = 0.01: no answer '
                                       'within 0.5 s of CPU time (--time-limit 0.5)\n')


@pytest.mark.parametrize('value', ['0', '-1', 'nan', 'inf', 'x'])
def test_a_time_limit_must_be_finite_and_positive(capsys, value):
    line = usage_error(capsys, thrust_cli.main, ['-b', '1', '-K', '1', '--time-limit', value])
    assert line.startswith('flapper thrust: error: argument --time-limit: ')


@pytest.mark.parametrize('domain', ['-1', '233', '300'])
def test_demo_refuses_a_domain_id_out_of_range(capsys, domain):
    from flapper_ros.cli import demo
    line = usage_error(capsys, demo.main, [f'--domain-id={domain}'])
    assert line == (f'flapper demo: error: --domain-id must be in 0..232 (ROS 2 on Linux), '
                    f'got {domain}')
