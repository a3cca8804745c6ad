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
The messages the ``sim`` node publishes, filled from the physics core's state.

Each message object is built once and refilled before every publish: rclpy serialises a
message when it is published, so reusing it is safe, and it saves most of the cost of
publishing at 1 kHz from Python.  Nothing here computes physics: the node hands over the
joints' values and the points of the rod or chain.
"""

from __future__ import annotations

from typing import Iterable, Sequence, TYPE_CHECKING

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from flapper_ros.core.urdf import DRIVE, HINGE
from geometry_msgs.msg import Point, WrenchStamped
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterEvent
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

if TYPE_CHECKING:
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Wrench

# The joints of urdf/flapper.urdf, in the order of joint_states: the hinge first, where it
# was when it was the only one.
JOINT_NAMES = (HINGE, DRIVE)
NS_PER_S = 1_000_000_000


def stamp(ns: int) -> Time:
    """Return the ``builtin_interfaces/Time`` for ``ns`` nanoseconds of simulated time."""
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


class SimMessages:
    """
    Preallocated messages for one ``sim`` node, refilled from the core's state.

    :param frame_id: frame of every stamped message: origin at the mean hinge position,
        x along the rod's rest direction, y along the actuation.
    """

    def __init__(self, frame_id: str) -> None:
        self._joint_state = JointState(name=list(JOINT_NAMES), position=[0.0, 0.0],
                                       velocity=[0.0, 0.0], effort=[0.0, 0.0])
        self._thrust = WrenchStamped()
        self._mean_thrust = WrenchStamped()
        self._clock = Clock()
        self._rod = Marker(ns='flapper', id=0, type=Marker.LINE_STRIP, action=Marker.ADD,
                           color=ColorRGBA(r=0.2, g=0.4, b=0.9, a=1.0),
                           points=[Point(), Point()])
        self._rod.pose.orientation.w = 1.0
        self._arrow = Marker(ns='flapper', id=1, type=Marker.ARROW, action=Marker.ADD,
                             color=ColorRGBA(r=0.9, g=0.3, b=0.1, a=1.0),
                             points=[Point(), Point()])
        self._arrow.pose.orientation.w = 1.0
        self._markers = MarkerArray(markers=[self._rod, self._arrow])
        self.frame_id = frame_id

    @property
    def frame_id(self) -> str:
        return self._thrust.header.frame_id

    @frame_id.setter
    def frame_id(self, frame_id: str) -> None:
        for header in (self._joint_state.header, self._thrust.header,
                       self._mean_thrust.header, self._rod.header, self._arrow.header):
            header.frame_id = frame_id

    def clock(self, now: Time) -> Clock:
        self._clock.clock = now
        return self._clock

    def joint_state(self, now: Time, names: list[str], positions: Sequence[float],
                    velocities: Sequence[float], efforts: Sequence[float]) -> JointState:
        """Fill the joints ``names`` (see ``sim.joint_values`` for what each value is)."""
        msg = self._joint_state
        msg.header.stamp = now
        if msg.name != names:
            msg.name = list(names)
        msg.position = positions
        msg.velocity = velocities
        msg.effort = efforts
        return msg

    def thrust(self, now: Time, wrench: Wrench) -> WrenchStamped:
        """Fill the instantaneous force [N] of the medium and its torque about the hinge."""
        return _fill(self._thrust, now, wrench)

    def mean_thrust(self, now: Time, wrench: Wrench) -> WrenchStamped:
        """Fill the same wrench averaged over the period that ended at ``now``."""
        return _fill(self._mean_thrust, now, wrench)

    def markers(self, now: Time, config: FlapperConfig, points: Sequence[tuple[float, float]],
                wrench: Wrench) -> MarkerArray:
        """
        Draw the rod or chain through ``points`` (driven end, joints, tip), and the force.

        The medium's force is an arrow from the middle of the rod (of a chain: the mean of
        its links' midpoints); its length is ``L`` for a force of ``config.force_scale``
        (the paper's unit of force), so it keeps its size across media.
        """
        length = config.length
        rod = self._rod
        rod.header.stamp = now
        rod.scale.x = 2.0 * config.radius
        if len(rod.points) != len(points):
            rod.points = [Point() for _ in points]
        for point, (x, y) in zip(rod.points, points):
            point.x, point.y = x, y

        arrow = self._arrow
        arrow.header.stamp = now
        arrow.scale.x = config.radius
        arrow.scale.y = 2.0 * config.radius
        arrow.scale.z = 3.0 * config.radius
        tail, head = arrow.points
        links = len(points) - 1
        tail.x = sum(0.5 * (a[0] + b[0]) for a, b in zip(points, points[1:])) / links
        tail.y = sum(0.5 * (a[1] + b[1]) for a, b in zip(points, points[1:])) / links
        scale = length / config.force_scale
        head.x = tail.x + scale * wrench.force_x
        head.y = tail.y + scale * wrench.force_y
        return self._markers


def _fill(msg: WrenchStamped, now: Time, wrench: Wrench) -> WrenchStamped:
    msg.header.stamp = now
    msg.wrench.force.x = wrench.force_x
    msg.wrench.force.y = wrench.force_y
    msg.wrench.torque.z = wrench.torque
    return msg


def diagnostics(now: Time, frame_id: str, name: str, level: bytes, message: str,
                values: dict[str, object]) -> DiagnosticArray:
    """
    Return a one-status ``DiagnosticArray`` stamped ``now`` in ``frame_id``.

    Floats are written with 6 significant digits.
    """
    pairs = [KeyValue(key=key, value=f'{value:.6g}' if isinstance(value, float) else str(value))
             for key, value in values.items()]
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id='flapper_sim', values=pairs)
    array = DiagnosticArray(status=[status])
    array.header.stamp = now
    array.header.frame_id = frame_id
    return array


def parameter_set(now: Time, node: str, parameters: Iterable[ParameterMsg]) -> ParameterEvent:
    """
    Return the ``~/parameters`` message: every parameter of ``node``, in force from ``now``.

    A ``ParameterEvent`` whose ``new_parameters`` is the complete set, so that one message
    (latched) tells a late reader, or a bag, everything the simulation ran with.
    """
    return ParameterEvent(stamp=now, node=node, new_parameters=list(parameters))
