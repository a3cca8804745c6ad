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
Runs of the simulator in one bag: where the node was started again; no rclpy.

A bag can span a restart of the simulator: recorded while one ``sim`` ran, was stopped (or
killed) and another was started.  Each run has its own clock from 0 and its own parameters,
so its messages must never be put in stamp order with another run's, nor labelled with
another run's parameters.  :class:`RunSplitter` reads the messages in the bag's order
(receive order: a run's messages all come before the next run's, since a sim is stopped
before the next one starts) and says which run each belongs to.  A new run begins

- where ``~/parameters`` carries a ``run_id`` other than the run's (the sim draws one at
  start: :data:`~flapper_ros.core.parameters.RUN_IDENTITY`);
- where the stamps of a topic go back: within a run the simulated time of each topic never
  does (the clock goes on through ``~/reset``), a new run's starts again from 0.  This
  finds a restart also in bags from before the run id, and a sim killed without a word
  (SIGKILL) still ends its run at its last message.

A parameter set of the node read after the run's last data message, with no run id, may be
the next run's first (a sim from before the run id announces its set at 0, like the run
before it did): it is held until the next data message, and goes with it to a new run if
that message starts one and the set's stamp is not later than that message's.
``/parameter_events`` held so go with a new run too (their stamps are wall-clock time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable

from flapper_ros.core.parameters import RUN_ID, RUN_STARTED

START = 'the start of the bag'
# ParameterValue.type of a string.
_STRING = 4


@dataclass
class RunInfo:
    """
    One run of the simulator in a bag.

    :ivar run_id: the sim's ``run_id`` (None: a sim from before run ids, or no set read).
    :ivar started: its ``run_started``, wall-clock ISO 8601 (None likewise).
    :ivar begins: why a run begins where it does (the first: :data:`START`).
    :ivar t_start: its first stamp [s] (None: no data message).
    :ivar segments: the indices of its segments.
    """

    index: int
    run_id: str | None = None
    started: str | None = None
    begins: str = START
    t_start: float | None = None
    t_end: float | None = None
    segments: list[int] = field(default_factory=list)
    messages: int = 0

    def label(self) -> str:
        """Return ``run N (id X, started T)`` as the table writes it."""
        if self.run_id is None:
            return f'run {self.index} (no run id: a simulator from before run ids)'
        return f'run {self.index} (id {self.run_id}, started {self.started or "?"})'

    def to_dict(self, time_origin: float = 0.0) -> dict[str, Any]:
        return {
            'index': self.index,
            'run_id': self.run_id,
            'started': self.started,
            'begins': self.begins,
            't_start': None if self.t_start is None else self.t_start + time_origin,
            't_end': None if self.t_end is None else self.t_end + time_origin,
            'segments': list(self.segments),
            'messages': self.messages,
        }


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def identity(event: Any) -> tuple[str | None, str | None]:
    """Return ``(run_id, run_started)`` of a ``ParameterEvent`` (None where absent)."""
    found: dict[str, str] = {}
    for p in event.new_parameters:
        if p.name in (RUN_ID, RUN_STARTED) and p.value.type == _STRING and p.value.string_value:
            found[p.name] = str(p.value.string_value)
    return found.get(RUN_ID), found.get(RUN_STARTED)


class RunSplitter:
    """
    Route a bag's messages, in the bag's order, to the run each belongs to.

    :param data: the topics of stamped data (``header.stamp``: joint_states, the wrenches).
    :param parameters: the sim's ``~/parameters`` topic, or None.
    :param events: ``/parameter_events``, if read, or None.
    :param node: the sim's absolute name: events of other nodes never start a run.
    """

    def __init__(self, data: Iterable[str], parameters: str | None, events: str | None,
                 node: str) -> None:
        self._data = set(data)
        self._parameter_topic = parameters
        self._events = events
        self._node = node
        self.runs = [RunInfo(0)]
        # The current run: the last stamp of each topic [ns], whether it has data yet.
        self._last: dict[str, int] = {}
        self._has_data = False
        # Sets read since the run's last data message: (message, stamp ns or None).
        self._held: list[tuple[Any, int | None]] = []

    @property
    def current(self) -> RunInfo:
        return self.runs[-1]

    def route(self, message: Any) -> list[tuple[int, Any]]:
        """Return ``[(run index, message)]`` to process now, in order (held ones first)."""
        topic = message.topic
        if topic in self._data:
            return self._on_data(message)
        if topic == self._parameter_topic and self._ours(message):
            return self._on_parameters(message)
        if topic == self._events and self._ours(message) and self._has_data:
            self._held.append((message, None))
            return []
        return self._count([(self.current.index, message)])

    def flush(self) -> list[tuple[int, Any]]:
        """Return what is held, at the end of the bag: it stays in the last run."""
        return self._release(None)

    def _ours(self, message: Any) -> bool:
        return str(message.message.node).rstrip('/') == self._node

    def _count(self, routed: list[tuple[int, Any]]) -> list[tuple[int, Any]]:
        for index, _ in routed:
            self.runs[index].messages += 1
        return routed

    def _new_run(self, begins: str) -> None:
        self.runs.append(RunInfo(len(self.runs), begins=begins))
        self._last = {}
        self._has_data = False

    def _on_data(self, message: Any) -> list[tuple[int, Any]]:
        topic = message.topic
        stamp = _stamp_ns(message.message.header.stamp)
        last = self._last.get(topic)
        released = []
        if last is not None and stamp < last:
            # Only a new run's clock goes back: held sets with no run id that fit its clock
            # are its own (see the module docstring), the rest stay in the run that ends.
            released = self._release(None, until=stamp)
            self._new_run(f'the stamps of {topic} went back from {last * 1e-9:.9g} s to '
                          f'{stamp * 1e-9:.9g} s')
            released += self._release(self.current.index)
        else:
            released = self._release(None)
        self._last[topic] = stamp
        self._has_data = True
        return released + self._count([(self.current.index, message)])

    def _on_parameters(self, message: Any) -> list[tuple[int, Any]]:
        event = message.message
        stamp = _stamp_ns(event.stamp)
        run_id, started = identity(event)
        run = self.current
        last = self._last.get(message.topic)
        released = []
        if run_id is not None and run.run_id is not None and run_id != run.run_id:
            released = self._release(None)
            self._new_run(f'a new run_id appeared on {message.topic}')
        elif run_id is None and last is not None and stamp < last:
            released = self._release(None)
            self._new_run(f'the stamps of {message.topic} went back from {last * 1e-9:.9g} s '
                          f'to {stamp * 1e-9:.9g} s')
        run = self.current
        if run_id is not None and run.run_id is None:
            run.run_id, run.started = run_id, started
        self._last[message.topic] = max(stamp, self._last.get(message.topic, stamp))
        if run_id is None and self._has_data:
            self._held.append((message, stamp))
            return released
        return released + self._release(None) + self._count([(run.index, message)])

    def _release(self, to: int | None, until: int | None = None) -> list[tuple[int, Any]]:
        """
        Route the held sets: to run ``to``, or (None) to the current run.

        With ``until``, only those of ``/parameter_events`` and those stamped at or before
        ``until`` move on; the others go to the current run first.
        """
        if until is not None:
            stay = [(m, s) for m, s in self._held if s is not None and s > until]
            self._held = [(m, s) for m, s in self._held if s is None or s <= until]
            return self._count([(self.current.index, m) for m, _ in stay])
        held, self._held = self._held, []
        index = self.current.index if to is None else to
        return self._count([(index, m) for m, _ in held])
