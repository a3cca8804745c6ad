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
``flapper`` after a plain ``pip install .``: no rclpy, no ROS message packages, no ament.

Each command runs in a fresh interpreter in which every ROS 2 Python package (what
requirements.txt adds to setup.py's install_requires: rclpy, the message and interface
packages, ament_index_python, rosidl, rmw) fails to import as if it were not installed.  The
core commands must work; those that start nodes must say in one line how to get ROS.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import textwrap

from executables import executable
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import mean_thrust
import pytest
from synthetic_bags import run_messages, Stretch, write_bag

# Makes every ROS package fail to import; what follows it runs a command and sets `code`.
NO_ROS = textwrap.dedent("""
    import importlib.abc
    import sys

    def is_ros(name):
        top = name.partition('.')[0]
        return (top.startswith(('rcl', 'rmw', 'rosidl', 'ament', 'rpyutils', 'launch'))
                or top.endswith(('_msgs', '_srvs', '_interfaces')))

    class NotInstalled(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if is_ros(name):
                raise ModuleNotFoundError(f'No module named {name!r}', name=name)
            return None

    sys.meta_path.insert(0, NotInstalled())
    """)
CHECK = textwrap.dedent("""
    assert not [m for m in sys.modules if is_ros(m)], 'a ROS module was loaded'
    sys.exit(code)
    """)
# The dispatcher: `flapper ARGS`.
DISPATCHER = NO_ROS + textwrap.dedent("""
    from flapper_ros.cli.main import main
    code = main(sys.argv[1:])
    """) + CHECK
# An installed console script, run as its own file (the wrapper that pip or colcon wrote
# from setup.py's entry point): argv[1] is its path, the rest its arguments.
CONSOLE_SCRIPT = NO_ROS + textwrap.dedent("""
    import runpy
    script = sys.argv.pop(1)
    sys.argv[0] = script
    code = 0
    try:
        runpy.run_path(script, run_name='__main__')
    except SystemExit as stop:
        code = stop.code
    """) + CHECK


def flapper(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', DISPATCHER, *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=240)


def console_script(name: str, *args: str, cwd: Path | None = None
                   ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', CONSOLE_SCRIPT, executable(name),
                           *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=240)


@pytest.mark.parametrize('command', [['sim'], ['record', '-o', 'bag'], ['replay', 'bag'],
                                     ['demo'], ['view']])
def test_node_commands_say_in_one_line_how_to_get_ros(command, tmp_path):
    done = flapper(*command, cwd=tmp_path)
    says_in_one_line_how_to_get_ros(done, f'flapper {command[0]}', tmp_path)


def says_in_one_line_how_to_get_ros(done: subprocess.CompletedProcess, command: str,
                                    cwd: Path) -> None:
    assert done.returncode == 1, done.stderr
    assert done.stdout == ''
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f'{command}: needs ROS 2 (')
    assert 'pip install -r requirements.txt' in lines[0] and 'ROS 2 Jazzy' in lines[0]
    assert not (cwd / 'bag').exists()


@pytest.mark.parametrize('command', [['sim'], ['recorder', '-o', 'bag'], ['replay', 'bag'],
                                     ['optimizer'], ['view']])
def test_node_executables_say_in_one_line_how_to_get_ros(command, tmp_path):
    # What `ros2 run flapper_ros NAME` starts, after a plain pip install.
    done = console_script(*command, cwd=tmp_path)
    says_in_one_line_how_to_get_ros(done, command[0], tmp_path)


def test_thrust_needs_no_ros():
    done = flapper('thrust', '--medium', 'granular', '-b', '1', '-K', '1.3', '--json')
    assert done.returncode == 0, done.stderr
    (row,) = json.loads(done.stdout)
    # The paper's optimum, F = 0.85 at K_g = 1.3, as the core computes it with ROS around.
    expected = mean_thrust('granular', 1.0, 1.3).mean_thrust
    assert row['mean_thrust'] == pytest.approx(expected, rel=1e-9)
    assert row['mean_thrust'] == pytest.approx(0.85, abs=0.01)


def test_sweep_needs_no_ros(tmp_path):
    out = tmp_path / 'sweep.csv'
    done = flapper('sweep', '-b', '1', '-K', '0.5', '1.3', '--out', out, '--workers', '1')
    assert done.returncode == 0, done.stderr
    rows = out.read_text().splitlines()
    assert len(rows) == 3, rows  # header and two points


def test_analyze_and_bag_need_no_ros(tmp_path):
    config = FlapperConfig()
    bag = write_bag(tmp_path / 'run', run_messages([Stretch(config.frequency, 8, 1.25)]))
    done = flapper('analyze', bag, '--json')
    assert done.returncode == 0, done.stderr
    (segment,) = json.loads(done.stdout)['segments']
    assert segment['mean_thrust'] == pytest.approx(1.25, rel=1e-9)
    done = flapper('bag', 'info', bag)
    assert done.returncode == 0, done.stderr
    assert '/joint_states' in done.stdout


def test_figures_need_no_ros(tmp_path):
    done = flapper('figures', '--quick', '--out', tmp_path / 'figures')
    assert done.returncode == 0, done.stderr
    assert sorted((tmp_path / 'figures').glob('*.png'))
