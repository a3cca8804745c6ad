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
Which parameter of a batch breaks a rule between parameters, and what each is told.

A ``ros2 param load`` (one ``SetParameters`` request) or a ``SetParametersAtomically`` call
brings several values at once.  Each value valid on its own is judged with the others: if
the values in force with the whole batch keep every rule, all are set; if not, the batch
is refused as a whole (a file is loaded entirely or not changed), whatever the order of its
entries.  :func:`judge_batch` says why to each: a parameter is at fault if the rest of the
batch without it keeps the rules (or, failing any such, if it breaks a rule with the values
in force alone); its reason is the rule, and says to change it.  The others are ``refused
with`` it, naming it and its rule.  Where no one parameter is at fault, only their
combination, each is refused together with the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping


@dataclass(frozen=True)
class BatchVerdict:
    """
    The verdict on a batch: a reason per refused parameter, and one line for the log.

    ``reasons`` is empty (and ``summary`` too) when the batch keeps every rule.
    """

    reasons: dict[str, str] = field(default_factory=dict)
    summary: str = ''
    at_fault: tuple[str, ...] = ()


def judge_batch(in_force: Mapping[str, Any], batch: Mapping[str, Any],
                check: Callable[[dict[str, Any]], object]) -> BatchVerdict:
    """
    Judge ``batch`` (each value valid on its own) against the rules between parameters.

    At fault is a parameter without which the rest of the batch keeps the rules (changing
    it alone is enough); failing that, one that breaks a rule with the values in force
    alone.  Where neither kind exists, the batch is refused together.

    :param in_force: every parameter's value now.
    :param batch: the new values, in the order given.
    :param check: checks a full set of values; raises ``ValueError`` naming a broken rule.
    """
    def broken(values: dict[str, Any]) -> str | None:
        try:
            check({**in_force, **values})
        except ValueError as err:
            return str(err)
        return None

    together = broken(dict(batch))
    if together is None:
        return BatchVerdict()
    names = list(batch)
    faults = {name: together for name in names
              if broken({n: v for n, v in batch.items() if n != name}) is None}
    if not faults:
        faults = {name: reason for name in names
                  if (reason := broken({name: batch[name]})) is not None}
    if not faults:
        return BatchVerdict(
            {name: f'refused together with {_listed(n for n in names if n != name)}: '
                   f'{together}; no one of them alone breaks it: change one of them'
             for name in names},
            f'refused {_listed(names)} together: {together}; no one of them alone breaks '
            'it: change one of them')
    rules = sorted(set(faults.values()), key=list(faults.values()).index)
    change = _listed(faults, 'or')
    reasons = {}
    for name in names:
        if name in faults:
            reasons[name] = f'{faults[name]}: change {change}'
        else:
            reasons[name] = f'refused with {_listed(faults)}: {"; ".join(rules)}'
    others = [name for name in names if name not in faults]
    summary = f'refused {_listed(names)}: {"; ".join(rules)}: change {change}'
    if others:
        summary += f' ({_listed(others)} refused with {"it" if len(faults) == 1 else "them"})'
    return BatchVerdict(reasons, summary, tuple(faults))


def _listed(names: Iterable[str], last: str = 'and') -> str:
    items = list(names)
    if len(items) < 2:
        return ''.join(items)
    return f'{", ".join(items[:-1])} {last} {items[-1]}'
