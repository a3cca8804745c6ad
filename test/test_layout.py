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

"""The package's layers: only ``flapper_ros.nodes`` and the commands that start nodes use rclpy."""

import ast
from pathlib import Path
import pkgutil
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
STEPPER_CLASSES = {'Stepper', 'ChainStepper', 'CommandedStepper', 'FlapperStepper'}


def _isinstance_on_steppers(tree: ast.AST) -> list[int]:
    """Return the lines of ``isinstance(x, C)`` calls whose classes name a stepper class."""
    lines = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id == 'isinstance' and len(node.args) == 2):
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
        'bad = isinstance(s, chain.ChainStepper)\n'))
    assert found == [1, 4]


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
