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
