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
How every ``flapper`` command ends: its exit status, its last line, and its signals.

Exit status: 0 on success, 1 when the work failed (a solver, a bag, a file), 2 for a usage
error (an option or value out of its domain; argparse's own errors are 2 as well), and
``128 + N`` when signal N (SIGINT, SIGTERM) stopped it, as a shell reports it.  Errors are
one line on stderr, ``PROG: error: REASON``, never a traceback.

SIGINT and SIGTERM both interrupt the command, as a ``KeyboardInterrupt``, so that the
``finally`` blocks on the way out stop child processes and remove temporary files.  A
further signal while that interrupt is on its way out is ignored, so the cleanup cannot be
cut short half way.  An interrupt can also be lost: raised inside a finalizer (``__del__``,
a weakref callback), it is dropped (Python's report of it too), and the command would run
on; so until the
interrupt reaches :func:`run_command` it is raised again every half second (SIGALRM), and at
the latest a command that then returns normally still reports the signal.  Raised where
compiled code had called back into Python (numba's kernels do, to unpickle constants), the
interrupt comes out as ``SystemError: CPUDispatcher(...) returned a result with an exception
set``, the interrupt its cause: that is the interrupt too (exit 130, no traceback).

:func:`literal_double_dash` makes every parser of the process take ``--option=--`` as the
value ``--``, as argparse does from gh-109475 on; the entry points install it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from types import FrameType
from typing import Any, Callable

from flapper_ros.core.errors import FlapperError

SUCCESS, FAILURE, USAGE = 0, 1, 2
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def literal_double_dash() -> None:
    """
    Make argparse give ``--option=--`` (``-o--``) the value ``--``, once per process.

    Python 3.11.7's argparse strips that ``--`` as if it ended the options and hands the
    option an empty list, whatever its type: ``--rate=--`` made ``rate`` ``[]``, and the
    command traced back on it (``TypeError``).  Taken as the value it is, it gets the
    option's own one-line usage error (``invalid float value: '--'``), exit 2.  An option of
    one value can only get ``['--']`` from ``=--``; one of an optional value (``--clock``)
    gets it from ``--clock --`` too, which is then refused as well; ``*`` options keep
    taking a ``--`` after them as the end of the options.
    """
    original = argparse.ArgumentParser._get_values
    if getattr(original, 'literal_double_dash', False):
        return

    def get_values(parser: argparse.ArgumentParser, action: argparse.Action,
                   arg_strings: list[str]) -> Any:
        if (action.option_strings and arg_strings == ['--']
                and action.nargs not in (argparse.ZERO_OR_MORE, argparse.PARSER,
                                         argparse.REMAINDER)):
            value = parser._get_value(action, '--')
            parser._check_value(action, value)
            return value if action.nargs in (None, argparse.OPTIONAL) else [value]
        return original(parser, action, arg_strings)

    setattr(get_values, 'literal_double_dash', True)
    setattr(argparse.ArgumentParser, '_get_values', get_values)


def status_of(err: BaseException) -> int:
    """Return the exit status for an error that ended a command."""
    # A ConfigurationError (a ValueError too) means a value given was out of its domain.
    return USAGE if isinstance(err, ValueError) else FAILURE


def fail(prog: str, err: BaseException) -> int:
    """Print ``err`` as the command's one-line error; return its exit status."""
    reason = str(err) if not isinstance(err, OSError) or not err.filename else \
        f'{err.filename}: {err.strerror}'
    sys.stderr.write(f'{prog}: error: {reason}\n')
    return status_of(err)


# How often a raised interrupt that has not reached run_command is raised again [s].
RETRY = 0.5


class _Interrupts:
    """The signal handler: SIGINT or SIGTERM interrupt; ignored while an interrupt unwinds."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.done = False  # run_command has the interrupt (or the body's result)

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if self.done or (signum == signal.SIGALRM and self.received is None):
            return
        if self.received is None:
            self.received = signum
            # Until run_command cancels it, SIGALRM comes back here to check on the interrupt.
            signal.setitimer(signal.ITIMER_REAL, RETRY, RETRY)
        # A KeyboardInterrupt being handled (finally blocks, __exit__, what they call) is
        # the cleanup under way: leave it be.  None being handled means the interrupt was
        # lost (or never raised): raise it.
        if not isinstance(sys.exc_info()[1], KeyboardInterrupt):
            raise KeyboardInterrupt


def run_command(prog: str, body: Callable[[], int | None]) -> int:
    """
    Run a command's ``body`` with the package's exit statuses and signal handling.

    :return: ``body``'s status (None counts as 0), or that of the error or signal that
        ended it.
    """
    interrupts = _Interrupts()
    handlers = threading.current_thread() is threading.main_thread()
    previous: dict[int, Any] = {}
    if handlers:
        previous = {signum: signal.signal(signum, interrupts)
                    for signum in (*SIGNALS, signal.SIGALRM)}
    next_hook = sys.unraisablehook

    def drop_lost_interrupt(unraisable: Any) -> None:
        # An interrupt raised in a finalizer is lost, and raised again (RETRY): Python's
        # report of it, a traceback on stderr, is not the command's to print.
        if not (isinstance(unraisable.exc_value, KeyboardInterrupt)
                and interrupts.received is not None):
            next_hook(unraisable)
    sys.unraisablehook = drop_lost_interrupt
    try:
        status = body() or SUCCESS
    except KeyboardInterrupt:
        interrupts.done = True
        status = _interrupted(prog, interrupts.received)
    except SystemError as err:
        if not interrupted_within(err):
            raise
        interrupts.done = True
        status = _interrupted(prog, interrupts.received)
    except (FlapperError, OSError) as err:
        # Every error of the package is a FlapperError (test_errors.py); OSError: a file.
        interrupts.done = True
        status = fail(prog, err)
    finally:
        interrupts.done = True  # first: no signal may raise in here
        sys.unraisablehook = next_hook
        if handlers:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            for signum, handler in previous.items():
                # Once interrupted, the process is on its way out: keep ignoring signals.
                signal.signal(signum, signal.SIG_IGN if interrupts.received else handler)
    if interrupts.received is not None and status in (SUCCESS, FAILURE):
        # The interrupt was lost on its way (see above) and the work ran on to its end.
        status = _interrupted(prog, interrupts.received)
    return status


def interrupted_within(err: BaseException) -> bool:
    """Whether ``err`` was caused by a ``KeyboardInterrupt`` (its causes and contexts)."""
    seen: set[int] = set()
    cause: BaseException | None = err
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


_next_hook: Callable[[Any], None] = sys.unraisablehook


def _quiet_teardown(unraisable: Any) -> None:
    """Drop what objects cut short by the interrupt say as they are freed."""
    # A signal in numba's compiler can leave llvmlite objects half made (an ObjectRef
    # without its handle), one in flapper demo's start an rclpy executor (no _sigint_gc):
    # their __del__ then fails as the process exits, "Exception ignored in ...__del__" and a
    # traceback after our one line.  Noise, not news.
    module = getattr(unraisable.object, '__module__', None) or ''
    if not module.startswith(('llvmlite', 'numba', 'rclpy')):
        _next_hook(unraisable)


def _interrupted(prog: str, signum: int | None) -> int:
    signum = signum or signal.SIGINT
    if sys.unraisablehook is not _quiet_teardown:  # chained, as nodes/signals.py's hook is
        global _next_hook
        _next_hook = sys.unraisablehook
        sys.unraisablehook = _quiet_teardown
    sys.stderr.write(f'{prog}: interrupted by {signal.Signals(signum).name}\n')
    return 128 + signum
