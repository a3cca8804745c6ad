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
Compile the numerical kernels to machine code with numba, when it is installed.

The kernels are plain Python on floats; ``numba.njit`` makes them some 50 times faster,
which is what lets a node step in microseconds and a sweep run in seconds.  Without numba
(``FLAPPER_NO_JIT=1``, or not installed) the same functions run as Python, with equal results
up to rounding.
"""

from __future__ import annotations

import os
from typing import Any, Callable, cast, TypeVar

F = TypeVar('F', bound=Callable[..., Any])

_njit: Callable[..., Any] | None
try:
    if os.environ.get('FLAPPER_NO_JIT'):
        raise ImportError('FLAPPER_NO_JIT is set')
    from numba import njit as _njit
except ImportError:
    _njit = None

ENABLED = _njit is not None


def kernel(function: F) -> F:
    """Compile ``function`` with ``numba.njit`` (cached on disk), or return it unchanged."""
    if _njit is None:
        return function
    # A numba dispatcher is called as the function it compiles, with the same signature.
    return cast(F, _njit(cache=True, nogil=True)(function))


def compiled(function: Callable[..., Any]) -> bool:
    """Whether calling a :func:`kernel` now runs machine code already in this process."""
    return _njit is None or bool(getattr(function, 'signatures', ()))
