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
The ``sim`` node's services: ``~/reset``, ``~/pause`` and ``~/step``.

:class:`SimServices` is the layer of :class:`~flapper_ros.nodes.sim_node.SimNode` over its
parameters (:class:`~flapper_ros.nodes.sim_parameters.SimParameters`) that serves them:
``~/reset`` finds a chain's orbit (or a new stepper) in the background before it takes the
lock; ``~/step`` steps in slices between which the executor serves everything else
(:meth:`SimServices.step_paused`, which :mod:`flapper_ros.nodes.sim_control` uses too).
"""

from __future__ import annotations

import time
from typing import Any, Callable

from flapper_ros.core.stepper import SolverError
from flapper_ros.nodes.sim_parameters import SimParameters
from flapper_ros.nodes.sim_stepping import exclusive
from rclpy.task import Future
from std_srvs.srv import SetBool, Trigger

# Longest slice of a ~/step call between two turns of the executor [wall s].
STEP_SLICE = 0.05


class SimServices(SimParameters):
    """The services of :class:`~flapper_ros.nodes.sim_node.SimNode`."""

    async def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        # What takes long is done before taking the lock, so the flapper goes on meanwhile (a
        # soft chain's orbit takes seconds), and in the background, within the orbit time
        # limit, so the executor serves the rest: a chain's orbit to start on (kept), then a
        # stepper for a change the old one could not take (see _apply).  Only callbacks of
        # this one group change the parameters and the stepper's model.
        fresh = None
        settings = self._settings
        try:
            if self._model != settings.model or not settings.runs_in(self._stepper):
                await self._orbits.run(settings.orbit_chain)
                fresh = self._new_stepper(settings)
            elif self._stepper.links > 1:  # a chain: its orbit to start on
                chain: Any = self._stepper
                await self._orbits.run(chain.model if chain.model.strokes else None)
                chain.reset_orbit()  # kept: at once
        except SolverError as err:
            return self._refuse_reset(err, response)
        with self._alarm.exclusive():
            if fresh is not None:
                retired, self._stepper, self._model = self._stepper, fresh, self._settings.model
                retired.close()
                self._log_config()
            else:
                try:
                    self._stepper.reset()  # quick now (a chain's orbit is kept)
                except SolverError as err:
                    return self._refuse_reset(err, response)
            return self._reset(response)

    def _refuse_reset(self, err: SolverError, response: Trigger.Response) -> Trigger.Response:
        # A chain's start: the core finds no periodic orbit to start a granular one on.
        with self._alarm.exclusive():
            self._set_fault(f'cannot reset: {err}')
        response.success = False
        response.message = self._fault or ''
        return response

    def _reset(self, response: Trigger.Response) -> Trigger.Response:
        """Start the counters and the pacing afresh from the stepper's reset state."""
        self._step_job = None  # a ~/step in progress stops at its next slice
        self._index = 0
        self._periods = self._stepper.periods
        self._fault = None
        self._resume_timer()
        self._publish_parameters()
        self._publish_state()
        response.success = True
        response.message = f'reset to {self._when()}, {self._state()}'
        return response

    @exclusive
    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        self._paused = request.data
        self._resume_timer()
        response.success = request.data or self._fault is None
        if self._fault is not None and not request.data:
            response.message = f'cannot resume: {self._fault}; call ~/reset'
        else:
            response.message = f"{'paused' if request.data else 'running'} at {self._when()}"
            if self._hold.holding:
                response.message += f', held until matched: {self._hold.status()}'
        return response

    async def _on_step(self, request: Trigger.Request, response: Trigger.Response):
        if self._running():
            response.success = False
            response.message = '~/step works only while paused: call ~/pause with true first'
            return response
        if self._step_job is not None:
            response.success = False
            response.message = 'a ~/step call is still running; wait for its answer'
            return response
        count = self._settings.step_count
        done, response.message = await self.step_paused(count)
        response.success = done == count
        return response

    async def step_paused(self, count: int, each: Callable[[int], None] | None = None,
                          cancelled: Callable[[], bool] | None = None) -> tuple[int, str]:
        """
        While paused, take ``count`` steps, publishing as running would; (taken, message).

        A coroutine: between slices of STEP_SLICE wall seconds the executor serves the
        parameter services, ~/pause and ~/reset (which stop it); it returns when all are
        done.  ``each(taken)`` is called after every step (steps one at a time then), and
        ``cancelled()`` after every slice, which stops the stepping when true.  While the
        start hold lasts (``--wait-for``) it takes none and says why.
        """
        if self._hold.holding:
            return 0, f'time is held at 0 until matched: {self._hold.status()}'
        job = self._step_job = object()
        done = 0
        interrupted = ''
        try:
            while done < count and self._fault is None:
                with self._alarm.exclusive():
                    deadline = time.monotonic() + STEP_SLICE
                    if each is None:
                        done += self._take(count - done, deadline)
                    while each is not None and done < count and self._fault is None:
                        done += self._take(1, deadline)
                        self._flush()
                        each(done)
                        if time.monotonic() > deadline:
                            break
                    self._flush()
                if done < count and self._fault is None:
                    await self._next_turn()
                    if self._running():
                        interrupted = ': stopped, the node was resumed'
                        break
                    if self._step_job is not job:
                        interrupted = ': stopped by a reset'
                        break
                    if cancelled is not None and cancelled():
                        interrupted = ': cancelled'
                        break
        finally:
            if self._step_job is job:
                self._step_job = None
        with self._alarm.exclusive():
            self._publish_clock()
            message = f'advanced {done} of {count} steps to {self._when()}{interrupted}'
        if self._fault is not None:
            message += f': {self._fault}'
        return done, message

    async def _next_turn(self) -> None:
        """Hand the executor back until it has looked at everything else once."""
        turn = Future()
        self._turns.append(turn)
        self._wake.trigger()
        await turn

    def _on_wake(self) -> None:
        if self._crash is not None:
            raise self._crash
        turns, self._turns = self._turns, []
        for turn in turns:
            turn.set_result(None)
