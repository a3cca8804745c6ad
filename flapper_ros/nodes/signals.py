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


"""How the nodes stop: once a node is stopping, further SIGINT and SIGTERM are ignored."""

from __future__ import annotations

from contextlib import contextmanager
import signal
import sys
from typing import Any, Callable, Iterator

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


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


def spin_until_stopped(node: Node) -> None:
    """
    Spin ``node`` on a single-threaded executor until SIGINT, SIGTERM or rclpy's shutdown.

    Each is a clean stop; so is an error raised once rclpy is shut down (a publish that raced
    with the signal handler's shutdown fails).  Any other error is raised.
    """
    with executor_for(node) as executor, stopped_cleanly():
        executor.spin()


@contextmanager
def stopped_cleanly(context: Context | None = None) -> Iterator[None]:
    """
    End the block quietly at SIGINT, SIGTERM or rclpy's shutdown; raise any other error.

    rclpy's signal handler shuts the context down at any moment, so an error raised once it
    is down is a stop too: a publish that raced with it, or ``spin_once`` called just after
    ``rclpy.ok()`` said yes, whose timer cannot be made on the dead context (``RCLError``).

    :param context: the nodes' context; default rclpy's.
    """
    try:
        yield
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok(context=context):
            raise


def shut_down(node: Node | None) -> None:
    """Destroy ``node`` (if made) and shut rclpy down, ignoring stop signals until exit."""
    ignore_stop_signals()
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    # rclpy's shutdown puts back the handlers it found; keep ignoring until exit.
    ignore_stop_signals()
