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
The long run of the bag fuzz test (issue 25): damaged bags for as long as asked.

Run ``.venv/bin/python bench/fuzz_bags.py [--seconds 600] [--seed N]``.  Each case damages a
copy of a small bag one way (``test/bag_fuzz.py``: bit flips, a flip in the summary, a cut,
a record length overwritten, metadata.yaml replaced by random YAML) and runs ``bag info``,
``bag repair --check``, the analysis and ``bag repair`` on it; a case fails on a traceback, a
hang, an undocumented exit status, a lost intact message or a changed file without its copy.
Prints the outcomes per kind, every failure (a counterexample to fix, with the seed), and the
time per case against the time of the same tools on the undamaged bag, measured in this run.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import random
import shutil
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from bag_fuzz import _bag, fuzz, make_base  # noqa: E402 (after the path to test/)
from flapper_ros.analysis.periods import analyze  # noqa: E402


def baseline(rounds: int = 5) -> float:
    """Return the seconds the tools take on the undamaged bag (the median of ``rounds``)."""
    times = []
    with tempfile.TemporaryDirectory(prefix='flapper_fuzz_base_') as scratch:
        base = make_base(Path(scratch) / 'base')
        for _ in range(rounds):
            bag = Path(scratch) / 'case' / base.name
            shutil.rmtree(bag, ignore_errors=True)
            shutil.copytree(base, bag)
            start = time.perf_counter()
            _bag(['info', str(bag)])
            _bag(['repair', '--check', str(bag)])
            analyze(bag)
            _bag(['repair', str(bag)])
            times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--seed', type=int, default=random.SystemRandom().randrange(2**31))
    args = parser.parse_args(argv)
    intact = baseline()
    result = fuzz(args.seed, seconds=args.seconds)
    per_case = result['seconds'] / max(1, result['cases'])
    print(f"seed {result['seed']}: {result['cases']} cases in {result['seconds']:.1f} s")
    for outcome, count in sorted(result['outcomes'].items()):
        print(f'  {outcome:28s} {count}')
    print(f'time per case {per_case * 1e3:.0f} ms; the same tools on the undamaged bag '
          f'{intact * 1e3:.0f} ms (ratio {per_case / intact:.2f})')
    for failure in result['failures']:
        print(f'FAIL (seed {result["seed"]}): {failure}')
    return 1 if result['failures'] else 0


if __name__ == '__main__':
    sys.exit(main())
