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
import shutil
import subprocess
import sys

from flapper_ros.core.commanded import drive_limits
from flapper_ros.core.parameters import (BY_NAME, default_values, FlapperConfig, MAX_LINKS,
                                         PARAMETERS)
from flapper_ros.core.sim_settings import SimSettings
from flapper_ros.core.urdf import DENSITY, flapper_urdf, hinge_effort
from probes import FAST, nanoseconds, NODE, start
import pytest

# ROS's urdfdom_py (test_depend), or PyPI's urdfdom-py (requirements-test.txt).
URDF = pytest.importorskip('urdf_parser_py.urdf', reason='urdf_parser_py is not installed: '
                           'rosdep key urdfdom_py, or pip install urdfdom-py').URDF

ROOT = Path(__file__).resolve().parents[1]
URDF_FILE = ROOT / 'urdf' / 'flapper.urdf'
FLAPPER = str(Path(sys.executable).with_name('flapper'))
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
    assert (drive.lower, drive.upper) == (-config.amplitude, config.amplitude)
    limits = drive_limits(config)
    assert drive.velocity == pytest.approx(limits.velocity, rel=1e-8)
    assert drive.effort == pytest.approx(limits.effort, rel=1e-8)
    hinge = robot.joint_map['hinge'].limit
    assert (hinge.lower, hinge.upper) == pytest.approx((-math.pi / 2, math.pi / 2))


# urdfdom's check_urdf: requirements-test.txt's cmeel-urdfdom, or ROS's liburdfdom-tools.
CHECK_URDF = shutil.which('check_urdf') or shutil.which(
    'check_urdf', path=str(Path(sys.executable).parent))


@pytest.mark.skipif(CHECK_URDF is None, reason='check_urdf (urdfdom) is not installed')
@pytest.mark.parametrize('config, links', [(FlapperConfig(), 1),
                                           (FlapperConfig(medium='viscous'), 1),
                                           (FlapperConfig(), 3)])
def test_check_urdf_accepts_the_description(tmp_path, config, links):
    path = tmp_path / 'flapper.urdf'
    path.write_text(flapper_urdf(config, links=links), encoding='utf-8')
    result = subprocess.run([CHECK_URDF, str(path)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0 and 'Successfully Parsed XML' in result.stdout, (
        result.stdout + result.stderr)
    assert 'root Link: flapper_base' in result.stdout


@pytest.mark.parametrize('links', [1, 4])
def test_every_moving_link_has_collision_and_plausible_inertia(links):
    config = FlapperConfig()
    robot = URDF.from_xml_string(flapper_urdf(config, links=links))
    root = robot.get_root()
    assert robot.link_map[root].inertial is None  # fixed to the world
    rods = 0.0
    for name, link in robot.link_map.items():
        assert link.collision is not None and link.visual is not None, name
        if name == root:
            assert link.collision.geometry.size == link.visual.geometry.size
            continue
        inertial = link.inertial
        assert inertial is not None and inertial.mass > 0, name
        i = inertial.inertia
        moments = (i.ixx, i.iyy, i.izz)
        assert min(moments) > 0 and (i.ixy, i.ixz, i.iyz) == (0, 0, 0)
        # A real body: each principal moment at most the sum of the other two.
        assert all(2 * m <= sum(moments) * (1 + 1e-9) for m in moments), (name, moments)
        if name != 'carriage':
            rods += inertial.mass
            geometry = link.collision.geometry
            assert inertial.origin.xyz == pytest.approx([geometry.length / 2, 0, 0])
    # The whole rod is solid aluminium of the configured length and radius.
    assert rods == pytest.approx(DENSITY * math.pi * config.radius ** 2 * config.length)


def test_the_hinge_effort_is_the_largest_spring_torque_the_medium_holds():
    config = FlapperConfig()
    hinge = URDF.from_xml_string(flapper_urdf(config)).joint_map['hinge'].limit
    assert hinge.effort == pytest.approx(hinge_effort(config), rel=1e-8)
    # Granular at the defaults: the medium yields first, J_max C_par L^2.
    weight = config.C_S / config.C_F * math.cos(config.gamma0)
    assert hinge_effort(config) == pytest.approx(0.5 * (1 + weight) * config.torque_scale)
    assert hinge_effort(config) < config.stiffness * math.pi / 2
    viscous = FlapperConfig(medium='viscous')
    assert hinge_effort(viscous) == pytest.approx(viscous.stiffness * math.pi / 2)


def test_rendering_follows_the_parameters():
    config = FlapperConfig(length=0.3, radius=0.01, amplitude=0.2)
    robot = URDF.from_xml_string(flapper_urdf(config, 'rig'))
    assert robot.get_root() == 'rig'
    geometry = robot.link_map['rod'].visual.geometry
    assert (geometry.length, geometry.radius) == (0.3, 0.01)
    drive = robot.joint_map['drive'].limit
    assert (drive.lower, drive.upper) == (-0.2, 0.2)
    assert drive.velocity == pytest.approx(0.2 * config.omega)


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


# Issue 14: the N-link flapper.

@pytest.mark.parametrize('links', [2, 5, 50])
def test_the_n_link_urdf_is_one_chain_of_links_of_length_l_over_n(links):
    config = FlapperConfig(length=0.3, radius=0.01)
    robot = URDF.from_xml_string(flapper_urdf(config, 'rig', links))
    expected = ['rig', 'drive', 'carriage']
    for i in range(links):
        expected += [f'hinge_{i}', f'link_{i}']
    assert robot.get_root() == 'rig'
    assert robot.get_chain('rig', f'link_{links - 1}') == expected
    step = config.length / links
    for i in range(links):
        geometry = robot.link_map[f'link_{i}'].visual.geometry
        assert (geometry.length, geometry.radius) == (pytest.approx(step), config.radius)
        joint = robot.joint_map[f'hinge_{i}']
        assert (joint.type, joint.axis) == ('revolute', [0.0, 0.0, 1.0])
        # Each joint at the end of the link before: straight, the chain is the rod.
        assert joint.origin.xyz == pytest.approx([0.0 if i == 0 else step, 0.0, 0.0])
        limit = math.pi / 2 if i == 0 else math.pi
        assert (joint.limit.lower, joint.limit.upper) == pytest.approx((-limit, limit))
    offsets = sum(robot.joint_map[f'hinge_{i}'].origin.xyz[0] for i in range(links))
    assert offsets + step == pytest.approx(config.length)
    # The joints of joint_states at that N (the running sim's: test_sim_chain.py).
    names = SimSettings.from_values({**default_values(), 'links': links}).joint_names
    assert sorted(j.name for j in robot.joints) == sorted(names)


def test_flapper_urdf_links_prints_it():
    done = subprocess.run([FLAPPER, 'urdf', '--links', '3'], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == flapper_urdf(links=3)
    done = subprocess.run([FLAPPER, 'urdf'], capture_output=True, text=True, timeout=120)
    assert done.stdout == URDF_FILE.read_text(encoding='utf-8')
    done = subprocess.run([FLAPPER, 'urdf', '--links', str(MAX_LINKS + 1)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2
    assert f'links must be an integer in [1, {MAX_LINKS}], got {MAX_LINKS + 1}' in done.stderr
    assert 'Traceback' not in done.stderr
