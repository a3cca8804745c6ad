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
Where a parameter change falls in simulated time, and the values a run started with.

A ``/parameter_events`` message has no simulated time: :class:`ChangeLocator` places it at
the first data message sent after it.  :func:`early_changes` finds the values the recorder's
snapshot cannot tell (it was taken after they changed).
"""

from __future__ import annotations

from collections import deque
from typing import Any, Iterable

from flapper_ros.analysis.period_detector import REORDER_WINDOW
from flapper_ros.core.parameters import BY_NAME


def parameter_value(value: Any) -> Any:
    """Return the Python value of an ``rcl_interfaces/ParameterValue`` (None if unset)."""
    kind = value.type
    if kind == 1:
        return bool(value.bool_value)
    if kind == 2:
        return int(value.integer_value)
    if kind == 3:
        return float(value.double_value)
    if kind == 4:
        return str(value.string_value)
    arrays = {5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
              8: 'double_array_value', 9: 'string_array_value'}
    if kind in arrays:
        # A reader may give a numpy array: Python numbers, so that values compare as lists.
        items = getattr(value, arrays[kind])
        return list(items.tolist() if hasattr(items, 'tolist') else items)
    return None


def node_snapshot(snapshots: dict[str, tuple[int | None, dict[str, Any]]],
                  node: str) -> tuple[int | None, dict[str, Any]] | None:
    for name, snapshot in snapshots.items():
        if name.strip('/') == node or name.strip('/').split('/')[-1] == node:
            return snapshot
    return None


class ChangeLocator:
    """
    Place parameter events in simulated time: at the first data message sent after them.

    Messages are compared by send time (MCAP ``publish_time``) when the bag has it, else by
    receive time; the last :data:`REORDER_WINDOW` data messages are kept to look back.
    """

    def __init__(self) -> None:
        self._recent: deque[tuple[int, float]] = deque(maxlen=REORDER_WINDOW)
        self._pending: list[tuple[int, Any]] = []

    def data(self, sent: int, t: float) -> list[tuple[float, Any]]:
        self._recent.append((sent, t))
        if not self._pending:
            return []
        placed = [(t, item) for when, item in self._pending if sent > when]
        self._pending = [(when, item) for when, item in self._pending if sent <= when]
        return placed

    def event(self, sent: int, item: Any) -> list[tuple[float, Any]]:
        later = [t for when, t in self._recent if when > sent]
        if later:
            return [(min(later), item)]
        self._pending.append((sent, item))
        return []


def early_changes(events: Iterable[Any], node: str, before: int) -> dict[str, Any]:
    """
    Return the first values of the parameters the node changed before time ``before``.

    ``{name: value before the first change}``: from the node's declaration event if the bag
    has it, else the table's default.  A snapshot taken after such a change holds the later
    value, which must not be taken as the value the run started with.
    """
    declared: dict[str, Any] = {}
    early: dict[str, Any] = {}
    for message in events:
        msg = message.message
        if msg.node.rstrip('/') != node or message.log_time >= before:
            continue
        for p in msg.new_parameters:
            if p.name in BY_NAME:
                declared.setdefault(p.name, parameter_value(p.value))
        for p in msg.changed_parameters:
            if p.name in BY_NAME and p.name not in early:
                early[p.name] = declared.get(p.name, BY_NAME[p.name].default)
    return early
