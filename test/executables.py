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
Where the installed commands of the package are, as ``ros2 run`` and a shell would find them.

In a sourced colcon workspace (``colcon test``) they are in ``lib/flapper_ros`` of the
package's prefix in the ament index; after ``pip install`` they are beside the interpreter
(``.venv/bin``, also when the venv is not activated) or on ``PATH``.
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import sys

PACKAGE = 'flapper_ros'


def executable(name: str) -> str:
    """
    Return the path of the installed command ``name`` (``sim``, ``flapper``, ``colcon`` ...).

    :raises FileNotFoundError: naming the places searched.
    """
    searched = []
    if os.environ.get('AMENT_PREFIX_PATH'):
        from ament_index_python.packages import get_package_prefix, PackageNotFoundError
        try:
            found = Path(get_package_prefix(PACKAGE), 'lib', PACKAGE, name)
        except PackageNotFoundError:
            searched.append(f'no {PACKAGE} in the ament index')
        else:
            if os.access(found, os.X_OK):
                return str(found)
            searched.append(str(found))
    beside = Path(sys.executable).parent / name
    if os.access(beside, os.X_OK):
        return str(beside)
    searched.append(str(beside))
    on_path = shutil.which(name)
    if on_path:
        return on_path
    searched.append('PATH')
    raise FileNotFoundError(f'{name} is not installed; searched: {", ".join(searched)}')
