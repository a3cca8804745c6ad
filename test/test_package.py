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
The package as ROS and pip see it: package.xml, a wheel, a colcon workspace, the README.

Both builds run offline on a copy of the source tree, so they neither write into the working
tree nor pick up what an earlier build left in it: pip builds a wheel with the environment's
own setuptools (no build isolation, no index), and colcon builds the package in a throw-away
workspace exactly as ``colcon build`` in a ROS workspace would.
"""

from __future__ import annotations

import ast
import configparser
from email.parser import Parser
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import textwrap
import tomllib
import zipfile

from catkin_pkg.package import parse_package
from executables import executable
from flapper_ros.core.parameters import PARAMETERS
import pytest
from rclpy.parameter import Parameter, parameter_dict_from_yaml_file

ROOT = Path(__file__).resolve().parents[1]
NAME = 'flapper_ros'


def copy_source(destination: Path) -> Path:
    """Copy the project's files to ``destination``, leaving out build output and caches."""
    def ignore(folder: str, names: list[str]) -> set[str]:
        top = Path(folder) == ROOT
        return {n for n in names
                if n.startswith('.') or n == '__pycache__' or n.endswith('.egg-info')
                or (top and n in ('build', 'install', 'log', 'out'))
                or (Path(folder, n) / 'pyvenv.cfg').exists()}

    shutil.copytree(ROOT, destination, ignore=ignore)
    return destination


@pytest.fixture(scope='module')
def source(tmp_path_factory) -> Path:
    return copy_source(tmp_path_factory.mktemp('source') / NAME)


@pytest.fixture(scope='module')
def wheel(source, tmp_path_factory) -> zipfile.ZipFile:
    """Build the wheel that ``pip install .`` would install."""
    out = tmp_path_factory.mktemp('wheel')
    subprocess.run(
        [sys.executable, '-m', 'pip', 'wheel', '--no-deps', '--no-build-isolation',
         '--no-index', '--quiet', '--wheel-dir', str(out), str(source)],
        check=True, timeout=120)
    (path,) = out.glob('*.whl')
    with zipfile.ZipFile(path) as archive:
        yield archive


def read_dist_info(archive: zipfile.ZipFile, name: str) -> str:
    (path,) = (n for n in archive.namelist() if n.endswith(f'.dist-info/{name}'))
    return archive.read(path).decode()


def console_scripts(archive: zipfile.ZipFile) -> list[str]:
    entry_points = configparser.ConfigParser()
    entry_points.read_string(read_dist_info(archive, 'entry_points.txt'))
    return list(entry_points['console_scripts'])


def test_package_xml_is_valid_format_3():
    warnings: list[str] = []
    package = parse_package(ROOT, warnings=warnings)
    package.validate()  # raises InvalidPackage on, among others, a malformed e-mail address
    assert warnings == []
    assert package.package_format == 3
    assert package.name == NAME
    assert package.get_build_type() == 'ament_python'
    assert {'rclpy', 'python3-numpy', 'python3-scipy'} <= {d.name for d in package.exec_depends}


# Imported modules that are not ROS packages -> their rosdep key (ros/rosdistro rosdep/*.yaml).
ROSDEP_KEYS = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'numba': 'python3-numba',
    'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
    'mcap_ros2': 'mcap-ros2-support', 'rosbags': 'python3-rosbags-pip',
}
# Imported, but with no rosdep key (package.xml says so in a comment), or optional extras
# (setup.py extras_require) imported only where they are asked for.
NO_KEY = {'mcap', 'lz4', 'zstandard', 'foxglove'}
OPTIONAL = {'pyarrow', 'distributed'}


