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
Seeded fuzz of option values (issue 25): a bad value never traces back, hangs or says more.

Each command and node (recorder, replay, optimizer, sim with its ``-p`` parameters, ``links``
among them, demo, thrust, sweep) runs as a process with random valid values for some of its
options and a random bad one for another (``option_fuzz``); it must exit with the documented
status in one error line.  Two seeds per command keep it to 14 processes, each bounded by
its deadline; ``bench/fuzz_options.py`` runs as many as fit in a given time.
"""

from __future__ import annotations

import random
import subprocess

from executables import executable
from flapper_ros.cli import main
import option_fuzz
import pytest

DEADLINE = 120.0  # s; a hang is a failure, however loaded the machine
SEEDS = 2  # per command


@pytest.mark.parametrize('index', range(len(option_fuzz.COMMANDS)),
                         ids=[' '.join((c.executable, *c.fixed[:1])).split('=')[0]
                              for c in option_fuzz.COMMANDS])
@pytest.mark.parametrize('seed', range(SEEDS))
def test_a_bad_option_value_is_one_line_with_its_status(index, seed, ros_env, tmp_path):
    command = option_fuzz.COMMANDS[index]
    case = option_fuzz.draw(random.Random(f'{index}-{seed}'), command)
    out = tmp_path / 'out'
    out.mkdir()
    try:
        done = option_fuzz.run(case, executable(command.executable), str(out), ros_env,
                               DEADLINE)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{" ".join(case.args)}: no exit in {DEADLINE:g} s')
    option_fuzz.check(case, done.returncode, done.stderr)
    assert list(out.iterdir()) == [], 'a refused command line created something'


def test_the_draws_cover_every_option_and_keep_the_bad_value_last():
    # The generator itself: over many seeds every option gets a bad value, given as the case
    # says, and an option and its ROS parameter (which it overrides) are never both given.
    seen = set()
    for seed in range(3000):
        case = option_fuzz.draw(random.Random(seed))
        seen.add((case.command.prog, case.bad.split('=')[0].split(':=')[0]))
        assert case.bad in ' '.join(case.args)
        keys = [a.lstrip('-').split('=')[0].split(':=')[0].replace('-', '_')
                for a in case.args if a.startswith('--') and a != '--ros-args'
                or ':=' in a]
        assert len(keys) == len(set(keys)), case.args
    expected = {(c.prog, ' '.join(o.args('')).split('=')[0].split(':=')[0])
                for c in option_fuzz.COMMANDS for o in c.options}
    assert expected <= seen, expected - seen


# Each command's parser, one of its options given `--` as its value: Python 3.11's argparse
# made that value an empty list, whatever the option's type, and the command traced back on
# it (`replay --rate=--`: TypeError).  Parsing fails before any node or work starts: in-process.
@pytest.mark.parametrize('argv', [
    ('thrust', '-b=--', '-K', '1'), ('thrust', '-b', '1', '-K=--'),
    ('thrust', '-b', '1', '-K', '1', '--links=--'), ('sweep', '-b=--', '-K', '1'),
    ('figures', '--workers=--'), ('analyze', 'bag', '--settle-tol=--'), ('urdf', '--links=--'),
    ('record', '--max-bag-size=--'), ('record', '--compression=--'),
    ('replay', 'bag', '--rate=--'), ('replay', 'bag', '--delay=--'),
    ('replay', 'bag', '--clock=--'), ('sim', '--orbit-time-limit=--'), ('demo', '--kg=--'),
    ('view', '--port=--'), ('view', '--topics=--'), ('view', '--linger=--')],
    ids=' '.join)
def test_an_option_given_double_dash_is_one_usage_line(argv, capsys):
    try:
        status = main.main(list(argv))
    except SystemExit as exited:
        status = exited.code
    err = capsys.readouterr().err
    assert status == 2, err
    line = option_fuzz.error_line(err)
    assert line.startswith(f'flapper {argv[0]}: error: ') and "'--'" in line, line


# A parameter every node declares, of the wrong type: rclpy refuses it as the node is made,
# which traced back in the recorder, replay, view and drive_sine (its own `amplitude`; its
# use_sim_time is fixed).  Processes: the refusal happens in rclpy, past the parsing.
@pytest.mark.parametrize('command, args', [
    ('sim', ()), ('recorder', ('-o', '{out}/bag')), ('replay', ('{out}/bag',)),
    ('optimizer', ('--once',)), ('view', ()), ('drive_sine', ())], ids=lambda x: x or '-')
def test_a_start_parameter_rclpy_refuses_is_one_usage_line(command, args, ros_env, tmp_path):
    parameter = 'amplitude' if command == 'drive_sine' else 'use_sim_time'
    done = subprocess.run(
        [executable(command), *(a.replace('{out}', str(tmp_path)) for a in args),
         '--ros-args', '-p', f'{parameter}:=abc'],
        capture_output=True, text=True, env=ros_env, timeout=DEADLINE, stdin=subprocess.DEVNULL)
    assert done.returncode == 2, done.stderr
    assert 'Traceback' not in done.stderr, done.stderr
    line = option_fuzz.error_line(done.stderr)
    prog = 'flapper view' if command == 'view' else command  # view names itself so
    assert line.startswith(f'{prog}: error: ') and f"parameter '{parameter}'" in line, line
    assert list(tmp_path.iterdir()) == [], 'a refused start created something'
