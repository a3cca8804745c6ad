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
The periodic orbits the sim's granular chains start on, found within a time limit.

A granular chain of N > 1 links starts on its periodic orbit
(:func:`~flapper_ros.core.chain.start_orbit`), which takes seconds for a soft chain, and
for some (a 10-link chain at ``b = 0.5``, ``K_g = 5e-4``) more than anyone would wait.
:class:`Orbits` finds it in a worker thread (:class:`~flapper_ros.nodes.background
.Background`) within :attr:`Orbits.time_limit` seconds of CPU time: before a change of
``links`` is validated (:meth:`Orbits.prepare`, awaited by the setting services before
rclpy's synchronous on-set callback), for ``~/reset``, and while the node is built
(:meth:`Orbits.find_now`).  An orbit not found in time is refused with the reason, ``the
10-link orbit at K_g 0.0005 did not converge in 20 s of CPU time``, and the node goes on
with what it had.
"""

from __future__ import annotations

from typing import Callable

from flapper_ros.core import jit
from flapper_ros.core.chain import ChainModel, kept_orbit, start_orbit
from flapper_ros.core.deadline import Deadline
from flapper_ros.core.errors import SolverError, TimeLimitError
from flapper_ros.core.medium import Medium
from flapper_ros.nodes.background import Background
from rclpy.context import Context

# CPU seconds a chain's orbit may take to find (`flapper sim --orbit-time-limit`; CPU time,
# see flapper_ros.core.deadline): 10 links take 1-3 s at K_g = 1.3 and 0.1.
ORBIT_TIME_LIMIT = 20.0


class Orbits:
    """
    Find chains' start orbits in the background, each within ``time_limit`` s of CPU time.

    :param background: the node's worker threads.
    :param log: logs a line (each search is logged as it starts).
    :param time_limit: the CPU time each orbit may take [s].
    :param kernels_ready: waits until the sim's own compiled kernels are in place (or will
        not be), or the deadline it is given is cancelled; called before a search.
    """

    def __init__(self, background: Background, log: Callable[[str], None],
                 time_limit: float = ORBIT_TIME_LIMIT,
                 kernels_ready: Callable[[Deadline], None] = lambda deadline: None) -> None:
        self.time_limit = time_limit
        self._background = background
        self._log = log
        self._kernels_ready = kernels_ready
        # The chains whose orbit the last preparation could not find, with the reason.
        self._refused: dict[ChainModel, str] = {}

    def find(self, model: ChainModel, deadline: Deadline) -> None:
        """
        Find (and keep) the orbit of ``model`` within ``deadline``, in this thread.

        :raises SolverError: if there is none, or it was not found in time (the reason).
        """
        self._log(f'searching for {self._name(model)} to start on (at most '
                  f'{self.time_limit:g} s)')
        # A chain interpreted is tens of times slower (sim_kernels.py): its kernels are
        # compiled, after the sim's own (the CPU time waiting for those is not the search's).
        self._kernels_ready(deadline)
        try:
            if deadline.cancelled:
                raise TimeLimitError('called off while waiting for the kernels')
            jit.compile_now()
            start_orbit(model, deadline=deadline)
        except TimeLimitError:
            if deadline.cancelled:
                raise SolverError(f'the search of {self._name(model)} was called off: the '
                                  'node is stopping') from None
            raise SolverError(f'{self._name(model)} did not converge in '
                              f'{self.time_limit:g} s of CPU time') from None

    async def prepare(self, model: ChainModel | None) -> None:
        """
        Find the orbit of ``model`` (if any, and not kept) in the background; await it.

        A failure is kept for :meth:`check`, which refuses the change with its reason.
        """
        self._refused.clear()
        if model is None or kept_orbit(model):
            return
        try:
            await self._background.run(lambda deadline: self.find(model, deadline),
                                       self.time_limit)
        except SolverError as err:
            self._refused[model] = str(err)

    def check(self, model: ChainModel | None) -> None:
        """
        Have the orbit of ``model`` kept, for a stepper built next; in this thread if need be.

        Prepared, that is at once.  Not prepared (a change whose chain :meth:`prepare` did
        not foresee), it is found here, within the same time limit.

        :raises SolverError: with the reason the orbit was not found.
        """
        if model is None or kept_orbit(model):
            return
        if model in self._refused:
            raise SolverError(self._refused[model])
        self.find(model, Deadline(self.time_limit))

    async def run(self, model: ChainModel | None) -> None:
        """Have the orbit of ``model`` kept, found in the background; await it."""
        if model is not None and not kept_orbit(model):
            await self._background.run(lambda deadline: self.find(model, deadline),
                                       self.time_limit)

    def find_now(self, model: ChainModel | None, context: Context) -> None:
        """Have the orbit of ``model`` kept, waiting for it here (SIGINT still stops it)."""
        if model is not None and not kept_orbit(model):
            self._background.wait(lambda deadline: self.find(model, deadline),
                                  self.time_limit, context)

    @staticmethod
    def _name(model: ChainModel) -> str:
        k_name = Medium(model.medium).k_name
        return f'the {model.links}-link orbit at {k_name} {model.K:.3g}'
