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
The shipped layouts: ``foxglove/flapper.json`` for Foxglove, ``rviz/flapper.rviz`` for RViz.

Each must name only topics the sim publishes: those of the README's table of published
topics, which test_readme_api.py holds to the running node's graph.  The Foxglove layout's
message paths must also exist in the types of those topics (checked on the ``ros2msg``
definitions with rosbags, as the app reads them).
"""

from __future__ import annotations

from pathlib import Path
import re

from flapper_ros.bag.definitions import message_definition
from flapper_ros.core.urdf import DRIVE, hinge_names
from flapper_ros.live.layout import layout_topics, load_layout, panel_ids, topic_of_path
from flapper_ros.live.snapshot import evaluate, rectangles, render
import pytest
from synthetic_bags import run_messages, Stretch, T, write_bag
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / 'foxglove' / 'flapper.json'
RVIZ = ROOT / 'rviz' / 'flapper.rviz'
# The panels the layout uses, as the Foxglove app's panel catalogue names them.
PANEL_TYPES = {'3D', 'Plot', 'RawMessages', 'DiagnosticSummary'}


def published_topics() -> dict[str, str]:
    """Return ``{topic: type}`` of the README's table of the sim's published topics."""
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    found = re.search(r'^### Published topics\n(.*?)(?=^#)', text, flags=re.M | re.S)
    assert found, 'README has no section "### Published topics"'
    return dict(re.findall(r'^\| `([^`]+)` \| `([^`]+)` \|', found[1], flags=re.M))


def fields(type_name: str) -> dict[str, object]:
    """Return the rosbags field table of ``type_name``, from its installed definition."""
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    encoding, text = message_definition(type_name)
    assert encoding == 'ros2msg', type_name
    typestore = get_typestore(Stores.EMPTY)
    typestore.register(get_types_from_msg(text, type_name))
    return typestore


def resolve(typestore, type_name: str, path: list[str]) -> None:
    """Fail unless the field path (``wrench.force.x``, ``position[0]``) exists in the type."""
    fields_of = dict(typestore.fielddefs[type_name][1])
    name = re.sub(r'\[\d+\]$', '', path[0])
    assert name in fields_of, f'{type_name} has no field {name}'
    kind = fields_of[name]
    if len(path) > 1:
        # A nested message (a NAME node and its type name).
        assert kind[0] == 2, f'{type_name}.{name} is not a message'
        resolve(typestore, kind[1], path[1:])


def test_the_layout_is_a_foxglove_layout_of_known_panels():
    layout = load_layout(LAYOUT)
    ids = panel_ids(layout['layout'])
    assert sorted(ids) == sorted(layout['configById'])
    assert {panel.split('!', 1)[0] for panel in ids} == PANEL_TYPES
    three_d = layout['configById']['3D!flapper']
    assert three_d['followTf'] == 'flapper_base'


def test_the_layout_names_only_topics_the_sim_publishes():
    topics = layout_topics(load_layout(LAYOUT))
    published = published_topics()
    assert '/joint_states' in published  # the table was found
    assert topics <= set(published), topics - set(published)
    # What the issue asks to see: the rod and the force arrow, theta and the driven end,
    # instantaneous and period-mean thrust, the parameters in force and the diagnostics.
    assert topics == {'/flapper_sim/markers', '/joint_states', '/flapper_sim/thrust',
                      '/flapper_sim/mean_thrust', '/flapper_sim/parameters', '/diagnostics'}


def test_the_layout_paths_exist_in_the_message_types():
    layout = load_layout(LAYOUT)
    published = published_topics()
    paths = [p['value'] for c in layout['configById'].values() for p in c.get('paths', ())]
    paths += [c['topicPath'] for c in layout['configById'].values() if 'topicPath' in c]
    assert paths
    for path in paths:
        topic = topic_of_path(path)
        type_name = published[topic]
        resolve(fields(type_name), type_name, path[len(topic) + 1:].split('.'))
    # position[0] and [1] are theta and the drive: the joints of one link, in their order.
    assert (*hinge_names(1), DRIVE) == ('hinge', 'drive')


@pytest.mark.parametrize('path', ['/joint_states.nope', '/flapper_sim/thrust.wrench.x'])
def test_a_wrong_path_is_caught(path):
    topic = topic_of_path(path)
    type_name = published_topics()[topic]
    with pytest.raises(AssertionError):
        resolve(fields(type_name), type_name, path[len(topic) + 1:].split('.'))


def test_the_rviz_configuration_shows_model_markers_and_frames():
    config = yaml.safe_load(RVIZ.read_text(encoding='utf-8'))
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'flapper_base'
    displays = {d['Class']: d for d in manager['Displays']}
    assert {'rviz_default_plugins/RobotModel', 'rviz_default_plugins/MarkerArray',
            'rviz_default_plugins/TF'} <= set(displays)
    markers = displays['rviz_default_plugins/MarkerArray']['Topic']['Value']
    assert markers in published_topics()
    model = displays['rviz_default_plugins/RobotModel']
    assert model['Description Source'] == 'Topic'
    assert model['Description Topic']['Value'] == '/robot_description'


def test_the_snapshot_lays_the_panels_out_as_the_layout_tree():
    boxes = rectangles(load_layout(LAYOUT)['layout'], (0.0, 0.0, 1.0, 1.0))
    assert sorted(boxes) == sorted(load_layout(LAYOUT)['configById'])
    # The panels tile the figure: their areas add up to it, none sticks out.
    assert sum(w * h for _, _, w, h in boxes.values()) == pytest.approx(1.0)
    assert all(0 <= x and 0 <= y and x + w <= 1 + 1e-12 and y + h <= 1 + 1e-12
               for x, y, w, h in boxes.values())
    left, _, width, _ = boxes['3D!flapper']
    assert (left, width) == (0.0, pytest.approx(0.4))  # splitPercentage 40, first on the left


def test_the_snapshot_reads_message_paths_and_draws_a_bag(tmp_path):
    wrench = T['geometry_msgs/msg/WrenchStamped'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=1, nanosec=0),
                                        frame_id='f'),
        wrench=T['geometry_msgs/msg/Wrench'](
            force=T['geometry_msgs/msg/Vector3'](x=-1.5, y=0.0, z=0.0),
            torque=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)))
    assert evaluate(wrench, 'wrench.force.x') == -1.5
    with pytest.raises(AttributeError):
        evaluate(wrench, 'wrench.x')
    bag = write_bag(tmp_path / 'bag', run_messages([Stretch(1.0, 3, mean_thrust=0.8)]))
    out = tmp_path / 'view.png'
    render(bag, out)
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
