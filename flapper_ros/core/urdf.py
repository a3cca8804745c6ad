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
The flapper as a URDF robot description, for ``robot_state_publisher`` and RViz.

Links and joints follow the ``sim`` node's frame and ``joint_states``: the root link is the
node's ``frame_id`` (origin at the mean hinge position, x along the rod at rest, y along the
actuation); the prismatic joint ``drive`` moves the driven end along y, and the revolute
joint ``hinge`` turns the rod about z.  ``urdf/flapper.urdf`` is :func:`flapper_urdf` of the
default parameters (a test keeps the two equal); ``sim.launch.py`` renders it again with the
values the node runs with.

The N-link flapper (``links`` > 1, :mod:`flapper_ros.core.chain`) has links ``link_0 ...
link_{N-1}`` of length ``L/N`` joined by the revolute joints ``hinge_0 ... hinge_{N-1}``
(``hinge_i`` turns link i against link i - 1, ``hinge_0`` against the carriage), the names
the sim publishes in ``joint_states`` at that N.  ``flapper urdf --links N`` (or ``python -m
flapper_ros.core.urdf --links N``) prints it.  No rclpy here.
"""

from __future__ import annotations

import argparse
import math
import sys

from flapper_ros.core.commanded import drive_limits
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.parameters import BY_NAME, FlapperConfig, MAX_LINKS

DRIVE, HINGE = 'drive', 'hinge'
# The URDF type of each joint the sim publishes in joint_states.
JOINT_TYPES = {DRIVE: 'prismatic', HINGE: 'revolute'}
# URDF wants a velocity limit for the hinges too; the model has none (the massless rod turns
# as fast as the balance of torques demands, without bound near the medium's yield), so this
# stands for "unbounded" and no controller should read it as real.
UNBOUNDED = 1e9
# The mass of the links: the model has none (quasi-static RFT); for tools that need one
# (gz-sim, a physics view) the rod and the carriage are given that of solid aluminium.
DENSITY = 2700.0  # kg/m^3


def _inertial(mass: float, ixx: float, iyy: float, izz: float, x: float = 0.0) -> str:
    """Return an ``<inertial>`` of ``mass`` [kg] at ``(x, 0, 0)`` with principal moments."""
    return f"""    <inertial>
      <origin xyz="{x:.9g} 0 0" rpy="0 0 0"/>
      <mass value="{mass:.9g}"/>
      <inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/>
    </inertial>
"""


def _box(size: tuple[float, float, float], material: str, mass: bool = True) -> str:
    """Return a box's visual, collision and (with ``mass``) solid aluminium inertial."""
    a, b, c = size
    geometry = f"""      <geometry>
        <box size="{a:.9g} {b:.9g} {c:.9g}"/>
      </geometry>
"""
    text = f"""    <visual>
{geometry}      <material name="{material}"/>
    </visual>
    <collision>
{geometry}    </collision>
"""
    if mass:
        m = DENSITY * a * b * c
        text += _inertial(m, m * (b * b + c * c) / 12, m * (a * a + c * c) / 12,
                          m * (a * a + b * b) / 12)
    return text


def hinge_names(links: int) -> list[str]:
    """Return the revolute joints of a flapper of ``links`` links, from the driven end."""
    return [HINGE] if links == 1 else [f'{HINGE}_{i}' for i in range(links)]


def _cylinder_link(name: str, length: float, radius: float) -> str:
    """
    Return a ``<link>``: a cylinder along x from its joint (the rod, a link of a chain).

    Visual and collision the cylinder; inertial that of solid aluminium, about its centre.
    """
    mass = DENSITY * math.pi * radius ** 2 * length
    axial = mass * radius ** 2 / 2
    transverse = mass * (3 * radius ** 2 + length ** 2) / 12
    shape = f"""      <origin xyz="{length / 2:.9g} 0 0" rpy="0 {math.pi / 2:.9g} 0"/>
      <geometry>
        <cylinder length="{length:.9g}" radius="{radius:.9g}"/>
      </geometry>
"""
    return f"""  <link name="{name}">
    <visual>
{shape}      <material name="rod"/>
    </visual>
    <collision>
{shape}    </collision>
{_inertial(mass, axial, transverse, transverse, length / 2)}  </link>
"""


