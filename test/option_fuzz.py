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
Seeded random command lines for every command and node, each with one value out of its domain.

A case is an executable, its arguments and what it must do: exit with the documented status,
2 for a usage error (an option's value or a start parameter's), with one error line on
stderr (after argparse's usage block, if any) and no traceback.  Every other option of the
case gets a value drawn from its valid ones, so the error is the drawn value's alone.  Used
by ``test_option_fuzz`` (a few seeds) and ``bench/fuzz_options.py`` (as many as fit in its
time).
"""

from __future__ import annotations

from dataclasses import dataclass
import random
import subprocess

from flapper_ros.core.parameters import MAX_LINKS

# Values no number option takes; and no integer option.  '--': Python 3.11's argparse made
# `--rate=--` an empty list, whatever the option's type (cli.exits.literal_double_dash).
_NOT_NUMBERS = ['', 'abc', 'nan', 'inf', '-inf', '1e999', '0x10', '1,5', ' ', '\u00e9', '--',
                '-', '-x', '--rate']
_NOT_INTEGERS = ['', 'abc', '1.5', '1e3', 'nan', '0x10', ' ', '\u00e9', '--', '-', '-x']
# rcl reads a -p value as YAML: these are no number of any range, or not YAML at all.
_NOT_ROS_NUMBERS = ['abc', '.nan', '.inf', '-.inf', '1e999', '[1, 2]', 'true', "'1.0'",
                    '{a: 1}', '', '--']
_NOT_ROS_INTEGERS = ['abc', '1.5', '.nan', '[1]', 'true', "'1'", '99999999999999999999', '',
                     '--']


@dataclass(frozen=True)
class Option:
    """An option (``--name`` or ``-p name``): values in its domain, and values out of it."""

    name: str
    valid: tuple[str, ...]
    invalid: tuple[str, ...]
    ros: bool = False  # a ROS parameter: -p name:=value

    @property
    def key(self) -> str:
        """Return what it sets: ``--max-bag-size`` and ``-p max_bag_size`` set the same."""
        return self.name.lstrip('-').replace('-', '_')

    def args(self, value: str) -> list[str]:
        return ['-p', f'{self.name}:={value}'] if self.ros else [f'{self.name}={value}']


def number(name: str, valid: list[str], out: list[str], ros: bool = False) -> Option:
    """Return a float option; ``out`` are numbers outside its range."""
    return Option(name, tuple(valid), tuple(out + (_NOT_ROS_NUMBERS if ros else _NOT_NUMBERS)),
                  ros)


def integer(name: str, valid: list[str], out: list[str], ros: bool = False) -> Option:
    """Return an integer option; ``out`` are integers outside its range."""
    return Option(name, tuple(valid),
                  tuple(out + (_NOT_ROS_INTEGERS if ros else _NOT_INTEGERS)), ros)


@dataclass(frozen=True)
class Command:
    """An executable, its fixed arguments, its options, and the statuses a bad one gives."""

    executable: str
    fixed: tuple[str, ...]
    options: tuple[Option, ...]
    prog: str


COMMANDS = (
    Command('recorder', ('--output-dir={out}',), (
        integer('--max-bag-size', ['0', '1000000'], ['-5', '-1']),
        number('--max-bag-duration', ['0', '2.5'], ['-1', '-0.5']),
        integer('--queue-depth', ['1', '100'], ['0', '-5', '2147483648', '1000001']),
        number('--chunk-interval', ['0', '0.5'], ['-1']),
        Option('--compression', ('none', 'zstd'), ('lz4', '', 'ZSTD', '--')),
        Option('--snapshot-node', ('/flapper_sim', ''), ('bad name!', '/a//b', '1abc', '--')),
        integer('max_bag_size', ['0', '1000'], ['-5'], ros=True),
        number('max_bag_duration', ['0.0', '1.5'], ['-1.0'], ros=True),
        integer('queue_depth', ['10', '1000'], ['0', '-1', '2147483648'], ros=True),
        number('chunk_interval', ['0.0', '0.5'], ['-0.5'], ros=True),
    ), 'recorder'),
    Command('replay', ('{out}/no_such_bag',), (
        number('--rate', ['1', '0.5', '100'], ['0', '-1']),
        number('--delay', ['0', '1.5'], ['-1']),
        number('--clock', ['40', '1'], ['0', '-1']),
    ), 'replay'),
    Command('optimizer', ('--once',), (
        number('tolerance', ['0.01', '0.5'], ['0.0', '2.0', '-1.0'], ros=True),
        integer('settle_periods', ['0', '3'], ['-1', '10001'], ros=True),
        integer('average_periods', ['1', '5'], ['0', '-1'], ros=True),
        integer('max_periods', ['80', '1'], ['0', '-3'], ros=True),
        number('target_timeout', ['30.0', '0.5'], ['0.0', '-1.0'], ros=True),
        number('probe_timeout', ['60.0', '1.0'], ['0.0', '-5.0'], ros=True),
        number('thrust_sign', ['-1.0', '1.0'], ['2.0', '-3.0'], ros=True),
        Option('thrust_topic', ('/flapper_sim/mean_thrust', 'thrust'),
               ('bad topic', '/a//b', '1x', '/x/'), ros=True),
    ), 'optimizer'),
    Command('sim', (), (
        integer('links', ['1', '3'], ['0', '-1', str(MAX_LINKS + 1), '1000'], ros=True),
        number('stiffness', ['0.26', '1.0'], ['0.0', '-1.0', '1e10'], ros=True),
        number('amplitude', ['0.1', '0.05'], ['0.0', '-0.1', '1001.0'], ros=True),
        number('frequency', ['1.0', '2.0'], ['0.0', '-1.0', '20000.0'], ros=True),
        number('time_step', ['0.001'], ['0.0', '2.0', '1e-9'], ros=True),
        number('waveform_shape', ['4.0', '0.0'], ['-1.0', '51.0'], ros=True),
        number('real_time_factor', ['1.0', '0.0'], ['-1.0', '20000.0'], ros=True),
        Option('medium', ('granular', 'viscous'), ('sand', '', 'GRANULAR', '1'), ros=True),
        Option('waveform', ('sine',), ('square', 'tanh:', '3'), ros=True),
        number('--orbit-time-limit', ['20', '5'], ['0', '-1']),
        number('--wait-timeout', ['60', '0'], ['-1']),
    ), 'sim'),
    Command('flapper', ('demo',), (
        integer('--domain-id', ['7', '0'], ['-1', '233', '300']),
        integer('--periods', ['8', '4'], ['1', '0', '-2']),
        number('--kg', ['1.3', '2.6'], ['0', '-1']),
    ), 'flapper demo'),
    Command('flapper', ('thrust',), (
        # b = 0 is no motion, F = 0: an answer, and b < 0 the mirror image of -b; an rtol of 2
        # is loose but taken.
        number('-b', ['1', '0.5', '-1'], []),
        number('-K', ['1.3', '0.1'], ['0', '-1']),
        integer('--links', ['1', '2'], ['0', '-1', str(MAX_LINKS + 1)]),
        number('--rtol', ['1e-6', '1e-3'], ['0', '-1']),
        number('--time-limit', ['60', '5'], ['0', '-1']),
    ), 'flapper thrust'),
    Command('flapper', ('sweep', '--no-progress'), (
        number('-b', ['1', '0.5'], ['0', '-1']),
        number('-K', ['1.3', '0.1'], ['0', '-1']),
        integer('--links', ['1', '2'], ['0', '-1', str(MAX_LINKS + 1)]),
        integer('--workers', ['1', '2'], ['0', '-1']),
        number('--time-limit', ['60', '5'], ['0', '-1']),
    ), 'flapper sweep'),
)


@dataclass(frozen=True)
class Case:
    """One command line with one value out of its domain."""

    command: Command
    args: tuple[str, ...]
    bad: str  # the option given the bad value, and the value


def draw(rng: random.Random, command: Command | None = None) -> Case:
    """Draw a case: some options with valid values, one (the last drawn) with a bad one."""
    command = command or rng.choice(COMMANDS)
    chosen = rng.sample(command.options, rng.randint(1, len(command.options)))
    # An option and its ROS parameter set one thing (the option wins): draw one of the two.
    bad_key = chosen[-1].key
    chosen = [o for o in chosen[:-1] if o.key != bad_key] + chosen[-1:]
    chosen = [o for i, o in enumerate(chosen) if o.key not in {p.key for p in chosen[i + 1:]}]
    *good, bad = chosen
    value = rng.choice(bad.invalid)
    own, ros = list(command.fixed), []
    for option, given in [*((o, rng.choice(o.valid)) for o in good), (bad, value)]:
        (ros if option.ros else own).extend(option.args(given))
    args = own + (['--ros-args', *ros] if ros else [])
    return Case(command, tuple(args), ' '.join(bad.args(value)))


def error_line(stderr: str) -> str:
    """
    Return the one error line of ``stderr``; AssertionError if there is not exactly one.

    argparse's usage block (``usage: ...`` and its indented continuation) may come first.
    """
    lines = stderr.splitlines()
    if lines and lines[0].startswith('usage: '):
        lines = lines[1:]
        while lines and lines[0].startswith(' '):
            lines = lines[1:]
    assert len(lines) == 1, f'not one error line:\n{stderr}'
    return lines[0]


def check(case: Case, status: int, stderr: str) -> None:
    """Assert that a case's run ended as documented: its status, one line, no traceback."""
    assert 'Traceback' not in stderr, stderr
    assert status == 2, f'{case.bad}: exit {status}\n{stderr}'
    assert error_line(stderr).startswith(f'{case.command.prog}: error: '), stderr


def run(case: Case, executable: str, out: str, env: dict[str, str],
        timeout: float) -> subprocess.CompletedProcess:
    """Run a case's command line (``{out}`` replaced by a scratch directory)."""
    args = [a.replace('{out}', out) for a in case.args]
    return subprocess.run([executable, *args], capture_output=True, text=True, env=env,
                          timeout=timeout, stdin=subprocess.DEVNULL)
