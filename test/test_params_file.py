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
The launch files' ``params_file``, read before anything starts: a bad one stops the launch.

``sim.launch.py`` reads the file with :func:`flapper_ros.core.params_file.sim_file_parameters`
before it makes the sim's action; the error it raises is what ``ros2 launch`` prints as it
stops.  (``test_launch.py`` runs the launch files themselves where launch_ros is installed.)
"""

from __future__ import annotations

import ast
from pathlib import Path

from flapper_ros.core.params_file import ParamsFileError, sim_file_parameters
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize('name', ['flapper.yaml', 'viscous.yaml'])
def test_the_installed_files_read(name):
    values = sim_file_parameters(ROOT / 'config' / name)
    assert values['medium'] in ('granular', 'viscous') and 'stiffness' in values


def test_node_keys_apply_in_rcl_order(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    stiffness: 1.0\n    length: 0.2\n'
                    '/flapper_sim:\n  ros__parameters:\n    stiffness: 2.0\n'
                    'other_node:\n  ros__parameters:\n    length: 9.0\n')
    assert sim_file_parameters(path) == {'stiffness': 2.0, 'length': 0.2}


@pytest.mark.parametrize('content, message', [
    (None, "params_file '{}' does not exist"),
    ('dir', "params_file '{}' is a directory, not a file"),
    (b'\xff\xfe stiffness', "params_file '{}' cannot be read: 'utf-8' codec can't decode"),
    ('/**: [unclosed', "params_file '{}' is not valid YAML: "),
    ('- 1\n- 2\n', "params_file '{}' is not a ROS parameter file: it must map node names"),
    ('/**:\n  stiffness: 1.0\n', "params_file '{}': /** has no ros__parameters map"),
])
def test_a_bad_file_is_an_error_naming_it(tmp_path, content, message):
    path = tmp_path / 'params.yaml'
    if content == 'dir':
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(ParamsFileError) as raised:
        sim_file_parameters(path)
    assert str(raised.value).startswith(message.format(path)), raised.value


def test_a_path_through_a_file_cannot_be_read(tmp_path):
    # Unreadable for any user, root included: a path that runs through a regular file.
    (tmp_path / 'file').write_text('')
    with pytest.raises(ParamsFileError, match='cannot be read: Not a directory'):
        sim_file_parameters(tmp_path / 'file' / 'params.yaml')


def test_sim_launch_reads_the_file_before_it_starts_the_sim():
    # The launch package is not importable everywhere: read the launch file's nodes().
    tree = ast.parse((ROOT / 'launch' / 'sim.launch.py').read_text())
    (nodes,) = [f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == 'nodes']
    calls = [n for n in ast.walk(nodes) if isinstance(n, ast.Call)]
    names = [c.func.id for c in calls if isinstance(c.func, ast.Name)]
    assert names.index('file_parameters') < names.index('Node')
    (reader,) = [f for f in tree.body
                 if isinstance(f, ast.FunctionDef) and f.name == 'file_parameters']
    assert 'sim_file_parameters' in ast.unparse(reader)
