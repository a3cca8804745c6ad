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
Which topics of a bag the analysis reads: the simulator's, found by name and type.

:func:`find_topics` picks them from ``{topic: type}`` (the node's own names first, else one
topic of the type whose name ends the same way) and names what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flapper_ros.analysis.errors import AnalysisError
from flapper_ros.bag.format import BagError
from flapper_ros.bag.reader import bag_summary


NODE = 'flapper_sim'
JOINT = 'hinge'
JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'
PERIOD_SOURCES = ('auto', 'mean_thrust', 'joint')


@dataclass(frozen=True)
class Topics:
    """The bag's topics the analysis reads; ``None`` where the bag has none."""

    joint_states: str | None
    thrust: str | None
    mean_thrust: str | None
    parameter_events: str | None
    parameters: str | None = None

    def needs_samples(self) -> bool:
        """
        Tell whether the table needs the full-rate topics.

        For the periods without ``~/mean_thrust``, and to place ``/parameter_events`` at the
        step they took effect without ``~/parameters``.
        """
        return self.mean_thrust is None or (self.parameters is None
                                            and self.parameter_events is not None)

    def data(self) -> list[str]:
        """Return the stamped data topics the bag has (``header.stamp``)."""
        return [t for t in (self.joint_states, self.thrust, self.mean_thrust) if t is not None]

    def wanted(self, samples: bool = True) -> list[str]:
        """Return the topics to read; without ``samples``, not the full-rate ones."""
        data = ((self.joint_states, self.thrust) if samples or self.mean_thrust is None
                else ())
        return [t for t in (*data, self.mean_thrust, self.parameter_events, self.parameters)
                if t is not None]


def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """
    Return ``{topic: (type, message count)}`` from the summaries of a bag's files.

    :raises AnalysisError: if the bag does not exist or a file has no summary (truncated, or
        its recorder is still writing or was killed).
    """
    try:
        return {t: (s.msgtype, s.count) for t, s in bag_summary(path).items()}
    except BagError as err:
        raise AnalysisError(str(err)) from err


def find_topics(types: dict[str, str], node: str = NODE, *,
                periods: str = 'auto') -> Topics:
    """
    Pick the topics to read from ``{topic: type}``; the node's own names come first.

    :param node: the simulator node's name: topics ``/NODE/thrust``, ``/NODE/mean_thrust``.
    :param periods: ``auto``, ``mean_thrust`` or ``joint`` (see :mod:`.periods`).
    :raises AnalysisError: naming the topics that are missing.
    """
    node = node.strip('/')

    def pick(kind: str, preferred: str, suffix: str) -> str | None:
        if types.get(preferred) == kind:
            return preferred
        found = sorted(t for t, k in types.items() if k == kind and t.endswith(suffix))
        return found[0] if len(found) == 1 else None

    joint = pick(JOINT_STATE, '/joint_states', 'joint_states')
    thrust = pick(WRENCH_STAMPED, f'/{node}/thrust', '/thrust')
    mean = pick(WRENCH_STAMPED, f'/{node}/mean_thrust', '/mean_thrust')
    events = '/parameter_events' if types.get('/parameter_events') == PARAMETER_EVENT else None
    parameters = (f'/{node}/parameters' if types.get(f'/{node}/parameters') == PARAMETER_EVENT
                  else None)
    if periods == 'joint':
        mean = None
    want_joint = f'/joint_states ({JOINT_STATE})'
    want_thrust = f'/{node}/thrust ({WRENCH_STAMPED})'
    want_mean = f'/{node}/mean_thrust ({WRENCH_STAMPED})'
    missing = []
    if periods == 'mean_thrust' and mean is None:
        missing = [want_mean]
    elif mean is None and (joint is None or thrust is None):
        missing = [t for t, have in ((want_joint, joint), (want_thrust, thrust)) if not have]
        if periods == 'auto':
            missing = [f'{want_mean}, or {" and ".join(missing)}']
    if missing:
        has = ', '.join(f'{t} ({k})' for t, k in sorted(types.items())) or 'no topics'
        raise AnalysisError(f'the bag lacks {"; ".join(missing)}; it has {has}')
    return Topics(joint, thrust, mean, events, parameters)
