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
dispatches, importing the module on demand so that ``flapper thrust`` never loads rclpy.  After
a plain ``pip install .`` (no ROS), the commands that start nodes say in one line how to get
ROS instead of failing with a traceback; so do the node executables (``sim``, ``recorder``,
``replay``, ``optimizer``, ``view``, what ``ros2 run flapper_ros NAME`` starts), whose entry
points are the functions of that name here.
"""

from __future__ import annotations

import gc
import importlib
import sys
from typing import Callable, Sequence

from flapper_ros.cli.exits import literal_double_dash
from flapper_ros.cli.startup import few_points, interpreted_kernels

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
    'optimize': ('flapper_ros.nodes.optimizer', 'tune a parameter online for the most thrust'),
    'drive-sine': ('flapper_ros.nodes.drive_sine',
                   'stream a sine drive command to the sim (drive_source command)'),
    'view': ('flapper_ros.nodes.view', 'serve the running topics to the Foxglove app'),
    'demo': ('flapper_ros.cli.demo', 'simulate, record and analyse in one go'),
    'urdf': ('flapper_ros.core.urdf', 'print the URDF of the flapper (--links N: N links)'),
    'compile': ('flapper_ros.cli.compile',
                "compile the kernels into numba's cache (once after an install)"),
}


# subcommand -> whether its arguments ask for so little work that interpreted kernels start
# sooner than compiled ones (flapper_ros.cli.startup); the others always compile.
INTERPRETED_WHEN: dict[str, Callable[[Sequence[str]], bool]] = {'thrust': few_points}

# The ROS 2 Python packages the nodes import (requirements.txt installs them as wheels).
ROS_MODULES = frozenset({
    'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'rosgraph_msgs', 'std_msgs', 'std_srvs',
    'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs', 'visualization_msgs',
    'ament_index_python', 'rosidl_runtime_py', 'rpyutils'})
NO_ROS = ('{command}: needs ROS 2 ({module} is not installed): pip install -r '
          'requirements.txt, or source a ROS 2 Jazzy install (. /opt/ros/jazzy/setup.sh)\n')
# The node executables (setup.py's console scripts) -> the module whose main they run.
EXECUTABLES: dict[str, str] = {
    'sim': 'flapper_ros.nodes.sim',
    'recorder': 'flapper_ros.nodes.recorder',
    'replay': 'flapper_ros.nodes.replay',
    'optimizer': 'flapper_ros.nodes.optimizer',
    'drive_sine': 'flapper_ros.nodes.drive_sine',
    'view': 'flapper_ros.nodes.view',
}


def usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    rows = '\n'.join(f'  {name:<{width}}  {text}' for name, (_, text) in SUBCOMMANDS.items())
    return (f'usage: flapper COMMAND [ARGS ...]\n\ncommands:\n{rows}\n\n'
            'exit status: 0 success, 1 failure (the reason on stderr), 2 usage error,\n'
            '128+N stopped by signal N (130 SIGINT, 143 SIGTERM).\n'
            '`flapper COMMAND --help` for the options of each.\n')


def main(argv: list[str] | None = None) -> int:
    """Run ``flapper COMMAND ARGS``: ``argv``, or the process's arguments for None."""
    whole_process = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ('-h', '--help'):
        sys.stdout.write(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        sys.stderr.write(f'flapper: unknown command {name!r}\n\n{usage()}')
        return 2
    chooser = INTERPRETED_WHEN.get(name)
    return run_guarded(f'flapper {name}', SUBCOMMANDS[name][0], rest,
                       interpreted=chooser is not None and chooser(rest),
                       whole_process=whole_process) or 0


def skip_final_collections() -> None:
    """
    Freeze the heap for the process's exit, unless rclpy is loaded and still holds DDS.

    The interpreter's last collections walk every object left, numba's, scipy's and
    matplotlib's among them: 0.4 to 1.4 s after flapper figures had written its last file
    (0.3 s after importing matplotlib alone), 0.8 s after a sim had stopped.  By then a
    command has closed its files and shut its pools down; what the collector would still
    free, the process's end frees.  With rclpy loaded, only once each context the node made
    is destroyed (:func:`~flapper_ros.nodes.signals.rclpy_released`), and after one
    collection of our own: a context holds its DDS participant and shared-memory files
    until the last of its handles is freed, and a frozen handle in a cycle would never be.
    """
    if 'rclpy' in sys.modules:
        signals = sys.modules.get('flapper_ros.nodes.signals')
        if signals is None or not signals.rclpy_released():
            return
        gc.collect()
    gc.freeze()


def run_guarded(command: str, module_name: str, argv: list[str] | None,
                interpreted: bool = False, whole_process: bool = False) -> int | None:
    """
    Import ``module_name`` and return what its ``main(argv)`` does (``main()`` for None).

    ``interpreted``: import it with the kernels interpreted, not compiled
    (:func:`~flapper_ros.cli.startup.interpreted_kernels`).  ``whole_process``: the process
    ends when this returns (:func:`skip_final_collections`; always so for ``argv`` None, a
    node executable).  A ROS package missing, at import or while running, is one line on
    stderr naming ``command`` and how to get ROS, and exit status 1; any other missing
    module is raised.
    """
    literal_double_dash()
    try:
        with interpreted_kernels(interpreted):
            module = importlib.import_module(module_name)
        status = module.main() if argv is None else module.main(argv)
        if whole_process or argv is None:
            skip_final_collections()
        return status
    except ModuleNotFoundError as err:
        missing = (err.name or '').partition('.')[0]
        if missing not in ROS_MODULES:
            raise
        sys.stderr.write(NO_ROS.format(command=command, module=missing))
        return 1


# The node executables: main() reads sys.argv as a console script's own main does.  One
# function each, the same three lines, because a console_scripts entry point names a function.

def sim() -> int | None:
    """Run the ``sim`` executable (``ros2 run flapper_ros sim``)."""
    return run_guarded('sim', EXECUTABLES['sim'], None)


def recorder() -> int | None:
    """Run the ``recorder`` executable."""
    return run_guarded('recorder', EXECUTABLES['recorder'], None)


def replay() -> int | None:
    """Run the ``replay`` executable."""
    return run_guarded('replay', EXECUTABLES['replay'], None)


def optimizer() -> int | None:
    """Run the ``optimizer`` executable."""
    return run_guarded('optimizer', EXECUTABLES['optimizer'], None)


def drive_sine() -> int | None:
    """Run the ``drive_sine`` executable, the example controller."""
    return run_guarded('drive_sine', EXECUTABLES['drive_sine'], None)


def view() -> int | None:
    """Run the ``view`` executable (``ros2 run flapper_ros view``)."""
    return run_guarded('view', EXECUTABLES['view'], None)


if __name__ == '__main__':
    sys.exit(main())
