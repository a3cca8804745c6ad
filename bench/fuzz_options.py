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
The long run of the option fuzz test (issue 25): bad option values for as long as asked.

Run ``.venv/bin/python bench/fuzz_options.py [--seconds 600] [--seed N]``.  Each case is a
command line of one of the commands or nodes (recorder, replay, optimizer, sim, demo,
thrust, sweep) with valid values for some options and a value out of its domain for one
(``test/option_fuzz.py``), run as a process on a ROS domain of its own; a case fails on a
traceback, a hang, an undocumented exit status or an error of more than one line.  Prints
the outcomes per command, every failure (a counterexample to fix, with its command line),
and the time per case against that of ``flapper --help`` measured in this run.
"""

from __future__ import annotations

import argparse
import collections
import os
from pathlib import Path
import random
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from executables import executable  # noqa: E402 (after the path to test/)
from flapper_ros.nodes.domains import claim_domain  # noqa: E402
import option_fuzz  # noqa: E402

DEADLINE = 120.0  # s a case may take before it counts as a hang


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--seconds', type=float, default=600.0, help='how long to run')
    parser.add_argument('--seed', type=int, default=0, help='first seed (one per case)')
    args = parser.parse_args()
    domain, lock = claim_domain()
    with lock:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        start = time.perf_counter()
        subprocess.run([executable('flapper'), '--help'], capture_output=True, env=env)
        baseline = time.perf_counter() - start
        outcomes: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        failures, times = [], []
        seed, end = args.seed, time.monotonic() + args.seconds
        while time.monotonic() < end:
            case = option_fuzz.draw(random.Random(seed))
            name = ' '.join((case.command.executable, *case.command.fixed[:1]))
            with tempfile.TemporaryDirectory(prefix='flapper_fuzz_options_') as out:
                begun = time.perf_counter()
                try:
                    done = option_fuzz.run(case, executable(case.command.executable), out,
                                           env, DEADLINE)
                    option_fuzz.check(case, done.returncode, done.stderr)
                    outcomes[name][f'exit {done.returncode}'] += 1
                except subprocess.TimeoutExpired:
                    outcomes[name]['hang'] += 1
                    failures.append((seed, case, f'no exit in {DEADLINE:g} s'))
                except AssertionError as err:
                    outcomes[name]['failed'] += 1
                    failures.append((seed, case, str(err)))
                times.append(time.perf_counter() - begun)
                if os.listdir(out) and case.command.executable == 'recorder':
                    failures.append((seed, case, f'left {os.listdir(out)} behind'))
            seed += 1
    print(f'{len(times)} cases (seeds {args.seed}..{seed - 1}) in {args.seconds:g} s')
    for name, counts in sorted(outcomes.items()):
        print(f'  {name}: ' + ', '.join(f'{k} {v}' for k, v in sorted(counts.items())))
    if times:
        mean = sum(times) / len(times)
        print(f'time per case {mean:.2f} s, {mean / baseline:.1f} x flapper --help '
              f'({baseline:.2f} s)')
    for seed_, case, reason in failures:
        print(f'FAILED seed {seed_}: {case.command.executable} {" ".join(case.args)}\n'
              f'  {reason}')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
