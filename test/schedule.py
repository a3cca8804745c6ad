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
The order the suite runs in: the longest tests first on every xdist worker.

``--dist worksteal`` hands the first half of the collection to one worker and the second
half to the other, and an idle worker steals the tail of the other's queue.  In file order a
worker could start a 40 s test last while the other waits.  So the tests are ranked by how
long they took (the last run's durations in pytest's cache, else the record committed in
``durations.json``, else their module's mean) and dealt into one queue per worker, each
longest first, with equal counts and about equal time: what is left to steal at the end is
short.  A module with a fixture wider than a test (one sim, one bag for the module) stays
in one piece, so that the fixture is made once per worker at most.

``pytest --write-durations`` writes this run's durations into ``durations.json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RECORD = Path(__file__).with_name('durations.json')
CACHE_KEY = 'flapper_ros/durations'
# A test no record has seen, of a module none has [s]: one that starts processes or a ROS
# context (its fixtures say so) takes seconds, one that computes tenths as a rule.
UNKNOWN = 2.0
UNKNOWN_ROS = 8.0
UNKNOWN_PLAIN = 0.3
ROS_FIXTURES = {'spawn', 'ros_env', 'rclpy_context', 'probe'}


def load(config: Any) -> dict[str, float]:
    """Return nodeid -> seconds: the committed record, updated by the cache of the last run."""
    known: dict[str, float] = {}
    if RECORD.exists():
        known.update(json.loads(RECORD.read_text()))
    cache = getattr(config, 'cache', None)
    if cache is not None:
        known.update(cache.get(CACHE_KEY, {}))
    return known


def _shared_scope(item: Any) -> bool:
    """Whether ``item`` uses a fixture of its own module wider than a test."""
    infos = getattr(item, '_fixtureinfo', None)
    if infos is None:
        return False
    module = item.nodeid.split('::', 1)[0]
    for definitions in infos.name2fixturedefs.values():
        for definition in definitions:
            if definition.scope != 'function' and (definition.baseid or '').startswith(module):
                return True
    return False


def order(items: list, known: dict[str, float], workers: int) -> list:
    """
    Return ``items`` dealt into ``workers`` queues, concatenated, each longest first.

    Units (a test, or a module whose tests share a module fixture) go, longest first, to
    the queue with the least time; then the counts are evened by moving the shortest units.
    """
    by_module: dict[str, list[float]] = {}
    for item in items:
        if item.nodeid in known:
            by_module.setdefault(item.nodeid.split('::', 1)[0], []).append(known[item.nodeid])

    def estimate(item: Any) -> float:
        if item.nodeid in known:
            return known[item.nodeid]
        seen = by_module.get(item.nodeid.split('::', 1)[0])
        if seen:
            return sum(seen) / len(seen)
        names = getattr(item, 'fixturenames', None)
        if names is None:
            return UNKNOWN
        return UNKNOWN_ROS if ROS_FIXTURES & set(names) else UNKNOWN_PLAIN

    units: dict[str, list] = {}
    for item in items:
        key = item.nodeid.split('::', 1)[0] if _shared_scope(item) else item.nodeid
        units.setdefault(key, []).append(item)
    ranked = sorted(units.values(), key=lambda unit: -sum(estimate(i) for i in unit))
    if workers <= 1:
        return [item for unit in ranked for item in unit]
    queues: list[list[list]] = [[] for _ in range(workers)]
    totals = [0.0] * workers
    for unit in ranked:
        k = totals.index(min(totals))
        queues[k].append(unit)
        totals[k] += sum(estimate(i) for i in unit)
    # worksteal deals the collection by count (as xdist's check_schedule: the first worker
    # len // workers, ...): give each queue that count, moving the shortest single tests.
    targets, left = [], len(items)
    for k in range(workers):
        targets.append(left // (workers - k))
        left -= targets[-1]

    def count(k: int) -> int:
        return sum(len(unit) for unit in queues[k])
    for _ in range(len(items)):
        over = [k for k in range(workers) if count(k) > targets[k]]
        under = [k for k in range(workers) if count(k) < targets[k]]
        singles = [u for u in queues[over[0]] if len(u) == 1] if over and under else []
        if not singles:
            break
        moved = min(singles, key=lambda unit: estimate(unit[0]))
        queues[over[0]].remove(moved)
        queues[under[0]].append(moved)
    for queue in queues:
        queue.sort(key=lambda unit: -sum(estimate(i) for i in unit))
    return [item for queue in queues for unit in queue for item in unit]
