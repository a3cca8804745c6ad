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
The streaming detector: a run's stamp-ordered samples cut into actuation periods as they come.

:class:`ReorderWindow` puts the topics in stamp order, holding back :data:`REORDER_WINDOW`
messages; :class:`PeriodDetector` ends a period at each ``~/mean_thrust`` stamp or upward
zero crossing of theta, integrates the thrust over it, and keeps the raw samples of the
last :data:`DETAIL_PERIODS` periods for the figures.
"""

from __future__ import annotations

from collections import deque
import heapq
import math
from typing import Any, Callable

from flapper_ros.analysis.results import Period


# Periods of raw samples kept per segment for the figures, and a cap on the samples.
DETAIL_PERIODS = 3
DETAIL_SAMPLES = 50_000
# Messages held back to put the topics in stamp order: enough for the receive order of one
# recorder to differ from the stamp order by this many messages.
REORDER_WINDOW = 4096
# Theta must go below -ARM times the last period's amplitude before a crossing counts.
ARM = 0.1


class ReorderWindow:
    """Release items in stamp order, holding back :data:`REORDER_WINDOW` of them."""

    def __init__(self, size: int, sink: Callable[[float, int, Any], None]) -> None:
        self._heap: list = []
        self._size = size
        self._count = 0
        self._sink = sink
        self.released = -math.inf

    def push(self, t: float, priority: int, item: Any) -> None:
        self._count += 1
        heapq.heappush(self._heap, (t, priority, self._count, item))
        if len(self._heap) > self._size:
            self._release()

    def drain(self) -> None:
        while self._heap:
            self._release()

    def _release(self) -> None:
        t, priority, _, item = heapq.heappop(self._heap)
        # An item older than one already released (beyond the window) is taken as late.
        self.released = max(self.released, t)
        self._sink(self.released, priority, item)


class PeriodDetector:
    """
    The stamp-ordered stream of one run, cut into periods as it goes.

    Fed by :class:`ReorderWindow` with ``theta``, ``thrust`` (propulsive, ``-force.x``),
    ``reported`` (the simulator's period mean) and ``change`` items.
    """

    def __init__(self, *, boundaries_from_reported: bool, has_thrust: bool) -> None:
        self.from_reported = boundaries_from_reported
        self.has_thrust = has_thrust
        self.periods: list[Period] = []
        self.initial: dict[str, Any] = {}
        # (time, (parameters after, those that changed)), in time order.
        self.changes: list[tuple[float, tuple[dict[str, Any], dict[str, Any]]]] = []
        self.details: list[tuple[list, list]] = []
        self.first: float | None = None
        self.last: float | None = None
        # Period being filled: its start, the thrust integral there, and the extremes.
        self._start: float | None = None
        self._boundary_integral = math.nan  # at the last boundary whose integral is known
        self._extremes = [math.inf, -math.inf, math.inf, -math.inf]
        self._pending: list[tuple[float, Period | None]] = []  # boundaries, integral unknown
        # Thrust: recent (t, f, integral up to t), to integrate up to a boundary found late.
        self._history: deque[tuple[float, float, float]] = deque(maxlen=256)
        # Theta crossing detector.
        self._previous: tuple[float, float] | None = None
        self._armed = False
        self._amplitude = 0.0
        self._period_amplitude = 0.0
        # Raw samples of the last DETAIL_PERIODS periods.
        self._theta: deque[tuple[float, float]] = deque(maxlen=DETAIL_SAMPLES)
        self._thrust: deque[tuple[float, float]] = deque(maxlen=DETAIL_SAMPLES)
        self._ends: deque[float] = deque(maxlen=DETAIL_PERIODS + 1)

    def __call__(self, t: float, priority: int, item: Any) -> None:
        kind, value = item
        if kind == 'change':
            self._change(t, *value)
            return
        if kind == 'phase0':
            # The simulator started or was reset here: the run, and a period, begin.
            if self.first is None:
                self.first = self.last = t
            if self.from_reported:
                self._boundary(t, math.nan)
            return
        if self.first is None:
            self.first = t
        self.last = t if self.last is None else max(self.last, t)
        if kind == 'theta':
            self._on_theta(t, value)
        elif kind == 'thrust':
            self._on_thrust(t, value)
        elif self.from_reported:
            self._boundary(t, value)

    def _change(self, t: float, parameters: dict[str, Any], changed: dict[str, Any]) -> None:
        if self.changes and t <= self.changes[-1][0]:
            # Two changes between the same two messages: one change.
            t0, (_, earlier) = self.changes[-1]
            self.changes[-1] = (t0, (parameters, {**earlier, **changed}))
        elif self.first is None or t <= self.first:
            self.initial = parameters
        else:
            self._snapshot(t)
            self.changes.append((t, (parameters, changed)))

    def finish(self) -> None:
        for _, period in self._pending:
            if period is not None:
                self._choose(period)  # sampled stays NaN: no thrust sample after its end
        self._pending.clear()
        self._snapshot(math.inf)

    def _on_theta(self, t: float, theta: float) -> None:
        ext = self._extremes
        ext[0], ext[1] = min(ext[0], theta), max(ext[1], theta)
        self._theta.append((t, theta))
        self._period_amplitude = max(self._period_amplitude, abs(theta))
        reference = self._amplitude or self._period_amplitude
        if theta < -ARM * reference:
            self._armed = True
        previous, self._previous = self._previous, (t, theta)
        if self.from_reported or previous is None or not self._armed:
            return
        t0, theta0 = previous
        if theta0 < 0.0 <= theta and t > t0:
            self._armed = False
            self._amplitude, self._period_amplitude = self._period_amplitude, abs(theta)
            self._boundary(t0 + (t - t0) * -theta0 / (theta - theta0), math.nan,
                           extreme=theta)

    def _on_thrust(self, t: float, thrust: float) -> None:
        history = self._history
        if history:
            t0, f0, integral0 = history[-1]
            if t <= t0:
                return  # a repeated stamp adds no time
            history.append((t, thrust, integral0 + 0.5 * (f0 + thrust) * (t - t0)))
        else:
            history.append((t, thrust, 0.0))
        self._thrust.append((t, thrust))
        self._resolve_known()
        ext = self._extremes
        ext[2], ext[3] = min(ext[2], thrust), max(ext[3], thrust)

    def _integral(self, t: float) -> float:
        """Return the thrust integral from the first sample to ``t``; NaN before it."""
        history = self._history
        if not history or t < history[0][0]:
            return math.nan
        for (t0, f0, i0), (t1, f1, _) in zip(reversed(list(history)[:-1]),
                                             reversed(history)):
            if t0 <= t <= t1:
                f = f0 + (f1 - f0) * (t - t0) / (t1 - t0)
                return i0 + 0.5 * (f0 + f) * (t - t0)
        return history[-1][2] if t == history[-1][0] else math.nan

    def _boundary(self, t: float, reported: float, extreme: float | None = None) -> None:
        """End the open period, if any, at ``t`` and start the next one there."""
        period = None
        if self._start is not None and t > self._start:
            period = Period(self._start, t, math.nan, math.nan, reported, *self._extremes)
            self.periods.append(period)
        if self.has_thrust:
            # The thrust integral up to t may not be known yet: the thrust samples around t
            # can come after the sample of theta that showed the crossing.
            self._pending.append((t, period))
            self._resolve_known()
        elif period is not None:
            self._choose(period)
        self._start = t
        self._extremes = [math.inf, -math.inf, math.inf, -math.inf]
        if extreme is not None:
            self._extremes[0:2] = [extreme, extreme]
        self._ends.append(t)
        self._trim()

    def _resolve_known(self) -> None:
        """Take the thrust integral at each boundary the thrust samples have passed."""
        history = self._history
        while self._pending and history and self._pending[0][0] <= history[-1][0]:
            t, period = self._pending.pop(0)
            integral = self._integral(t)
            if period is not None:
                period.sampled = (integral - self._boundary_integral) / (t - period.start)
                self._choose(period)
            self._boundary_integral = integral

    def _choose(self, period: Period) -> None:
        period.mean_thrust = period.reported if self.from_reported else period.sampled

    def _trim(self) -> None:
        if len(self._ends) == self._ends.maxlen:
            oldest = self._ends[0]
            for samples in (self._theta, self._thrust):
                while samples and samples[0][0] < oldest:
                    samples.popleft()

    def _snapshot(self, end: float) -> None:
        """
        Keep the last whole periods' raw samples before ``end``, for the segment ending there.

        The samples after the last boundary before ``end`` belong to a partial period: they
        are left out, so that the figure shows whole periods only.
        """
        bounds = [t for t in self._ends if t <= end]
        last = bounds[-1] if len(bounds) > 1 else end
        self.details.append(([s for s in self._theta if s[0] < end and s[0] <= last],
                             [s for s in self._thrust if s[0] < end and s[0] <= last]))