def runtime_imports() -> set[str]:
    """Top-level modules that the package and its launch files import, the stdlib aside."""
    found: set[str] = set()
    for path in [*(ROOT / NAME).rglob('*.py'), *(ROOT / 'launch').glob('*.py')]:
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                found.update(alias.name.partition('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.partition('.')[0])
    return found - set(sys.stdlib_module_names) - {NAME, '__future__'}


def test_package_xml_depends_on_every_runtime_import():
    package = parse_package(ROOT)
    exec_depends = {d.name for d in package.exec_depends}
    imports = runtime_imports()
    assert {'rclpy', 'numpy', 'launch', 'launch_ros', 'mcap'} <= imports  # the walk works
    wanted = {ROSDEP_KEYS.get(module, module) for module in imports - NO_KEY - OPTIONAL}
    assert wanted - exec_depends == set()
    xml = (ROOT / 'package.xml').read_text(encoding='utf-8')
    for module in NO_KEY:
        assert f'pip install {module}' in xml, f'say in package.xml how to get {module}'
    assert {'ament_copyright', 'ament_flake8', 'ament_pep257', 'python3-pytest'} <= {
        d.name for d in package.test_depends}
    # No public home yet: no <url> rather than an invented one.
    assert package.urls == []


def test_wheel_metadata_agrees_with_package_xml(wheel):
    package = parse_package(ROOT)
    metadata = Parser().parsestr(read_dist_info(wheel, 'METADATA'))
    assert metadata['Name'].replace('-', '_') == package.name
    assert metadata['Version'] == package.version
    assert metadata['License'] == str(package.licenses[0])
    assert metadata['Maintainer-email'] == package.maintainers[0].email


def test_wheel_installs_ament_resources_and_commands(wheel):
    # Files under <name>-<version>.data/data/ install relative to the environment's prefix.
    data = {n.split('.data/data/', 1)[1] for n in wheel.namelist() if '.data/data/' in n}
    expected = {
        f'share/ament_index/resource_index/packages/{NAME}',
        f'share/{NAME}/package.xml',
        *(f'share/{NAME}/config/{p.name}' for p in (ROOT / 'config').glob('*.yaml')),
        f'share/{NAME}/launch/sim.launch.py',
        f'share/{NAME}/launch/sim_record.launch.py',
        f'share/{NAME}/urdf/flapper.urdf',
        f'share/{NAME}/foxglove/flapper.json',
        f'share/{NAME}/rviz/flapper.rviz',
    }
    assert expected <= data
    assert 'flapper' in console_scripts(wheel)


def test_pyproject_makes_pip_build_with_pep517():
    """
    Regression: a re-run of the README's setup lost the commands from .venv/bin.

    Python 3.11's pip 23 installed the package with ``setup.py develop`` once ``wheel`` was
    present, and that follows setup.cfg's ``[develop] script_dir`` into lib/flapper_ros.
    """
    with open(ROOT / 'pyproject.toml', 'rb') as f:
        build_system = tomllib.load(f)['build-system']
    assert build_system['build-backend'] == 'setuptools.build_meta'


def test_colcon_builds_the_ros_layout(source, wheel, tmp_path):
    """``colcon build`` finds an ament_python package and installs it where ``ros2 run`` looks."""
    env = dict(os.environ, COLCON_HOME=str(tmp_path / 'colcon_home'),
               COLCON_PYTHON_EXECUTABLE=sys.executable)
    for variable in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        env.pop(variable, None)

    done = subprocess.run(
        [executable('colcon'), '--log-base', str(tmp_path / 'log'), 'build',
         '--base-paths', str(source), '--build-base', str(tmp_path / 'build'),
         '--install-base', str(tmp_path / 'install'), '--event-handlers', 'console_direct-'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr

    prefix = tmp_path / 'install' / NAME
    for script in console_scripts(wheel):
        assert (prefix / 'lib' / NAME / script).is_file(), script
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / NAME).is_file()
    assert (prefix / 'share' / NAME / 'package.xml').is_file()
    for config in (ROOT / 'config').glob('*.yaml'):
        assert (prefix / 'share' / NAME / 'config' / config.name).is_file()
    for installed in ('launch/sim.launch.py', 'launch/sim_record.launch.py', 'urdf/flapper.urdf',
                      'foxglove/flapper.json', 'rviz/flapper.rviz'):
        assert (prefix / 'share' / NAME / installed).is_file(), installed

    # What `ros2 run flapper_ros flapper --help` does in a shell that sourced the workspace:
    # find the package's prefix through the ament index and run lib/flapper_ros/flapper.
    # The index finds it only if colcon took the package for ros.ament_python (a package.xml
    # it cannot read makes it a plain Python package, with no AMENT_PREFIX_PATH hook).
    probe = textwrap.dedent(f"""
        import subprocess, sys
        from ament_index_python.packages import get_package_prefix
        import {NAME}
        prefix = get_package_prefix('{NAME}')
        print(prefix, {NAME}.__file__, sep='\\n', flush=True)
        sys.exit(subprocess.run([f'{{prefix}}/lib/{NAME}/flapper', '--help']).returncode)
        """)
    done = subprocess.run(
        ['sh', '-c', '. "$1/setup.sh" && exec "$2" -c "$3"', 'sh',
         str(tmp_path / 'install'), sys.executable, probe],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    found_prefix, module, *usage = done.stdout.splitlines()
    assert Path(found_prefix) == prefix
    assert Path(module).is_relative_to(prefix), 'the sourced workspace must shadow the source'
    assert usage[0].startswith('usage: flapper'), done.stdout


def test_flapper_yaml_holds_the_parameter_table_defaults():
    """config/flapper.yaml is a ROS parameter file with every row of the table at its default."""
    messages = parameter_dict_from_yaml_file(str(ROOT / 'config' / 'flapper.yaml'),
                                             use_wildcard=True)
    loaded = {name: Parameter.from_parameter_msg(m) for name, m in messages.items()}
    expected = {p.name: p.default for p in PARAMETERS}
    assert set(loaded) == set(expected)
    for name, parameter in loaded.items():
        if expected[name] == []:
            # YAML's [] has no item type (rclpy makes it a bool array); the sim takes any
            # empty array for an empty double array (rclpy_internals.double_array).
            assert parameter.type_.name.endswith('_ARRAY') and not len(parameter.value), name
            continue
        # Written as 1.0, not 1, so that ROS types it as a double like the table does.
        assert parameter.type_ == Parameter.Type.from_parameter_value(expected[name]), name
        assert parameter.value == expected[name], name


def readme_commands() -> list[str]:
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    return [block.strip() for block in re.findall(r'^```(?:sh|bash)\n(.*?)^```', text,
                                                  flags=re.M | re.S)]


def test_readme_has_two_commands_and_ci_runs_the_test_one():
    commands = readme_commands()
    assert len(commands) == 2, commands
    assert all('\n' not in c for c in commands), 'each command is one line to copy'
    ci = (ROOT / '.ci' / 'run').read_text(encoding='utf-8').splitlines()
    assert commands[1] in ci, '.ci/run must run the README test command verbatim'
