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
``flapper figures``: regenerate the paper's figures (PNG) and their numbers (CSV).

The command line of :func:`flapper_ros.studies.figures.make_figures`.  Status 0 when every
figure was written, 1 when the computation or a file failed, 2 for bad options.
"""

from __future__ import annotations

import argparse
import sys

from flapper_ros.cli import options
from flapper_ros.cli.exits import run_command, SUCCESS
from flapper_ros.studies.figures import make_figures

PROG = 'flapper figures'


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description="Regenerate the paper's figures (PNG) and their numbers (CSV).")
    p.add_argument('--out', default='figures', help='output folder (default: figures)')
    p.add_argument('--quick', action='store_true',
                   help='small grids and looser accuracy, for a quick look')
    options.add_pool_options(p)
    return p


def _run(args: argparse.Namespace) -> int:
    options.check_pool_options(args)
    make_figures(args.out, quick=args.quick, workers=args.workers,
                 progress=not args.no_progress)
    print(f'figures written to {args.out}/')
    return SUCCESS


# The entry point every command has (parse, then run_command), as in cli/thrust.py and
# cli/sweep.py: three lines that name the command's own parser and body.
def main(argv: list[str] | None = None) -> int:
    """Run ``flapper figures``; return the exit status."""
    args = parser().parse_args(argv)
    return run_command(PROG, lambda: _run(args))


if __name__ == '__main__':
    sys.exit(main())
