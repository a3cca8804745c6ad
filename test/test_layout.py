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
The package's layers and shape.

Only ``flapper_ros.nodes`` and the commands that start nodes use rclpy; no package module is
over 600 lines without a reason; no test module imports another.
"""

import ast
from pathlib import Path
import pkgutil
import re
import subprocess
import sys

import flapper_ros

# Every module of these subpackages is imported in a fresh interpreter, which must end with
# no rclpy loaded: the physics, bags, analysis and studies run on a machine without ROS.
ROS_FREE = ('core', 'bag', 'analysis', 'studies', 'system', 'live')


def _modules(subpackage: str) -> list[str]:
    package = __import__(f'flapper_ros.{subpackage}', fromlist=['__path__'])
    return [f'flapper_ros.{subpackage}'] + [
        f'flapper_ros.{subpackage}.{info.name}' for info in pkgutil.iter_modules(package.__path__)]


def test_the_ros_free_layers_import_no_rclpy():
    modules = [name for subpackage in ROS_FREE for name in _modules(subpackage)]
    assert len(modules) > len(ROS_FREE)  # the walk found the modules, not only the packages
    code = ('import importlib, sys\n'
            f'for name in {modules!r}:\n'
            '    importlib.import_module(name)\n'
            "print(sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.')))\n")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '[]', out.stdout


def test_no_module_is_left_at_the_top_level():
    top = [info.name for info in pkgutil.iter_modules(flapper_ros.__path__) if not info.ispkg]
    assert top == [], f'modules outside the layered subpackages: {top}'


def test_the_simulator_starts_without_the_scipy_solvers():
    # quad and brentq serve the studies and the mean-thrust core; importing scipy.integrate
    # and scipy.optimize took half of the simulator's start-up, and every test starts one.
    code = ('import sys\n'
            'import flapper_ros.nodes.sim\n'
            "print(sorted(m for m in ('scipy.integrate', 'scipy.optimize', 'scipy.interpolate')"
            ' if m in sys.modules))\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '[]', out.stdout


# The stepper classes: outside the core, callers use the stepping interface they share
# (flapper_ros.core.stepping.FlapperStepper), never their class.
STEPPER_CLASSES = {'Stepper', 'ChainStepper', 'CommandedStepper', 'FlapperStepper',
                   'RodStepper'}


def _isinstance_on_steppers(tree: ast.AST) -> list[int]:
    """Return the lines of ``isinstance``/``issubclass`` calls that name a stepper class."""
    lines = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ('isinstance', 'issubclass') and len(node.args) == 2):
            continue
        classes = node.args[1]
        names = classes.elts if isinstance(classes, ast.Tuple) else [classes]
        for name in names:
            named = name.id if isinstance(name, ast.Name) else (
                name.attr if isinstance(name, ast.Attribute) else None)
            if named in STEPPER_CLASSES:
                lines.append(node.lineno)
    return lines


def test_the_check_for_isinstance_on_steppers_finds_one():
    found = _isinstance_on_steppers(ast.parse(
        'if isinstance(s, (Stepper, int)):\n    pass\nok = isinstance(s, float)\n'
        'bad = isinstance(s, chain.ChainStepper)\nrod = issubclass(t, RodStepper)\n'))
    assert found == [1, 4, 5]


def test_no_module_outside_the_core_branches_on_a_steppers_class():
    root = Path(flapper_ros.__path__[0])
    found = {}
    for path in sorted(root.rglob('*.py')):
        if path.relative_to(root).parts[0] == 'core':
            continue
        lines = _isinstance_on_steppers(ast.parse(path.read_text(), str(path)))
        if lines:
            found[str(path.relative_to(root))] = lines
    assert sum(1 for _ in root.rglob('*.py')) > 20  # the walk found the package
    assert found == {}, f'isinstance on a stepper class (use the stepping interface): {found}'


# --- issue 21: files by concern, tests that share their helpers ------------------------------

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / 'test'
# A package module longer than this holds several concerns, unless its top says why not in a
# comment line starting '# Size:' (within its first TOP lines, below the licence header).
MAX_LINES = 600
TOP = 40
# The modules over MAX_LINES today that issue 21 is splitting (other branches of this wave).
# The integrator empties this set as the splits land: the test fails for a module listed
# here that is no longer oversize (or gone), so the set cannot go stale.
PENDING_SPLIT: set[str] = set()


def oversize_modules(root: Path = ROOT) -> dict[str, int]:
    """Return {path: lines} of the package modules over MAX_LINES with no '# Size:' reason."""
    found = {}
    for path in sorted((root / 'flapper_ros').rglob('*.py')):
        lines = path.read_text().splitlines()
        reasoned = any(line.startswith('# Size:') for line in lines[:TOP])
        if len(lines) > MAX_LINES and not reasoned:
            found[path.relative_to(root).as_posix()] = len(lines)
    return found


def test_no_package_module_is_over_600_lines_without_a_reason():
    assert len(list((ROOT / 'flapper_ros').rglob('*.py'))) > 50  # the walk found the package
    oversize = oversize_modules()
    new = {path: n for path, n in oversize.items() if path not in PENDING_SPLIT}
    assert not new, (
        f'modules over {MAX_LINES} lines: split them by concern, or state the reason in a '
        f"'# Size:' comment at the top: {new}")
    done = sorted(PENDING_SPLIT - set(oversize))
    assert not done, f'split (or reasoned) now: remove from PENDING_SPLIT: {done}'


def test_the_size_check_counts_lines_and_reads_the_reason_at_the_top(tmp_path):
    package = tmp_path / 'flapper_ros' / 'sub'
    package.mkdir(parents=True)
    body = ['x = 1'] * MAX_LINES
    (package / 'short.py').write_text('\n'.join(body) + '\n')
    (package / 'long.py').write_text('\n'.join(body + ['y = 2']) + '\n')
    (package / 'reasoned.py').write_text('\n'.join(['# Size: one table'] + body) + '\n')
    (package / 'late.py').write_text('\n'.join(body[:TOP] + ['# Size: too late'] + body))
    assert oversize_modules(tmp_path) == {
        'flapper_ros/sub/late.py': MAX_LINES + TOP + 1,
        'flapper_ros/sub/long.py': MAX_LINES + 1}


# An import of a test module, in code or in a script a test runs: 'import test_x', 'from test_x'.
TEST_IMPORT = re.compile(r'^\s*(?:from|import)\s+(?:test\.)?(test_\w+)', re.MULTILINE)


def test_no_test_module_imports_another():
    modules = {path.stem for path in TESTS.glob('test_*.py')}
    assert 'test_layout' in modules
    found = []
    for path in sorted(TESTS.glob('*.py')):
        for match in TEST_IMPORT.finditer(path.read_text()):
            if match[1] in modules and match[1] != path.stem:
                found.append(f'{path.name} imports {match[1]}')
    assert not found, ('a test module is no library: move what is shared to conftest.py or '
                       f'a helper module (probes.py, ...): {found}')


def test_the_import_check_finds_imports_of_test_modules():
    assert TEST_IMPORT.findall('import os\nfrom test_a import b\n    import test_c\n') == [
        'test_a', 'test_c']
    assert TEST_IMPORT.findall('from probes import start\nimport tests_x\n') == []
    assert TEST_IMPORT.findall('from test.test_d import e\n') == ['test_d']
