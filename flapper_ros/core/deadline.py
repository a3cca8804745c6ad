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
Time limits of long computations, checked between the solver's steps.

The solvers of the mean thrust (:func:`flapper_ros.core.thrust.mean_thrust`,
:func:`flapper_ros.core.chain.chain_mean_thrust`) loop over levels, orbit iterations and steps in
Python, around compiled kernels that each take at most milliseconds.  They call
:meth:`Deadline.check` in those loops, which raises :class:`TimeLimitError` once the time is
spent or the deadline was cancelled (a node shutting down calls off what it started in its
worker threads, which a signal cannot interrupt).

The time is the CPU time of the thread that checks (``time.thread_time``), counted from its
first check, as :func:`flapper_ros.studies.sweep.cpu_time_limit` counts a sweep's points:
the same computation then gets the same verdict on an idle machine and on one whose load
stretches its wall time tenfold (measured: a 10-link orbit of 3.0 s of CPU took 22 s of
wall time at a load average of 22).  The wall time it takes is that over the share of a core
the thread gets.  A check costs a clock read, about 0.3 us, against a step's tens.
"""

from __future__ import annotations

import math
import threading
import time

from flapper_ros.core.errors import ConfigurationError, TimeLimitError

__all__ = ['Deadline', 'deadline_of', 'TimeLimitError']


class Deadline:
    """
    A limit of ``seconds`` of CPU time (``None``: none) for one computation, and its cancel.

    :param seconds: the time allowed [s of CPU time], finite and > 0, or None for no limit.
    :raises ConfigurationError: if ``seconds`` is not finite and > 0.
    """

    def __init__(self, seconds: float | None = None) -> None:
        if seconds is not None and (isinstance(seconds, bool) or not isinstance(
                seconds, (int, float)) or not (math.isfinite(seconds) and seconds > 0.0)):
            raise ConfigurationError(f'a time limit must be finite and > 0 s, got {seconds!r}')
        self.seconds = None if seconds is None else float(seconds)
        self._start: float | None = None  # the checking thread's CPU time at its first check
        self._cancelled = threading.Event()

    @property
    def cancelled(self) -> bool:
        return self._cancelled.is_set()

    @property
    def spent(self) -> float:
        """Return the CPU time spent since the first check [s] (0 before it)."""
        return 0.0 if self._start is None else time.thread_time() - self._start

    def cancel(self) -> None:
        """Call the computation off: its next :meth:`check` raises (from any thread)."""
        self._cancelled.set()

    def check(self) -> None:
        """
        Raise :class:`TimeLimitError` if the time is spent or the deadline was cancelled.

        The first call starts the clock; call it from the thread doing the work.

        :raises TimeLimitError: saying which.
        """
        if self._cancelled.is_set():
            raise TimeLimitError('called off (the program is stopping)')
        if self.seconds is None:
            return
        now = time.thread_time()
        if self._start is None:
            self._start = now
        elif now - self._start >= self.seconds:
            raise TimeLimitError(f'no answer within {self.seconds:g} s of CPU time')


def deadline_of(time_limit: float | None, deadline: Deadline | None) -> Deadline | None:
    """
    Return the deadline a solver keeps: ``deadline`` if given, else one of ``time_limit`` s.

    :raises ConfigurationError: if both are given, or ``time_limit`` is not finite and > 0.
    """
    if deadline is not None:
        if time_limit is not None:
            raise ConfigurationError('give time_limit or deadline, not both')
        return deadline
    limit = None if time_limit is None else Deadline(time_limit)
    if limit is not None:
        limit.check()  # the clock starts here, in the thread that computes
    return limit
