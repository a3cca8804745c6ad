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
The long run of the parameter property test (issue 10): many more draws, longer runs.

Run ``.venv/bin/python bench/bench_parameter_property.py [--draws 5000] [--max-steps 20000]
[--seed N]``.  Each draw changes one to three parameters of a running flapper to values
inside their declared ranges (``test/parameter_draws.py``); the node's validation either
refuses it with a reason or the change is applied as the node applies it and stepped for a
period (at most ``--max-steps``), every published number finite.  Prints the outcomes, the
reasons of refusal by rule, every failure (a counterexample to fix), and the time per draw
against the time per draw of the same cases at the CI's 3000-step cap, measured in this run.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
import random
import re
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from parameter_draws import run_case  # noqa: E402 (after the path to test/)


def run(draws: int, max_steps: int, seed: int) -> tuple[Counter, Counter, list[str], float]:
    rng = random.Random(seed)
    outcomes: Counter = Counter()
    rules: Counter = Counter()
    failures = []
    start = time.perf_counter()
    for _ in range(draws):
        try:
            outcome, detail = run_case(rng, max_steps)
        except AssertionError as err:
            outcomes['FAILED'] += 1
            failures.append(str(err))
            continue
        outcomes[outcome] += 1
        if outcome == 'rejected':
            # The rule, without the values: the text up to the first number or quote.
            rules[re.split(r"[0-9'(]", detail, maxsplit=1)[0].strip()] += 1
    return outcomes, rules, failures, time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--draws', type=int, default=5000)
    parser.add_argument('--max-steps', type=int, default=20000)
    parser.add_argument('--seed', type=int, default=int(time.time()))
    args = parser.parse_args()
    baseline = run(min(200, args.draws), 3000, args.seed)[3] / min(200, args.draws)
    outcomes, rules, failures, seconds = run(args.draws, args.max_steps, args.seed)
    print(f'seed {args.seed}: {args.draws} draws in {seconds:.1f} s, '
          f'{seconds / args.draws * 1e3:.2f} ms per draw '
          f'({seconds / args.draws / baseline:.2f}x the CI cap of 3000 steps, same seed)')
    for outcome, count in sorted(outcomes.items()):
        print(f'  {outcome:<9} {count:>6}')
    print('refused, by rule:')
    for rule, count in rules.most_common():
        print(f'  {count:>6}  {rule}')
    for failure in failures:
        print('FAILED:', failure)
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
