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
The ``flapper`` command: one entry point, a subcommand per tool.

Each subcommand lives in its own module with its own argument parser; this file only
dispatches, importing the module on demand so that ``flapper thrust`` never loads rclpy.
"""

from __future__ import annotations

import importlib
import sys

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    'thrust': ('flapper_ros.cli.thrust', 'periodic-steady mean thrust F for given b and K'),
    'sim': ('flapper_ros.nodes.sim', 'run the simulator node (same as ros2 run flapper_ros sim)'),
    'record': ('flapper_ros.nodes.recorder', 'record topics into a rosbag2 MCAP bag'),
    'bag': ('flapper_ros.cli.bag', 'bag utilities: repair, info'),
    'analyze': ('flapper_ros.cli.analyze', 'period-averaged thrust from a bag'),
    'replay': ('flapper_ros.nodes.replay', 'republish a bag with its original timing'),
    'figures': ('flapper_ros.cli.figures', "regenerate the paper's figures"),
    'sweep': ('flapper_ros.cli.sweep', 'mean thrust over a parameter grid'),
    'demo': ('flapper_ros.cli.demo', 'simulate, record and analyse in one go'),
}


def usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    rows = '\n'.join(f'  {name:<{width}}  {text}' for name, (_, text) in SUBCOMMANDS.items())
    return (f'usage: flapper COMMAND [ARGS ...]\n\ncommands:\n{rows}\n\n'
            'exit status: 0 success, 1 failure (the reason on stderr), 2 usage error,\n'
            '128+N stopped by signal N (130 SIGINT, 143 SIGTERM).\n'
            '`flapper COMMAND --help` for the options of each.\n')


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ('-h', '--help'):
        sys.stdout.write(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        sys.stderr.write(f'flapper: unknown command {name!r}\n\n{usage()}')
        return 2
    module = importlib.import_module(SUBCOMMANDS[name][0])
    return module.main(rest) or 0


if __name__ == '__main__':
    sys.exit(main())
