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
Start-up of a short command: interpreted kernels when compiling them would cost more.

The kernels (:mod:`flapper_ros.core.jit`) run as numba machine code or, with
``FLAPPER_NO_JIT`` set, as the same Python, to the same bits.  Importing numba and loading
the compiled kernels from its cache takes about 0.5 s of CPU time before the first result;
the interpreted core computes a one-link point in 10-30 ms.  So a command that computes a
handful of one-link points starts faster without numba, and one that computes many, or a
chain (whose kernels are tens of times dearer interpreted), with it.  The choice has to be
made before the first kernel module is imported, hence from the command line's words,
before argparse (:func:`few_points`); a wrong guess costs time, never accuracy.
"""

from __future__ import annotations

import contextlib
import math
import os
from typing import Iterator, Sequence

# One-link points below which the interpreted kernels win (each ~20 ms against ~0.5 s of
# numba's start-up), and the amplitude beyond which a point takes too many steps for them
# (the steps per period grow like 8 |b|).
INTERPRETED_POINTS = 8
INTERPRETED_MAX_B = 16.0
NO_JIT = 'FLAPPER_NO_JIT'


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def few_points(argv: Sequence[str]) -> bool:
    """
    Whether ``flapper thrust ARGV`` computes few enough one-link points to skip numba.

    Conservative: any option that could make a chain (``--links``, ``--stiffness-profile``,
    or an abbreviation of them), more than :data:`INTERPRETED_POINTS` numbers on the line
    (each point takes at least one), or a ``-b`` beyond :data:`INTERPRETED_MAX_B` says no.
    """
    numbers = [_number(a) for a in argv]
    if sum(n is not None and math.isfinite(n) for n in numbers) > INTERPRETED_POINTS:
        return False
    for k, word in enumerate(argv):
        if word.startswith('--') and ('--links'.startswith(word.split('=')[0])
                                      or word.startswith('--stiffness-')):
            return False
        if word == '-b' and k + 1 < len(argv):
            b = numbers[k + 1]
            if b is not None and not abs(b) <= INTERPRETED_MAX_B:
                return False
    return True


@contextlib.contextmanager
def interpreted_kernels(wanted: bool) -> Iterator[None]:
    """
    Import the core inside this block with interpreted kernels if ``wanted``.

    ``FLAPPER_NO_JIT`` is read once, when :mod:`flapper_ros.core.jit` is first imported; it
    is set for the block and restored after, so that no child process inherits it.  Where
    the core is already imported (a test calling ``main``) this changes nothing.
    """
    previous = os.environ.get(NO_JIT)
    if wanted and previous is None:
        os.environ[NO_JIT] = '1'
    try:
        yield
    finally:
        if wanted and previous is None:
            os.environ.pop(NO_JIT, None)
