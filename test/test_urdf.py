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
urdf/flapper.urdf against ROS's own URDF parser and against what the running sim publishes.

The parser is ``urdf_parser_py`` (PyPI ``urdfdom-py``, the parser of ros/urdf_parser_py).
The joints are taken from a ``joint_states`` message of the installed ``sim``, so a joint
added to the node and not to the URDF fails here; the drive's values are checked against the
actuation's closed form and the medium's force published at the same stamp.
"""

from __future__ import annotations

import math
from pathlib import Path

from flapper_ros.core.parameters import BY_NAME, FlapperConfig, PARAMETERS
from flapper_ros.core.urdf import flapper_urdf
import pytest
from test_sim_node import FAST, nanoseconds, NODE, Probe, start

# ROS's urdfdom_py (test_depend), or PyPI's urdfdom-py (requirements-test.txt).
URDF = pytest.importorskip('urdf_parser_py.urdf', reason='urdf_parser_py is not installed: '
                           'rosdep key urdfdom_py, or pip install urdfdom-py').URDF

ROOT = Path(__file__).resolve().parents[1]
URDF_FILE = ROOT / 'urdf' / 'flapper.urdf'
# The URDF type and axis of each joint of joint_states.
EXPECTED = {'hinge': ('revolute', [0.0, 0.0, 1.0]), 'drive': ('prismatic', [0.0, 1.0, 0.0])}


@pytest.fixture(scope='module')
def robot() -> URDF:
    return URDF.from_xml_string(URDF_FILE.read_text(encoding='utf-8'))


def test_the_file_is_the_rendering_of_the_defaults():
    """Regenerate with ``python -m flapper_ros.core.urdf > urdf/flapper.urdf``."""
    assert URDF_FILE.read_text(encoding='utf-8') == flapper_urdf()


def test_the_urdf_is_one_chain_from_the_sims_frame_to_the_rod(robot):
    assert robot.get_root() == BY_NAME['frame_id'].default
    assert robot.get_chain(robot.get_root(), 'rod') == [
        'flapper_base', 'drive', 'carriage', 'hinge', 'rod']
    config = FlapperConfig()
    rod = robot.link_map['rod'].visual
    assert (rod.geometry.length, rod.geometry.radius) == (config.length, config.radius)
    # The cylinder runs along x from the hinge (its own axis is z, turned by pi/2 about y).
    assert rod.origin.xyz == [config.length / 2, 0.0, 0.0]
    assert rod.origin.rpy[1] == pytest.approx(math.pi / 2)
    drive = robot.joint_map['drive'].limit
    amplitude = BY_NAME['amplitude']
    assert (drive.lower, drive.upper) == (-amplitude.maximum, amplitude.maximum)
    hinge = robot.joint_map['hinge'].limit
    assert (hinge.lower, hinge.upper) == pytest.approx((-math.pi / 2, math.pi / 2))


def test_rendering_follows_the_parameters():
    config = FlapperConfig(length=0.3, radius=0.01, amplitude=0.2)
    robot = URDF.from_xml_string(flapper_urdf(config, 'rig'))
    assert robot.get_root() == 'rig'
    geometry = robot.link_map['rod'].visual.geometry
    assert (geometry.length, geometry.radius) == (0.3, 0.01)


@pytest.fixture
def probe(rclpy_context):
    probe = Probe(rclpy_context)
    yield probe
    probe.close()


def test_every_published_joint_is_in_the_urdf_with_its_type(robot, spawn, probe):
    start(spawn, probe, '--paused', '--ros-args', *FAST)
    probe.resume()
    states = probe.received['/joint_states']
    thrusts = probe.received[f'{NODE}/thrust']
    probe.spin_until(lambda: len(states) >= 50 and len(thrusts) >= 50)
    assert {name for state in states for name in state.name} == set(EXPECTED)
    for name, (kind, axis) in EXPECTED.items():
        joint = robot.joint_map[name]
        assert (joint.type, joint.axis) == (kind, axis), name

    # drive: y0 sin(omega t), its rate, and the force that balances the medium's along y.
    config = FlapperConfig()
    force_y = {nanoseconds(m.header.stamp): m.wrench.force.y for m in thrusts}
    checked = 0
    for state in states:
        ns = nanoseconds(state.header.stamp)
        drive = state.name.index('drive')
        t = ns * 1e-9
        assert state.position[drive] == pytest.approx(
            config.amplitude * math.sin(config.omega * t), abs=1e-9)
        assert state.velocity[drive] == pytest.approx(
            config.amplitude * config.omega * math.cos(config.omega * t), abs=1e-8)
        if ns in force_y:
            assert state.effort[drive] == -force_y[ns]
            checked += 1
    assert checked >= 25
    # The medium pushes back on the stroke: the actuator's force works with the motion.
    drive = states[0].name.index('drive')
    work = [state.effort[drive] * state.velocity[drive] for state in states]
    assert sum(work) > 0


def test_publish_clock_false_takes_the_sim_off_clock(spawn, probe):
    assert BY_NAME['publish_clock'] in PARAMETERS and BY_NAME['publish_clock'].default is True
    start(spawn, probe, '--ros-args', *FAST, '-p', 'publish_clock:=false')
    probe.spin_until(lambda: len(probe.received['/joint_states']) >= 10)
    assert probe.node.count_publishers('/clock') == 0
    assert probe.received['/clock'] == []
    # At runtime too, both ways.
    assert probe.set_parameter('publish_clock', True).successful
    probe.spin_until(lambda: len(probe.received['/clock']) >= 10)
    assert probe.set_parameter('publish_clock', False).successful
    probe.spin_until(lambda: probe.node.count_publishers('/clock') == 0)
    assert not probe.set_parameter('publish_clock', 1).successful
