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
Long computations of a node, in worker threads, each within a time limit.

A callback that must answer (a service, an on-set parameter callback, which rclpy calls
synchronously) cannot take seconds in the executor's thread: everything else the node serves
would wait, and a signal could not stop it.  :class:`Background` runs such work in a daemon
thread of its own with a :class:`~flapper_ros.core.deadline.Deadline` that the work checks
between its steps (the core's solvers do), and

- :meth:`Background.run` awaits it in a coroutine callback: the executor serves the node's
  other callbacks meanwhile (a coroutine holds only its own callback group), and the thread
  triggers a guard condition when it is done, which wakes the executor to resume the
  coroutine;
- :meth:`Background.wait` waits for it in the main thread before the node spins (while it is
  built), so that SIGINT and SIGTERM still stop the process at once;
- :meth:`Background.stop` calls off all that is under way, for a node being destroyed.

The work is Python around compiled kernels that release the GIL (``nogil``), so the threads
share the GIL with the executor and the node's pacing thread at the interpreter's switch
interval (5 ms), and never hold it through a kernel.
"""

from __future__ import annotations

import threading
from typing import Callable, TypeVar

from flapper_ros.core.deadline import Deadline
from flapper_ros.nodes.signals import stop_requested
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.guard_condition import GuardCondition
from rclpy.task import Future

T = TypeVar('T')
# How long a stopping node waits for its workers to notice they were called off [s]: each
# checks its deadline at every step, milliseconds of CPU apart, but a loaded machine may give
# a thread little of it (measured: more than 2 s at a load average of 20).  A worker still
# running is a daemon thread, which ends with the process.
STOP_TIMEOUT = 0.5
# How often the main thread looks up from a wait (for a signal, or rclpy shut down) [s].
POLL = 0.05


class Background:
    """
    The worker threads of one node, each running one computation within its deadline.

    :param wake: a guard condition of the node, triggered when a computation ends (its
        callback may do nothing: the trigger wakes the executor to resume the coroutine).
    """

    def __init__(self, wake: GuardCondition | None = None) -> None:
        self._wake = wake
        self._lock = threading.Lock()
        self._running: dict[threading.Thread, Deadline] = {}
        self._stopped = False

    def start(self, work: Callable[[Deadline], T], seconds: float | None,
              done: Callable[[], None] | None = None) -> Future:
        """
        Start ``work(deadline)`` in a worker thread; return the future of its result.

        :param seconds: the time limit of its :class:`Deadline` (None: none, still
            cancellable).
        :param done: called in the worker when it ends (after the future is set).
        """
        deadline = Deadline(seconds)
        future = Future()

        def run() -> None:
            try:
                future.set_result(work(deadline))
            except BaseException as err:  # noqa: B902 (handed to whoever awaits the future)
                future.set_exception(err)
                if deadline.cancelled:
                    future.exception()  # taken: the node is stopping, nobody awaits it now
            finally:
                with self._lock:
                    self._running.pop(threading.current_thread(), None)
                if done is not None:
                    done()

        thread = threading.Thread(target=run, name='flapper background', daemon=True)
        with self._lock:
            if self._stopped:
                deadline.cancel()
            self._running[thread] = deadline
        thread.start()
        return future

    async def run(self, work: Callable[[Deadline], T], seconds: float | None) -> T:
        """
        Run ``work(deadline)`` in a worker thread and await its result (in a coroutine).

        :raises: what ``work`` raised, ``TimeLimitError`` among them.
        """
        future = self.start(work, seconds, self._trigger)
        await future
        return future.result()

    def wait(self, work: Callable[[Deadline], T], seconds: float | None,
             context: Context) -> T:
        """
        Run ``work(deadline)`` in a worker thread and wait for it in this one.

        A stop signal meanwhile (:func:`~flapper_ros.nodes.signals.stop_requested`) calls
        the work off and raises ``KeyboardInterrupt``; rclpy shutting ``context`` down calls
        it off and raises :class:`ExternalShutdownException`.
        """
        finished = threading.Event()
        future = self.start(work, seconds, finished.set)
        try:
            while not finished.wait(POLL):
                if stop_requested():
                    raise KeyboardInterrupt
                if not context.ok():
                    raise ExternalShutdownException()
        except BaseException:
            self.stop()
            raise
        return future.result()

    def stop(self, timeout: float = STOP_TIMEOUT) -> bool:
        """
        Call off every computation under way and wait up to ``timeout`` s for them to end.

        Later ones are called off at their start.  :return: whether all ended in time.
        """
        with self._lock:
            self._stopped = True
            running = list(self._running.items())
        for _, deadline in running:
            deadline.cancel()
        ended = True
        for thread, _ in running:
            thread.join(timeout)
            ended = ended and not thread.is_alive()
        return ended

    def _trigger(self) -> None:
        if self._wake is not None:
            try:
                self._wake.trigger()
            except Exception:  # noqa: B902 (the node is gone; nobody awaits the result)
                pass
