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
The ``--help`` of every ``flapper`` command, from the installed command (issue 21).

Each names itself as it was started (``usage: flapper record``, not ``usage: recorder``),
shows no reST markup, and the optimizer's lists the parameters it takes.  The sweep's last
line counts in the right number.  The executables, whose name is the one they were started
by, and ``flapper bag``, run as the installed commands; the subcommands' help runs through
``flapper``'s ``main`` in this process (a process each only added a second of imports).
"""

from __future__ import annotations

import contextlib
import io
import subprocess

from executables import executable
from flapper_ros.cli import main
from flapper_ros.cli.main import EXECUTABLES, SUBCOMMANDS
from flapper_ros.nodes.optimizer import OPTIMIZER_PARAMETERS
import pytest

DEADLINE = 120.0  # s; generous: the machine is shared


def run(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*args], capture_output=True, text=True, timeout=DEADLINE, env=env)


def helped(*argv: str) -> subprocess.CompletedProcess:
    """Run ``flapper ARGV`` (a --help) through ``main`` here; return it as :func:`run` does."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main.main(list(argv))
        except SystemExit as exited:  # argparse's --help
            status = exited.code
    return subprocess.CompletedProcess(['flapper', *argv], status or 0, out.getvalue(),
                                       err.getvalue())


@pytest.mark.parametrize('command', sorted(SUBCOMMANDS))
def test_every_command_helps_under_its_own_name(command):
    done = helped(command, '--help')
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f'usage: flapper {command} '), done.stdout
    assert '``' not in done.stdout and ':func:' not in done.stdout
    assert 'Traceback' not in done.stderr


@pytest.mark.parametrize('name', sorted(EXECUTABLES))
def test_each_executable_helps_under_its_own_name(name, ros_env):
    # As ros2 run starts it: the executable's own name (view calls itself flapper view).
    done = run(executable(name), '--help', env=ros_env)
    assert done.returncode == 0, done.stderr
    usage = done.stdout.split('\n', 1)[0]
    assert usage.startswith((f'usage: {name} ', 'usage: flapper view ')), usage


def test_optimize_help_lists_every_parameter_with_its_default():
    done = helped('optimize', '--help')
    assert done.returncode == 0
    for name, (default, _, bounds) in OPTIMIZER_PARAMETERS.items():
        line = next((line for line in done.stdout.splitlines()
                     if line.startswith(f'  {name} (default ')), None)
        assert line is not None, f'{name} missing from:\n{done.stdout}'
        shown = f'{default:g}' if isinstance(default, float) else str(default)
        assert f'(default {shown}' in line
        if bounds is not None:
            assert f'in [{bounds[0]:g}, {bounds[1]:g}]' in line
    assert 'exit status' in done.stdout


def test_bag_help_is_plain_text():
    done = run(executable('flapper'), 'bag', '--help')
    assert done.returncode == 0
    assert '`' not in done.stdout and 'info' in done.stdout and 'repair' in done.stdout


@pytest.mark.parametrize('values, summary', [(['1'], '1 point in '), (['1', '2'], '2 points in ')])
def test_the_sweep_counts_its_points_in_words(tmp_path, values, summary):
    done = run(executable('flapper'), 'sweep', '--medium', 'viscous', '-b', '0.1',
               '-K', *values, '--no-progress')
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines()[-1].startswith(summary), done.stderr
