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
``flapper figures [paper] [links]``: the paper's figures, or the chains', as PNG and CSV.

The command line of :func:`flapper_ros.studies.figures.make_figures`: ``paper`` (the default)
is figs. 2 to 7, ``links`` the mean thrust against stiffness of chains of N = 1, 2, 5, 20
links in both media with the continuous filament's theory.  Status 0 when every figure was
written (a point without a result is a gap, reported on stderr), 1 when the computation or a
file failed, 2 for bad options.
"""

from __future__ import annotations

import argparse
import sys

from flapper_ros.cli import options
from flapper_ros.cli.exits import run_command, SUCCESS
from flapper_ros.studies.figures import FIGURES, LINKS, LINKS_TIME_LIMIT, make_figures

PROG = 'flapper figures'


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Regenerate the paper's figures, or the chains' (PNG), and their numbers "
                    '(CSV).')
    # A string default: argparse (3.11) checks a '*' positional's default against choices.
    p.add_argument('figures', nargs='*', choices=FIGURES, default=FIGURES[0],
                   metavar='FIGURE',
                   help="paper (default): the paper's figures 2 to 5 and figs. 6, 7 beyond it; "
                        'links: mean thrust against stiffness for chains of N = 1, 2, 5, 20 '
                        'links, both media')
    p.add_argument('--out', default='figures', help='output folder (default: figures)')
    p.add_argument('--quick', action='store_true',
                   help='small grids and looser accuracy, for a quick look')
    p.add_argument('--links', type=int, nargs='+', default=list(LINKS), metavar='N',
                   help="the links figure's numbers of links (default "
                        f'{" ".join(map(str, LINKS))})')
    p.add_argument('--time-limit', type=float, default=LINKS_TIME_LIMIT, metavar='SECONDS',
                   help='CPU time a point of the links figure may take before it is left '
                        f'out as a gap (default {LINKS_TIME_LIMIT:g})')
    options.add_pool_options(p)
    return p


def _run(args: argparse.Namespace) -> int:
    options.check_pool_options(args)
    figures = [args.figures] if isinstance(args.figures, str) else args.figures
    make_figures(args.out, figures=figures, quick=args.quick, workers=args.workers,
                 progress=not args.no_progress, time_limit=args.time_limit,
                 chains=args.links)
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
