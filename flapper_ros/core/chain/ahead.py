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
A soft chain's snaps worked out ahead of the stepping, in a thread of their own.

A snap (:func:`~flapper_ros.core.chain.integration.snap`) is hundreds of trial Radau steps,
most of them failing; at ``K_g = 0.1``, N = 10 it costs about 0.2 s of CPU, twice a period,
which a stepper paced at 100 Hz cannot take within a tick.  The stepping is deterministic,
so a copy of the stepper stepped with the same ``dt`` meets the same snap from bit-for-bit
the same state: :class:`Forecast` steps such a copy, in a thread, up to a period ahead,
and the snaps it resolves go into the :class:`SnapBook` the stepper and its copies share.  The
stepper, meeting the snap, takes it from the book: the same numbers, found earlier.  The
kernels release the GIL (:mod:`flapper_ros.core.jit`), so the thread runs on another core.
"""

from __future__ import annotations

import copy
import math
import os
import threading
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

# FLAPPER_CHAIN_BASELINE=1: no snaps booked or worked out ahead, and no Radau step taken
# from what the same state tried before (integration._radau): the path before either
# existed, which bench/bench_sim_chain.py measures against in the same run.
BASELINE = bool(os.environ.get('FLAPPER_CHAIN_BASELINE'))
T = TypeVar('T')
# What determines a snap of a stepper with the book's chain and configuration: the phase
# and span of the piece that failed, the stroke, and the angles and rates it started from.
SnapKey = tuple[float, float, float, bytes, bytes]
BOOK_SIZE = 8  # snaps kept: a period has two, and a reset starts on the first again
IDLE_END = 10.0  # s a forecast waits for a stepper that does not move, then ends


def snap_key(start: float, h: float, sigma: float, x: np.ndarray, w: np.ndarray) -> SnapKey:
    """Return the key of a snap met by the piece ``(start, h)`` from ``(x, w)``."""
    return start, h, sigma, x.tobytes(), w.tobytes()


class SnapBook(Generic[T]):
    """
    Snaps resolved for one chain and configuration, by :func:`snap_key`, shared by copies.

    A deep copy of a stepper (a node's scratch copy, a :class:`Forecast`'s) shares its
    book: what one resolves the others find.  Thread-safe.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._snaps: dict[SnapKey, T] = {}
        self._pieces: frozenset[tuple[float, float]] = frozenset()

    def __deepcopy__(self, memo: dict[int, Any]) -> SnapBook[T]:
        return self

    def find(self, start: float, h: float, sigma: float, x: np.ndarray, w: np.ndarray
             ) -> T | None:
        """Return the snap booked for this piece and state, or None (cheap when none is)."""
        if BASELINE or (start, h) not in self._pieces:
            return None
        with self._lock:
            return self._snaps.get(snap_key(start, h, sigma, x, w))

    def add(self, key: SnapKey, snap: T) -> None:
        with self._lock:
            self._snaps[key] = snap
            while len(self._snaps) > BOOK_SIZE:
                del self._snaps[next(iter(self._snaps))]
            self._pieces = frozenset(k[:2] for k in self._snaps)


class Stepping(Protocol):
    """What :class:`Forecast` needs of a stepper (a ChainStepper)."""

    steps: int
    snaps: int

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds."""


class Forecast:
    """
    Step a copy of a stepper in a thread of its own, with ``dt``, up to a period ahead of it.

    The copy goes from snap to snap, booking each: the stepper finds the next one done
    as long as the copy keeps its lead, which a snap met half a period after the last one
    (as a soft chain's strokes give) leaves it, however the snaps' costs fall.  It stays
    within ``period`` steps of the stepper's (:meth:`follow`), and ends after ``period``
    steps without a snap (:attr:`barren`), at a failure (barren too: the stepper will meet
    it), when cancelled, or when the stepper has not moved for :data:`IDLE_END` s (a
    paused node; it is then made anew).  The stepper waits for the copy where it would
    overtake it (:meth:`wait`): the snap is then still worked out in the thread, never in
    both.

    :param stepper: the stepper, copied (with :func:`copy.deepcopy`, which shares its book).
    :param period: the steps of one period of the drive.
    """

    def __init__(self, stepper: Stepping, dt: float, period: int) -> None:
        self._copy = copy.deepcopy(stepper)
        self.dt = dt
        self._period = period
        self._done = threading.Condition()
        self.taken = self._copy.steps  # the steps the copy has taken
        self._followed = self.taken  # the steps the stepper has taken
        self.due: int | None = None  # the step of the last snap the copy met
        self.done = False
        self.barren = False
        self._cancelled = False
        self._thread = threading.Thread(target=self._run, name='flapper chain snaps ahead',
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        stepper = self._copy
        snaps, last = stepper.snaps, stepper.steps + self._period
        idle = False
        try:
            while stepper.steps < last:
                with self._done:
                    idle = not self._done.wait_for(self._may_step, IDLE_END)
                    if idle or self._cancelled:
                        break
                stepper.step(self.dt)
                with self._done:
                    self.taken = stepper.steps
                    if stepper.snaps != snaps:
                        snaps, self.due = stepper.snaps, stepper.steps
                        last = stepper.steps + self._period
                    self._done.notify_all()
        except Exception:  # noqa: B902 (any failure: the stepper meets it itself)
            pass
        with self._done:
            self.barren = not idle and not self._cancelled
            self.done = True
            self._done.notify_all()

    def _may_step(self) -> bool:
        return self._cancelled or self.taken < self._followed + self._period

    def follow(self, steps: int) -> None:
        """Say that the stepper has taken ``steps`` steps: the copy may go a period beyond."""
        with self._done:
            self._followed = steps
            self._done.notify_all()

    def cancel(self) -> None:
        """Stop after the step being taken; nothing more is booked."""
        with self._done:
            self._cancelled = True
            self._done.notify_all()

    def stop(self) -> None:
        """Cancel, and wait for the thread to end: it finishes the step it is taking."""
        self.cancel()
        self._thread.join()

    def wait(self, step: int | None = None, timeout: float | None = None) -> bool:
        """
        Wait until the copy has taken step number ``step`` (None: until the forecast ends).

        :return: whether the wait ended before ``timeout`` [s].
        """
        def over() -> bool:
            return self.done or (step is not None and self.taken >= step)
        with self._done:
            return self._done.wait_for(over, timeout)

    def booked_beyond(self, step: int, timeout: float | None = None) -> bool:
        """
        Wait until the copy has met a snap after step number ``step``, or has ended.

        :return: whether it met one within ``timeout`` [s].
        """
        def over() -> bool:
            return self.done or (self.due is not None and self.due > step)
        with self._done:
            self._done.wait_for(over, timeout)
            return self.due is not None and self.due > step


def period_steps(omega: float, dt: float) -> int:
    """Return the steps of ``dt`` in one period of the drive, plus one."""
    return math.ceil(2.0 * math.pi / (omega * dt)) + 1
