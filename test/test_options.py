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

import os
import signal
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
    (ConfigurationError('bad value'), 2), (ValueError('bad value'), 2),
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
