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
The README's node API against its sources: the parameter table, and the running node's graph.

The parameters section must be what :func:`markdown_table` renders from the table the node
declares.  The topics, services and actions sections must list exactly what a running ``sim``
offers on the ROS graph, with the same types (the node's standard ``/rosout``,
``/parameter_events`` and parameter services aside).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
import re

from flapper_ros.core.parameters import identity_table, markdown_table
from probes import FAST, NODE, start

README = Path(__file__).resolve().parents[1] / 'README.md'
# What every rclpy node has; the README says so in a sentence instead of rows.
STANDARD = ('/rosout', '/parameter_events', f'{NODE}/describe_parameters',
            f'{NODE}/get_parameter_types', f'{NODE}/get_parameters',
            f'{NODE}/get_type_description', f'{NODE}/list_parameters',
            f'{NODE}/set_parameters', f'{NODE}/set_parameters_atomically')


def section(title: str) -> str:
    text = README.read_text(encoding='utf-8')
    found = re.search(rf'^### {re.escape(title)}\n(.*?)(?=^#)', text, flags=re.M | re.S)
    assert found, f'README has no section "### {title}"'
    return found[1]


def rows(title: str) -> dict[str, str]:
    """Return ``{name: type}`` of the table rows of a README section."""
    return dict(re.findall(r'^\| `([^`]+)` \| `([^`]+)` \|', section(title), flags=re.M))


def test_readme_parameters_are_the_parameter_table():
    text = section('Parameters')
    found = re.search(r'<!-- parameters: begin -->\n(.*)<!-- parameters: end -->', text,
                      flags=re.S)
    assert found, 'the generated table must sit between its two markers'
    assert found[1] == markdown_table(), 'regenerate: python -m flapper_ros.core.parameters'


def test_readme_run_identity_is_the_identity_table():
    text = section('Run identity')
    found = re.search(r'<!-- run identity: begin -->\n(.*)<!-- run identity: end -->', text,
                      flags=re.S)
    assert found, 'the generated table must sit between its two markers'
    assert found[1] == identity_table(), 'regenerate: python -m flapper_ros.core.parameters'


def test_readme_topics_and_services_are_the_running_nodes(spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', *FAST)
    name, namespace = NODE.rsplit('/', 1)[1], '/'

    def graph(names_and_types) -> dict[str, str]:
        # An action is topics and services under NAME/_action/: the README lists NAME.
        return {topic: types[0] for topic, types in names_and_types
                if topic not in STANDARD and '/_action/' not in topic}

    def actions(names_and_types) -> dict[str, str]:
        return {topic.split('/_action/')[0]: types[0].removesuffix('_FeedbackMessage')
                for topic, types in names_and_types if topic.endswith('/_action/feedback')}

    def offered() -> tuple[dict[str, str], ...]:
        published = probe.endpoints('publisher', name, namespace)
        return (graph(published), graph(probe.endpoints('subscriber', name, namespace)),
                graph(probe.endpoints('service', name, namespace)), actions(published))

    documented = (rows('Published topics'), rows('Subscribed topics'), rows('Services'),
                  rows('Actions'))
    if importlib.util.find_spec('simulation_interfaces') is None:
        # The node runs without them (and says so); the README still documents them.
        documented = tuple({n: t for n, t in table.items()
                            if not t.startswith('simulation_interfaces/')}
                           for table in documented)
    assert '/joint_states' in documented[0] and f'{NODE}/reset' in documented[2]
    # Discovery fills the graph in over time: wait for it to match, then show any difference.
    try:
        probe.spin_until(lambda: offered() == documented)
    except AssertionError:
        assert offered() == documented
