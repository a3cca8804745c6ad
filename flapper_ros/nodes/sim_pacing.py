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
The sim's pacing: how many steps are due (:class:`Pacer`), and the thread that takes them.

:class:`PacingThread` is a one-shot alarm in a thread of its own that sleeps to the wall
instant at which the next message falls due; the node (:mod:`flapper_ros.nodes.sim_node`)
re-arms it at the end of each tick.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time
from typing import Callable, Iterator

from flapper_ros.nodes.sim_messages import NS_PER_S

# How long the pacing thread waits for a callback of another thread to take the lock [s].
YIELD = 0.0005


class Pacer:
    """
    Fixed-step pacing: how many whole steps are due so simulated time keeps up with the wall.

    The steps due at wall time ``wall`` bring simulated time to ``real_time_factor`` times
    the wall time since :meth:`restart`.  A backlog beyond ``max_lag`` wall seconds is given
    up (counted in :attr:`slipped`, simulated seconds) rather than caught up.
    """

    def __init__(self, max_lag: float) -> None:
        self.max_lag = max_lag
        self.slipped = 0.0
        self.restart(0.0, 1.0, 1.0)

    def restart(self, wall: float | None, time_step: float, real_time_factor: float) -> None:
        """
        Start pacing from wall time ``wall``, or (``None``) from the next call of :meth:`due`.

        A node starts its pacer with ``None``: the wall clock counts from the first timer
        tick, not from a construction that may precede spinning by seconds (loading the
        compiled core), which would otherwise be given up as lost simulated time.
        """
        self._wall0 = wall
        self._done = 0
        self._dt = time_step
        self._rtf = real_time_factor

    def _target(self, wall: float) -> int:
        if self._wall0 is None:
            return 0
        return math.floor((wall - self._wall0) * self._rtf / self._dt + 1e-9)

    def due(self, wall: float) -> int:
        """Return the number of steps due now; ``sys.maxsize`` when running flat out."""
        if self._rtf == 0.0:
            return sys.maxsize
        if self._wall0 is None:
            self._wall0 = wall
        behind = self._target(wall) - self._done
        bound = max(1, math.ceil(self.max_lag * self._rtf / self._dt))
        if behind > bound:
            self._done += behind - bound
            self.slipped += (behind - bound) * self._dt
            behind = bound
        return behind

    def took(self, steps: int) -> None:
        self._done += steps

    def wall_after(self, steps: int) -> float:
        """Return the wall time at which ``steps`` more steps than taken fall due [s]."""
        assert self._wall0 is not None and self._rtf > 0.0
        return self._wall0 + (self._done + steps) * self._dt / self._rtf

    def lag(self, wall: float) -> float:
        """Return how far simulated time is behind its target [simulated s]."""
        if self._rtf == 0.0:
            return 0.0
        return max(0, self._target(wall) - self._done) * self._dt


class PacingThread:
    """
    A one-shot alarm in a thread of its own: calls ``tick`` at the wall instant it is armed to.

    The node's lock is held while ``tick`` runs and released while waiting, so the
    executor's callbacks (parameters, services, diagnostics) take it between ticks; arming
    and cancelling happen under it too.  ``tick`` re-arms (or not) before it returns.  The
    wait is :meth:`threading.Condition.wait` to the deadline (a futex wait on
    ``CLOCK_MONOTONIC``), cut short when the alarm is re-armed or cancelled.

    :param tick: what to call when due.
    :param lock: the node's lock (re-entrant).
    :param crashed: called with an exception that ``tick`` raised, once; the thread ends.
    """

    def __init__(self, tick: Callable[[], None], lock: threading.RLock,
                 crashed: Callable[[BaseException], None]) -> None:
        self._tick, self._crashed = tick, crashed
        self._alarm = threading.Condition(lock)
        self._due: float | None = None
        self._stopped = False
        # Callbacks of other threads waiting for the lock: they go before the next tick.
        self._waiting = 0
        self._count = threading.Lock()
        self.delay_ns = 0  # the delay of the last arming
        self._thread = threading.Thread(target=self._run, name='flapper_sim pacing',
                                        daemon=True)
        # Whether the thread runs at real-time priority, and whether the OS may allow it.
        self._realtime = False
        self._may_realtime = hasattr(os, 'sched_setscheduler')

    def prioritise(self, wanted: bool) -> bool | None:
        """
        Run the pacing thread at real-time priority (``SCHED_FIFO``, its lowest) or not.

        Called from the pacing thread (elsewhere it does nothing).  Where the OS refuses
        (no ``CAP_SYS_NICE`` and ``ulimit -r`` 0) the thread stays at normal priority; that
        refusal returns False, once.  Otherwise return None.
        """
        if (wanted == self._realtime or not self._may_realtime
                or threading.current_thread() is not self._thread):
            return None
        try:
            if wanted:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(
                    os.sched_get_priority_min(os.SCHED_FIFO)))
            else:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            self._may_realtime = False
            return False
        self._realtime = wanted
        return None

    def start(self) -> None:
        if self._thread.ident is None and not self._stopped:
            self._thread.start()

    def arm(self, delay_ns: int) -> None:
        """Call ``tick`` once ``delay_ns`` from now (replacing any earlier arming)."""
        with self._alarm:
            self.delay_ns = delay_ns
            self._due = time.monotonic() + delay_ns / NS_PER_S
            self._alarm.notify()

    def cancel(self) -> None:
        with self._alarm:
            self._due = None
            self._alarm.notify()

    @contextlib.contextmanager
    def exclusive(self) -> Iterator[None]:
        """Hold the node's lock, taken before the pacing thread's next tick."""
        if threading.current_thread() is self._thread:
            with self._alarm:
                yield
            return
        with self._count:
            self._waiting += 1
        try:
            self._alarm.acquire()
        finally:
            with self._count:
                self._waiting -= 1
        try:
            yield
        finally:
            self._alarm.release()

    def stop(self) -> None:
        """End the thread; it finishes a tick in progress first."""
        with self._alarm:
            self._stopped = True
            self._due = None
            self._alarm.notify()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()

    def _run(self) -> None:
        alarm = self._alarm
        with alarm:
            while not self._stopped:
                due = self._due
                wait = None if due is None else due - time.monotonic()
                if wait is None or wait > 0.0:
                    alarm.wait(wait)  # re-checked: re-armed, cancelled or stopped meanwhile
                    continue
                if self._waiting:
                    alarm.wait(YIELD)  # the lock to a callback first
                    continue
                self._due = None
                try:
                    self._tick()
                except BaseException as err:  # noqa: B902 (handed to the executor's thread)
                    self._stopped = True
                    self._crashed(err)
