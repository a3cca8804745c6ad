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

"""The type check: mypy over the whole package, strict for core/ and system/ (pyproject.toml)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]


def test_the_package_type_checks():
    # The cache lives in the environment, so a second run checks only what changed.
    done = subprocess.run(
        [sys.executable, '-m', 'mypy', '--config-file', str(ROOT / 'pyproject.toml'),
         '--cache-dir', str(Path(sys.prefix) / '.mypy_cache'), str(ROOT / 'flapper_ros')],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_core_is_checked_strictly(tmp_path):
    # The same configuration must reject an untyped function in the core and accept it
    # elsewhere: proof that the strict section applies, and only there.
    core = tmp_path / 'flapper_ros' / 'core'
    system = tmp_path / 'flapper_ros' / 'system'
    other = tmp_path / 'flapper_ros' / 'studies'
    for package in (tmp_path / 'flapper_ros', core, system, other):
        package.mkdir(exist_ok=True)
        (package / '__init__.py').write_text('')
    for package in (core, system, other):
        (package / 'loose.py').write_text('def double(x):\n    return 2 * x\n')
    done = subprocess.run(
        [sys.executable, '-m', 'mypy', '--config-file', str(ROOT / 'pyproject.toml'),
         '--cache-dir', str(tmp_path / 'cache'), 'flapper_ros'],
        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    for strict in ('core', 'system'):
        assert f'flapper_ros/{strict}/loose.py:1: error: Function is missing a type annotation' \
            in done.stdout, done.stdout
    assert 'studies/loose.py' not in done.stdout, done.stdout
