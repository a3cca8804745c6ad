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
the interpreted core computes a one-link point in 35 ms at ``rtol 1e-4``, 170 ms at
``1e-6``.  So a command that computes a
handful of one-link points starts faster without numba, and one that computes many, or a
chain (whose kernels are tens of times dearer interpreted), with it.  The choice has to be
made before the first kernel module is imported, hence from the command line's words,
before argparse (:func:`few_points`); a wrong guess costs time, never accuracy.  At the
default ``rtol`` (1e-6) up to three points at ``b = 1`` run interpreted, at 1e-4 up to 17.
"""

from __future__ import annotations

import contextlib
import math
import os
from typing import Iterator, Sequence

# What numba costs before the first result (importing it, loading the kernels from its cache:
# 0.6-0.7 s of CPU time on this machine), and what an interpreted one-link point costs at
# rtol 1e-4 (35 ms over K_g in [0.05, 20] at b = 1; the steps grow like rtol^(-1/3) and,
# beyond a few rod lengths of travel, like |b|).
NUMBA_START = 0.6
INTERPRETED_POINT = 0.035
DEFAULT_RTOL = 1e-6  # options.RTOL, not imported: that module imports the kernels
NO_JIT = 'FLAPPER_NO_JIT'


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _option(word: str, name: str) -> bool:
    """Whether ``word`` is ``name`` or an abbreviation argparse would take for it."""
    word = word.split('=')[0]
    return len(word) > 3 and name.startswith(word)


def few_points(argv: Sequence[str]) -> bool:
    """
    Whether ``flapper thrust ARGV`` costs less interpreted than numba takes to start.

    Estimated from the words alone: the points are the numbers after ``-K`` or
    ``--stiffness`` (one without either), each costing :data:`INTERPRETED_POINT` scaled by
    ``rtol`` and ``b``.  Any option that could make a chain (``--links``,
    ``--stiffness-profile``, or an abbreviation of either) means compiled kernels.
    """
    points, rtol, b = 0, DEFAULT_RTOL, 1.0
    counting = False
    for k, word in enumerate(argv):
        value = _number(word)
        if value is not None and counting:
            points += 1
            continue
        counting = False
        if _option(word, '--links') or word.startswith('--stiffness-'):
            return False
        following = _number(word.split('=', 1)[1]) if '=' in word else (
            _number(argv[k + 1]) if k + 1 < len(argv) else None)
        if word in ('-K', '--stiffness') or (_option(word, '--stiffness') and '=' not in word):
            counting = True
        elif word.startswith('-K') and len(word) > 2 and _number(word[2:]) is not None:
            points += 1  # -K1.3
        elif word == '-b' or _option(word, '--rtol'):
            if following is None or following == 0.0:
                return False  # argparse will say what is wrong; no guess needed
            if word == '-b':
                b = abs(following)
            else:
                rtol = abs(following)
    cost = max(points, 1) * INTERPRETED_POINT * (1e-4 / rtol) ** (1.0 / 3.0) * max(1.0, b / 2.0)
    return cost <= NUMBA_START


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
