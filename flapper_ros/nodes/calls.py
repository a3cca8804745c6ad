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
Service calls that never wait forever: a deadline for each, and asked again where that is safe.

A server drops a reply it sends before DDS has matched the client's reply reader (rmw logs
``failed to send response``), which is likeliest at the first contact with a node just
started, and on a loaded machine; nothing in rclpy asks again, so ``call_async`` alone can
wait forever.  Every service call of the package goes through here:

- :func:`call_with_retry` calls and spins an executor until the answer, for code that owns
  its executor (``flapper demo``, the tests);
- :class:`RetryingCall` does the same from callbacks, for a node spun elsewhere (the
  optimizer, the recorder): it polls on a timer of the node and ends with one callback.

Each attempt waits ``attempt_timeout``; an idempotent request (a read, setting a value, a
pause) is then sent again, until the overall ``deadline``.  A request that is not (``~/reset``,
``~/step``) is sent once and waited for until the deadline; without an answer the error says
that it may or may not have been carried out.  The service must show up within the deadline
too.
"""

from __future__ import annotations

import time
from typing import Any, Callable

from flapper_ros.core.errors import ConfigurationError, FlapperError
from rclpy.client import Client
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.task import Future

# Defaults [s]: a whole call, and one attempt of an idempotent one.
DEADLINE = 60.0
ATTEMPT_TIMEOUT = 5.0
# How often the timer of a RetryingCall looks at its call [s].
POLL = 0.05


class CallError(FlapperError):
    """A service call got no answer within its deadline; the message says what happened."""


def _no_answer(client: Client, deadline: float, attempts: int, idempotent: bool,
               ready: bool) -> CallError:
    name = client.srv_name
    if not ready:
        return CallError(f'the service {name} did not appear within {deadline:g} s')
    if idempotent:
        return CallError(f'no answer from {name} within {deadline:g} s ({attempts} '
                         f'attempt{"s" if attempts != 1 else ""})')
    return CallError(f'no answer from {name} within {deadline:g} s: the request may or may '
                     'not have been carried out (not asked again: it is not idempotent)')


class _Attempts:
    """The state of one call: its deadline, its attempts, and the future of the last."""

    def __init__(self, client: Client, request: Any, deadline: float,
                 attempt_timeout: float, idempotent: bool,
                 answered: Callable[[], None] | None = None) -> None:
        if not deadline > 0.0 or not attempt_timeout > 0.0:
            raise ConfigurationError(f'deadline and attempt_timeout must be > 0, got '
                                     f'{deadline!r} and {attempt_timeout!r}')
        self.client, self.request = client, request
        self.deadline, self.attempt_timeout = deadline, attempt_timeout
        self.idempotent = idempotent
        self._answered = answered  # called when an attempt's future is done
        self.ends = time.monotonic() + deadline
        self.future: Future | None = None
        self.attempt_ends = 0.0
        self.attempts = 0

    def advance(self) -> bool:
        """Send (or send again) as due; return whether the call is over (answered or late)."""
        now = time.monotonic()
        future = self.future
        if future is not None and future.done():
            return True
        if now >= self.ends:
            return True
        if future is None:
            if self.client.service_is_ready():
                self._send(now)
        elif self.idempotent and now >= self.attempt_ends:
            self.client.remove_pending_request(future)
            self._send(now)
        return False

    def _send(self, now: float) -> None:
        self.attempts += 1
        self.future = self.client.call_async(self.request)
        self.attempt_ends = now + self.attempt_timeout
        if self._answered is not None:
            answered = self._answered
            self.future.add_done_callback(lambda _: answered())

    def outcome(self) -> Any:
        """Return the answer, or raise :class:`CallError` (or what the call raised)."""
        future = self.future
        if future is not None and future.done():
            return future.result()
        if future is not None:
            self.client.remove_pending_request(future)
        raise _no_answer(self.client, self.deadline, self.attempts, self.idempotent,
                         future is not None)


def call_with_retry(client: Client, request: Any, *, executor: Executor,
                    deadline: float = DEADLINE, attempt_timeout: float = ATTEMPT_TIMEOUT,
                    idempotent: bool = True,
                    check: Callable[[], None] | None = None) -> Any:
    """
    Call ``client`` with ``request``, spinning ``executor`` until the answer; return it.

    :param deadline: seconds the whole call may take, the service's appearance included.
    :param attempt_timeout: seconds before an idempotent request is sent again.
    :param idempotent: whether sending the request twice does what sending it once does.
    :param check: called between two turns of the executor (it may raise to stop waiting).
    :raises CallError: without an answer within ``deadline``.
    """
    call = _Attempts(client, request, deadline, attempt_timeout, idempotent)
    while not call.advance():
        if check is not None:
            check()
        executor.spin_once(timeout_sec=POLL)
    return call.outcome()


class RetryingCall:
    """
    A service call made from callbacks: asked again as :func:`call_with_retry` does.

    ``done(response, error)`` is called once, in the executor's thread, with the response
    (``error`` None) or with the :class:`CallError` (``response`` None).  The call polls on
    a steady timer of ``node`` every :data:`POLL` s, destroyed when it ends.

    :param node: the node of ``client``, whose executor spins.
    """

    def __init__(self, node: Node, client: Client, request: Any,
                 done: Callable[[Any, CallError | None], None], *,
                 deadline: float = DEADLINE, attempt_timeout: float = ATTEMPT_TIMEOUT,
                 idempotent: bool = True) -> None:
        self._node, self._done = node, done
        # Polled on the timer, and at once when an answer comes: the optimizer times the
        # answer of a change to attribute the messages after it.
        self._call = _Attempts(client, request, deadline, attempt_timeout, idempotent,
                               self._poll)
        self._finished = False
        self._timer = node.create_timer(POLL, self._poll,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._poll()

    def cancel(self) -> None:
        """Stop the call; ``done`` is not called."""
        self._finish()

    def _poll(self) -> None:
        if self._finished or not self._call.advance():
            return
        self._finish()
        try:
            response = self._call.outcome()
        except CallError as err:
            self._done(None, err)
            return
        self._done(response, None)

    def _finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._node.destroy_timer(self._timer)
