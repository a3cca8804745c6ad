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
The sim's ROS parameter file (``--params-file``, the launch files' ``params_file``), read up front.

``launch_ros`` given a path that does not exist only warns and starts the node on its
defaults: a run the user did not ask for.  :func:`sim_file_parameters` reads the file
before anything starts and raises :class:`ParamsFileError`, naming the file and what is
wrong with it (missing, unreadable, not YAML, not a parameter file), so the launch stops.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flapper_ros.core.errors import ConfigurationError
import yaml

# The keys of a parameter file that apply to the node /flapper_sim, in the order rcl
# applies them (a later one overrides an earlier).
SIM_KEYS = ('/**', 'flapper_sim', '/flapper_sim')


class ParamsFileError(ConfigurationError):
    """A parameter file cannot be used; the message names it and says why."""


def sim_file_parameters(path: str | Path) -> dict[str, Any]:
    """
    Return the parameters a ROS parameter file gives the node ``flapper_sim``.

    :raises ParamsFileError: if the file does not exist, cannot be read, is not YAML, or is
        not a map of node names to ``ros__parameters``.
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except FileNotFoundError:
        raise ParamsFileError(f'params_file {str(path)!r} does not exist') from None
    except IsADirectoryError:
        raise ParamsFileError(f'params_file {str(path)!r} is a directory, not a file') from None
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else err
        raise ParamsFileError(f'params_file {str(path)!r} cannot be read: {reason}') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ParamsFileError(f'params_file {str(path)!r} is not valid YAML: '
                              f'{str(err).splitlines()[0]}') from None
    document = {} if document is None else document
    if not isinstance(document, dict):
        raise ParamsFileError(f'params_file {str(path)!r} is not a ROS parameter file: it '
                              'must map node names to ros__parameters')
    values: dict[str, Any] = {}
    for key in SIM_KEYS:
        node = document.get(key)
        parameters = node.get('ros__parameters') if isinstance(node, dict) else None
        if node is not None and not isinstance(parameters, dict):
            raise ParamsFileError(f'params_file {str(path)!r}: {key} has no ros__parameters '
                                  'map')
        values.update(parameters or {})
    return values
