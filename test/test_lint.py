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
The ament linters, run as ``colcon test`` would run them, but from the pip-installed tools.

``ament_flake8`` and ``ament_pep257`` are the Jazzy packages themselves, with their own
configuration; ``ament_copyright`` has no PyPI release, so the licence header is checked
here against the Apache-2.0 text every file carries.
"""

from __future__ import annotations

import configparser
from pathlib import Path
import re
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]

# What colcon, pip and a virtual environment leave at the top of the tree; not our code.
NOT_SOURCE = {'build', 'install', 'log'}

COPYRIGHT = re.compile(r'# Copyright \d{4}(-\d{4})? \S.*')
LICENCE = """\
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


def source_paths() -> list[str]:
    """Return the top-level Python files and folders of the project, as absolute paths."""
    paths = []
    for entry in sorted(ROOT.iterdir()):
        if entry.name.startswith(('.', '_')) or entry.name in NOT_SOURCE:
            continue
        if entry.is_file() and entry.suffix == '.py':
            paths.append(str(entry))
        elif entry.is_dir() and not (entry / 'pyvenv.cfg').exists() and any(entry.rglob('*.py')):
            paths.append(str(entry))
    return paths


def python_files() -> list[Path]:
    paths = map(Path, source_paths())
    return [f for p in paths for f in ([p] if p.is_file() else sorted(p.rglob('*.py')))]


def test_sources_are_found():
    names = {Path(p).name for p in source_paths()}
    assert {'flapper_ros', 'test', 'setup.py'} <= names, names


def require(module: str) -> None:
    # Test dependencies of package.xml; a workspace without them (the ros2-peer venv) skips.
    pytest.importorskip(module, reason=f'{module} is not installed (package.xml test_depend; '
                                       'pip: requirements-test.txt)')


@pytest.mark.flake8
def test_flake8():
    require('ament_flake8')
    require('flake8_quotes')
    # In a process of its own: flake8 forks its workers, and forking this one, which may run
    # threads already (loading rclpy starts some), can deadlock (Python 3.12 warns of it).
    # 10 s of CPU, but over 120 s of wall time at a load of 30 (seen): within pytest's 300 s.
    done = subprocess.run([sys.executable, '-m', 'ament_flake8.main', *source_paths()],
                          capture_output=True, text=True, timeout=270)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.pep257
def test_pep257():
    require('ament_pep257')
    from ament_pep257.main import main as pep257_main

    # ament_pep257 prints each problem to stderr, which pytest shows on failure.
    assert pep257_main(argv=source_paths()) == 0, 'pep257 errors: see the captured stderr'


@pytest.mark.parametrize('path', python_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_copyright(path: Path):
    lines = path.read_text(encoding='utf-8').splitlines(keepends=True)
    if lines and lines[0].startswith('#!'):
        lines = lines[1:]
    assert lines and COPYRIGHT.fullmatch(lines[0].rstrip('\n')), (
        f'{path.name}: the first line must be "# Copyright YEAR HOLDER"')
    assert ''.join(lines[1:1 + LICENCE.count('\n')]) == LICENCE, (
        f'{path.name}: the Apache-2.0 header must follow the copyright line verbatim')


def test_setup_cfg_flake8_is_ament_configuration():
    """A plain ``flake8`` in the source tree (setup.cfg) must judge as ament_flake8 does."""
    require('ament_flake8')
    import ament_flake8

    ament_ini = Path(ament_flake8.__file__).parent / 'configuration' / 'ament_flake8.ini'
    ament, ours = configparser.ConfigParser(), configparser.ConfigParser()
    ament.read(ament_ini)
    ours.read(ROOT / 'setup.cfg')
    assert dict(ours['flake8']) == dict(ament['flake8'])
