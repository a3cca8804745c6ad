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
How the nodes stop: a stop signal asks the main loop to end, which then tears down in order.

rclpy's own signal handlers are not installed (:func:`init_rclpy`).  Theirs shut the context
down from a thread of their own the moment SIGINT arrives, while the node is live: while its
pacing thread publishes, while the executor's guard conditions are being destroyed, while
the node is still being made.  Each such race ended a stopped process as a traceback (exit
1) or a crash (exit -11) on a loaded machine.  Here SIGINT and SIGTERM only record the
request (:func:`stop_requested`); the main thread's loop sees it within :data:`POLL` and
stops the node's threads, destroys the node, then shuts the context down.  Once stopping,
further stop signals are ignored.
"""

from __future__ import annotations

from contextlib import contextmanager
import signal
import sys
import time
from types import FrameType
from typing import Any, Callable, Iterator

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
# How often a main loop looks up from the executor for a stop signal [s]: the executor's
# wait is in C, where Python's handler cannot run until it returns.
POLL = 0.1
# The stop signals received, in order, each with when it came (system clock, ns): set by
# the handler that init_rclpy installs.
_received: list[tuple[int, int]] = []
# The contexts init_rclpy initialised; shut_down destroys them.
_contexts: list[Context] = []


def init_rclpy(args: list[str] | None) -> None:
    """
    Initialise rclpy without its signal handlers; a stop signal is recorded from now on.

    :param args: the command line, ``--ros-args`` and all (as ``rclpy.init`` takes it).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    _contexts.append(rclpy.get_default_context())
    for number in STOP_SIGNALS:
        signal.signal(number, _record)


def _record(number: int, frame: FrameType | None) -> None:
    _received.append((number, time.time_ns()))


def stop_requested() -> bool:
    """Whether SIGINT or SIGTERM arrived since :func:`init_rclpy`."""
    return bool(_received)


def first_stop_signal() -> int | None:
    """Return the first of SIGINT and SIGTERM to arrive since :func:`init_rclpy`, if any."""
    return _received[0][0] if _received else None


def first_stop_time() -> int | None:
    """Return when the first stop signal arrived (system clock, ns), if one did."""
    return _received[0][1] if _received else None


def ignore_stop_signals() -> None:
    """
    Ignore SIGINT and SIGTERM from here until the process exits.

    A stopping node gets more of them: a second Ctrl-C, or ``ros2 launch`` forwarding SIGINT
    to a process that the terminal's signal to the whole process group reached already.  They
    must neither raise ``KeyboardInterrupt`` inside ``destroy_node`` nor end the process while
    Python finalizes: it then puts back the default handler wherever it had installed its
    own, and a signal kills the process (exit code -2, "process has died" under launch).  An
    ignored signal stays ignored through finalization.
    """
    # A signal that arrives while its handler is being set to SIG_IGN is reported by Python
    # as an unraisable "Signal N ignored due to race condition", with a traceback: it was
    # ignored, as asked, so that report is dropped (every other unraisable still shows).
    if sys.unraisablehook is not _drop_ignored_signal:
        global _next_hook
        _next_hook = sys.unraisablehook
        sys.unraisablehook = _drop_ignored_signal
    for number in STOP_SIGNALS:
        signal.signal(number, signal.SIG_IGN)


def _drop_ignored_signal(unraisable: Any) -> None:
    error = unraisable.exc_value
    if isinstance(error, OSError) and 'ignored due to race condition' in str(error):
        return
    _next_hook(unraisable)


_next_hook: Callable[[Any], None] = sys.unraisablehook


@contextmanager
def executor_for(node: Node) -> Iterator[SingleThreadedExecutor]:
    """Yield a single-threaded executor spinning ``node``; shut it down on the way out."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        yield executor
    finally:
        # An executor that has spun is in a reference cycle (its callback generator), so the
        # cyclic collector frees it, in any order with its SIGINT guard condition: if that
        # went first, Executor.__del__ destroys it again and prints an InvalidHandle
        # traceback as the process exits.  Once shut down, __del__ has nothing to destroy.
        executor.shutdown()


def spin_until_stopped(node: Node, done: Callable[[], bool] = lambda: False) -> None:
    """
    Spin ``node`` on a single-threaded executor until a stop signal or rclpy's shutdown.

    :param done: also stop once this returns true (asked after every round).
    """
    with executor_for(node) as executor:
        try:
            while not (stop_requested() or done()) and rclpy.ok(context=node.context):
                executor.spin_once(timeout_sec=POLL)
        except ExternalShutdownException:
            pass  # rclpy shut down, by a callback or whoever made the context


def shut_down(node: Node | None) -> None:
    """
    Destroy ``node`` (if made), shut rclpy down and destroy its context.

    Stop signals are ignored from here until the process exits.  Destroying the context
    deletes its DDS participant (once nothing else holds it), which tells the other
    participants that it has gone; otherwise that waits for the collector to free it.
    """
    ignore_stop_signals()
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    for context in _contexts:
        context.destroy()
    # rclpy's shutdown puts back the handlers it found; keep ignoring until exit.
    ignore_stop_signals()


def rclpy_released() -> bool:
    """Whether :func:`init_rclpy` initialised a context and every one it did is destroyed."""
    return bool(_contexts) and not any(map(_usable, _contexts))


def _usable(context: Context) -> bool:
    handle = context.handle
    if handle is None:
        return False
    try:
        with handle:
            return True
    except InvalidHandle:
        return False
