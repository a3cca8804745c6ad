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

"""One run's messages, in the bag's order, into its period detector through a window."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flapper_ros.analysis.change_location import ChangeLocator, parameter_value
from flapper_ros.analysis.errors import AnalysisError
from flapper_ros.analysis.period_detector import PeriodDetector, REORDER_WINDOW, ReorderWindow
from flapper_ros.analysis.topics import JOINT, Topics
from flapper_ros.core.parameters import BY_NAME, MODEL_FIELDS


# A segment ends where any parameter the motion depends on changes.
SPLITTING = MODEL_FIELDS


def _stamp(message: Any) -> int:
    stamp = message.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _origin(stamp: int) -> int:
    # Simulated time starts near 0 and is kept as it is; wall-clock stamps are counted from
    # their first whole second so that float seconds stay exact.
    return 0 if stamp < 10**18 else stamp - stamp % 1_000_000_000


class TimeOrigin:
    """The stamp [ns] that times are counted from, shared by the runs of a bag."""

    def __init__(self) -> None:
        self.origin: int | None = None

    def seconds(self, stamp: int) -> float:
        if self.origin is None:
            self.origin = _origin(stamp)
        return (stamp - self.origin) * 1e-9


class RunPass:
    """
    One run's messages, in the bag's order, into its :class:`PeriodDetector` via a window.

    Each run of the simulator in a bag (:mod:`flapper_ros.analysis.runs`) has a pass of its
    own: its parameters, its reordering and its periods never meet another run's.
    """

    def __init__(self, topics: Topics, samples: bool, events_topic: str | None,
                 event_node: str, joint: str, path: str | Path, origin: TimeOrigin,
                 parameters: dict[str, Any]) -> None:
        self.topics = topics
        self.run = PeriodDetector(boundaries_from_reported=topics.mean_thrust is not None,
                                  has_thrust=topics.thrust is not None and samples)
        self.window = ReorderWindow(REORDER_WINDOW, self.run)
        self.locator = ChangeLocator()
        self.parameters = dict(parameters)
        self._events_topic = events_topic
        self._event_node = event_node
        self._joint = joint
        self._path = path
        self._origin = origin
        self._joint_index: dict[tuple, int] = {}
        self._sets = 0  # ~/parameters messages of the node in this run
        self.seen_data = False
        self.from_events = False

    @property
    def has_parameters(self) -> bool:
        """Tell whether the run had a parameter set of its own (else: the defaults)."""
        return self._sets > 0 or self.from_events

    def finish(self) -> None:
        self.window.drain()
        self.run.finish()

    def feed(self, message: Any) -> None:
        topics, window, parameters = self.topics, self.window, self.parameters
        topic, msg = message.topic, message.message
        sent = message.publish_time or message.log_time
        if topic == topics.parameters:
            if msg.node.rstrip('/') != self._event_node:
                return
            self._sets += 1
            t = self._origin.seconds(msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec)
            values = {p.name: parameter_value(p.value) for p in msg.new_parameters}
            values = {k: v for k, v in values.items() if k in BY_NAME and v is not None}
            changed = {k: v for k, v in values.items() if v != parameters.get(k)}
            parameters.update(values)
            # A change of a physical parameter, or a reset (the same set again), starts a
            # segment at the stamp: the first step under this set follows it.  The first set
            # goes through the window too: received after data (a recorder that matched late
            # gets each topic's history in no set order), it still labels what it precedes.
            first = self._sets == 1
            if first or not changed or any(n in SPLITTING for n in changed):
                window.push(t, 0, ('change', (dict(parameters), changed)))
            if first or not changed:
                # The start and a reset put the actuation phase at 0: a period starts here.
                window.push(t, 0, ('phase0', None))
            return
        if topic == self._events_topic:
            if msg.node.rstrip('/') != self._event_node:
                return
            changed = {}
            for p in (*msg.new_parameters, *msg.changed_parameters):
                value = parameter_value(p.value)
                if p.name in BY_NAME and value is not None and value != parameters[p.name]:
                    changed[p.name] = value
            if not self.seen_data and msg.new_parameters:
                self.from_events = True
            if not changed:
                return
            parameters.update(changed)
            if not self.seen_data:
                # The node declaring its parameters, or set before any data: no split.
                return
            if any(name in SPLITTING for name in changed):
                for t, item in self.locator.event(sent, (dict(parameters), changed)):
                    window.push(t, 0, ('change', item))
            return
        if topic == topics.parameter_events:
            return  # ~/parameters is in the bag: the events are not needed
        t = self._origin.seconds(_stamp(msg))
        if not self.seen_data:
            self.seen_data = True
            if not self.run.initial:
                self.run.initial = dict(parameters)
        for placed, item in self.locator.data(sent, t):
            window.push(placed, 0, ('change', item))
        if topic == topics.mean_thrust:
            window.push(t, 1, ('reported', -float(msg.wrench.force.x)))
        elif topic == topics.thrust:
            window.push(t, 1, ('thrust', -float(msg.wrench.force.x)))
        else:
            index = self._joint_of(tuple(msg.name))
            if index < len(msg.position):
                window.push(t, 1, ('theta', float(msg.position[index])))

    def _joint_of(self, names: tuple) -> int:
        """Return the index of theta's joint in ``names``."""
        joint = self._joint
        if names not in self._joint_index:
            if joint in names:
                self._joint_index[names] = names.index(joint)
            elif joint == JOINT and f'{JOINT}_0' in names:
                self._joint_index[names] = names.index(f'{JOINT}_0')  # an N-link flapper's
            elif len(names) == 1:
                self._joint_index[names] = 0
            else:
                raise AnalysisError(
                    f'{self._path}: {self.topics.joint_states} has no joint {self._joint!r} '
                    f'(it has {", ".join(names) or "none"})')
        return self._joint_index[names]
