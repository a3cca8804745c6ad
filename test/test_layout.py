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