def flapper_urdf(config: FlapperConfig | None = None, frame_id: str | None = None,
                 links: int = 1) -> str:
    """
    Return the URDF text of the flapper with the given parameters (default: the table's).

    The drive's limits are :func:`~flapper_ros.core.commanded.drive_limits`: the travel
    ``+-amplitude``, the waveform's peak velocity and the largest force the medium can
    demand; a commanded drive is held to the same.  The hinge's are the rod's physical
    range ``|theta| < pi/2`` and the largest spring torque there (granular: no more than the
    medium can hold).  The rod is a cylinder of the configured length and radius (visual,
    collision, and the inertia of solid aluminium, :data:`DENSITY`: the model itself is
    massless); with ``links`` > 1, as that many links of ``L / links`` (:func:`chain_urdf`).
    The root link, the sim's frame, has no inertial: it is fixed (to the world).
    """
    config = config or FlapperConfig()
    frame_id = frame_id or BY_NAME['frame_id'].default
    if links != 1:
        return chain_urdf(config, frame_id, links)
    length, radius, amplitude = config.length, config.radius, config.amplitude
    limits = drive_limits(config)
    half_pi = math.pi / 2
    spring = hinge_effort(config)
    # The links share the shape of a URDF <link>: the text of the description, not logic.
    return f"""<?xml version="1.0"?>
<!-- The flexible flapper of flapper_ros, generated by flapper_ros.core.urdf.flapper_urdf()
     for length {length:g} m, radius {radius:g} m, amplitude {amplitude:g} m.  The installed
     urdf/flapper.urdf holds the defaults; sim.launch.py renders it again with the values of
     its params_file and passes that to robot_state_publisher.  Joint positions come from the
     sim's joint_states: drive = y0 sin(omega t) or the commanded position [m], hinge = theta
     [rad].  Inertias: solid aluminium (the model itself is massless). -->
<robot name="flapper">
  <material name="rail">
    <color rgba="0.5 0.5 0.5 1.0"/>
  </material>
  <material name="carriage">
    <color rgba="0.2 0.2 0.2 1.0"/>
  </material>
  <material name="rod">
    <color rgba="0.2 0.4 0.9 1.0"/>
  </material>

  <!-- The sim's frame: origin at the mean hinge position, x along the rod at rest, y along
       the actuation.  The rail shows the stroke of the configured amplitude. -->
  <link name="{frame_id}">
{_box((2 * radius, 2 * amplitude + 4 * radius, radius), 'rail', mass=False)}  </link>

  <!-- The driven end, moved along y by the actuator; solid aluminium. -->
  <link name="carriage">
{_box((4 * radius, 4 * radius, 2 * radius), 'carriage')}  </link>

  <!-- The rigid rod on its torsional spring; a cylinder along x from the hinge. -->
{_cylinder_link('rod', length, radius)}
  <!-- Effort: the actuator's force along y [N], at most the medium's largest.  Travel:
       +-amplitude; velocity: the waveform's peak (a commanded drive is held to both). -->
  <joint name="{DRIVE}" type="{JOINT_TYPES[DRIVE]}">
    <parent link="{frame_id}"/>
    <child link="carriage"/>
    <axis xyz="0 1 0"/>
    <limit lower="{-limits.position:.9g}" upper="{limits.position:.9g}"
           effort="{limits.effort:.9g}" velocity="{limits.velocity:.9g}"/>
  </joint>

  <!-- Effort: the spring's torque on the rod [N m].  The rod cannot pass |theta| = pi/2. -->
  <joint name="{HINGE}" type="{JOINT_TYPES[HINGE]}">
    <parent link="carriage"/>
    <child link="rod"/>
    <axis xyz="0 0 1"/>
    <limit lower="{-half_pi:.9g}" upper="{half_pi:.9g}" effort="{spring:.9g}"
           velocity="{UNBOUNDED:g}"/>
  </joint>
</robot>
"""


