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
ROS domain ids private to this machine's processes, claimed with lock files.

The test suite, ``flapper demo`` and the benchmarks all start nodes; each run claims its own
domain id here so that parallel runs on one machine never hear each other.
"""

from __future__ import annotations

import fcntl
from pathlib import Path
import random
import tempfile
from typing import IO

from flapper_ros.core.errors import FlapperError

LOCK_DIR = Path(tempfile.gettempdir()) / 'flapper_ros_domains'


class NoFreeDomain(FlapperError, RuntimeError):
    """Every domain id this machine's runs may use is taken."""


def claim_domain() -> tuple[int, IO[str]]:
    """
    Return a ROS domain id no other process on this machine holds, and the lock holding it.

    The id stays claimed until the returned file is closed (or the process ends).  Ids
    1..100 keep Fast DDS's ports below Linux's ephemeral range.

    :raises NoFreeDomain: (a ``RuntimeError``) if all 100 are taken.
    """
    LOCK_DIR.mkdir(exist_ok=True)
    for domain in random.sample(range(1, 101), 100):
        handle = open(LOCK_DIR / f'{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        return domain, handle
    raise NoFreeDomain('no free ROS domain id (1..100) on this machine')