def hinge_effort(config: FlapperConfig) -> float:
    """
    Return the largest spring torque [N m] on the rod: ``kappa pi / 2`` at the angle bound.

    Granular: no more than the medium can hold, ``J_max C_par L^2``, beyond which the rod
    turns until the two balance.
    """
    spring = config.stiffness * math.pi / 2
    if config.medium != 'granular':
        return spring
    weight = config.C_S / config.C_F * math.cos(config.gamma0)
    return min(spring, 0.5 * (1.0 + weight) * config.torque_scale)


def chain_urdf(config: FlapperConfig, frame_id: str, links: int) -> str:
    """
    Return the URDF of the N-link flapper.

    The rail, carriage and drive of :func:`flapper_urdf`, then ``links`` cylinders of
    ``L / links`` on the revolute joints of :func:`hinge_names`.

    ``hinge_0`` keeps the rod's limits ``|theta| < pi/2``; a joint further out turns one
    link against the one before, by less than a half turn (links do not fold back).  A
    hinge's effort limit is its uniform spring's torque at that angle, ``N kappa`` times it.
    """
    if isinstance(links, bool) or not isinstance(links, int) or not 1 <= links <= MAX_LINKS:
        raise ConfigurationError(f'links must be an integer in [1, {MAX_LINKS}], got {links!r}')
    # The rail, the carriage and the drive are the one-link flapper's, cut from its text.
    rigid = flapper_urdf(config, frame_id)
    head = rigid[:rigid.index('  <!-- The rigid rod')]
    drive = rigid[rigid.index('  <!-- Effort: the actuator'):
                  rigid.index('  <!-- Effort: the spring')]
    length, radius = config.length / links, config.radius
    head = head.replace('flapper_urdf()', f'flapper_urdf(links={links})').replace(
        'hinge = theta', 'hinge_i = angle of link i against link i - 1')
    parts = [head]
    for i in range(links):
        parts.append(f'  <!-- Link {i} of {links}, a cylinder along x from its joint. -->\n'
                     f'{_cylinder_link(f"link_{i}", length, radius)}\n')
    parts.append(drive)
    spring = links * config.stiffness  # each spring's, uniform (the profile scales it)
    for i, name in enumerate(hinge_names(links)):
        parent = 'carriage' if i == 0 else f'link_{i - 1}'
        offset = 0.0 if i == 0 else length
        limit = math.pi / 2 if i == 0 else math.pi
        parts.append(f"""  <!-- Effort: spring {i}'s torque on link {i} [N m]. -->
  <joint name="{name}" type="{JOINT_TYPES[HINGE]}">
    <parent link="{parent}"/>
    <child link="link_{i}"/>
    <origin xyz="{offset:.9g} 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="{-limit:.9g}" upper="{limit:.9g}" effort="{spring * limit:.9g}"
           velocity="{UNBOUNDED:g}"/>
  </joint>

""")
    return ''.join(parts).rstrip('\n') + '\n</robot>\n'


def main(argv: list[str] | None = None) -> int:
    """``flapper urdf [--links N]``: print the URDF of the default flapper with N links."""
    parser = argparse.ArgumentParser(
        prog='flapper urdf', description='Print the URDF of the flapper (the default '
        'parameters) for robot_state_publisher; urdf/flapper.urdf is the one-link one.')
    parser.add_argument('--links', type=int, default=1,
                        help=f'number of links, 1 to {MAX_LINKS} (default 1)')
    args = parser.parse_args(argv)
    try:
        text = flapper_urdf(links=args.links)
    except ValueError as err:
        parser.error(str(err))
    sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    # python -m flapper_ros.core.urdf > urdf/flapper.urdf
    sys.exit(main())
