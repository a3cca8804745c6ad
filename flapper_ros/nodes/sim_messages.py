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

The messages published at every step that falls due (``joint_states``, ``~/thrust``,
``/clock``, ``~/mean_thrust``) are packed straight into their serialised form, CDR, by a
:class:`CdrLayout` precompiled for their fixed names and frame: ``Publisher.publish`` takes
``bytes`` as the serialised message, and packing them costs a fraction of rclpy's
conversion of a message object (a JointState: 1 us against 9 us to convert it, out of
13 us for the whole publish; ``bench/bench_sim_node.py``).  What the layouts do not cover
(a joint list of unequal lengths) falls back to a message object that rclpy serialises.
The other messages are built once and refilled before every publish: rclpy serialises a
message when it is published, so reusing it is safe.  Nothing here computes physics: the
node hands over the joints' values and the points of the rod or chain.
"""

from __future__ import annotations

import struct
from typing import Callable, Iterable, Sequence, TYPE_CHECKING

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterEvent
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

if TYPE_CHECKING:
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Wrench

NS_PER_S = 1_000_000_000
# The encapsulation header rmw_fastrtps writes: plain CDR (XCDR1), little-endian, no options.
CDR_LE = b'\x00\x01\x00\x00'


def stamp(ns: int) -> Time:
    """Return the ``builtin_interfaces/Time`` for ``ns`` nanoseconds of simulated time."""
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


class CdrLayout:
    """
    A message's serialised form with its variable fields as one precompiled ``struct``.

    Built field by field in the message's order.  Constant parts (strings, sequence
    lengths, and the zero padding that aligns each primitive to its size, counted from
    the end of the 4-byte encapsulation header) are folded into ``bytes`` fields between
    the variable ones, so packing a message is one :meth:`struct.Struct.pack` call:
    ``pack(constants[0], variables..., constants[1], variables..., ...)``.  The bytes are
    those rclpy's ``serialize_message`` gives, except the padding, which rmw leaves as it
    finds it in memory.
    """

    def __init__(self) -> None:
        self._format = ['<']
        self.constants: list[bytes] = []
        self._pending = bytearray(CDR_LE)
        self._offset = 0  # from the end of the encapsulation header

    def _put(self, data: bytes) -> None:
        self._pending += data
        self._offset += len(data)

    def _align(self, size: int) -> None:
        self._put(bytes(-self._offset % size))

    def count(self, value: int) -> CdrLayout:
        """Add a constant ``uint32``: a sequence's length."""
        self._align(4)
        self._put(struct.pack('<I', value))
        return self

    def string(self, text: str) -> CdrLayout:
        """Add a constant string."""
        data = text.encode() + b'\0'
        self.count(len(data))
        self._put(data)
        return self

    def variables(self, code: str, number: int = 1) -> CdrLayout:
        """Add ``number`` variable primitives of the ``struct`` format character ``code``."""
        self._align(struct.calcsize(code))
        if self._pending:
            self._format.append(f'{len(self._pending)}s')
            self.constants.append(bytes(self._pending))
            self._pending.clear()
        self._format.append(f'{number}{code}')
        self._offset += number * struct.calcsize(code)
        return self

    def header(self, frame_id: str) -> CdrLayout:
        """Add a ``std_msgs/Header``: the stamp's ``sec`` and ``nanosec``, and ``frame_id``."""
        return self.variables('i').variables('I').string(frame_id)

    def struct(self) -> struct.Struct:
        """Return the ``struct`` of the whole message (no constant may follow the last field)."""
        assert not self._pending, 'a layout ends with a variable field'
        return struct.Struct(''.join(self._format))


def _stamped(code: str, number: int, frame_id: str) -> Callable[..., bytes]:
    """Return ``pack(sec, nanosec, *values)`` for a header followed by ``number`` primitives."""
    layout = CdrLayout().header(frame_id).variables(code, number)
    pack = layout.struct().pack
    first, second = layout.constants

    def packed(sec: int, nanosec: int, *values: float) -> bytes:
        return pack(first, sec, nanosec, second, *values)
    return packed


class JointStates:
    """
    ``sensor_msgs/JointState`` for a fixed list of joints, serialised by a :class:`CdrLayout`.

    :param frame_id: the header's frame.
    :param names: the joints, in the order of the arrays :meth:`pack` takes.
    """

    def __init__(self, frame_id: str, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self._message = JointState(header=Header(frame_id=frame_id), name=list(names))
        count = len(names)
        layout = CdrLayout().header(frame_id).count(count)
        for name in names:
            layout.string(name)
        for _ in range(3):
            layout.count(count).variables('d', count)
        self._pack = layout.struct().pack if count else None
        self._constants = layout.constants

    def pack(self, ns: int, positions: Sequence[float], velocities: Sequence[float],
             efforts: Sequence[float]) -> bytes | JointState:
        """
        Return the serialised message stamped ``ns`` [simulated ns].

        Arrays not of one length per joint (which JointState allows, empty ones for instance)
        give the message itself instead, for rclpy to serialise.
        """
        count = len(self.names)
        if self._pack is None or not len(positions) == len(velocities) == len(efforts) == count:
            msg = self._message
            msg.header.stamp = stamp(ns)
            msg.position, msg.velocity, msg.effort = positions, velocities, efforts
            return msg
        head, position, velocity, effort = self._constants
        sec, nanosec = divmod(ns, NS_PER_S)
        return self._pack(head, sec, nanosec, position, *positions, velocity, *velocities,
                          effort, *efforts)


class SimMessages:
    """
    Preallocated messages for one ``sim`` node, refilled from the core's state.

    :param frame_id: frame of every stamped message: origin at the mean hinge position,
        x along the rod's rest direction, y along the actuation.
    """

    def __init__(self, frame_id: str) -> None:
        self._pack_clock = CdrLayout().variables('i').variables('I').struct().pack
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
        return self._frame_id

    @frame_id.setter
    def frame_id(self, frame_id: str) -> None:
        self._frame_id = frame_id
        self._joint_states: dict[tuple[str, ...], JointStates] = {}
        # force x, y, z and torque x, y, z.
        self._pack_wrench = _stamped('d', 6, frame_id)
        for header in (self._rod.header, self._arrow.header):
            header.frame_id = frame_id

    def clock(self, ns: int) -> bytes:
        """Return the serialised ``rosgraph_msgs/Clock`` at ``ns`` [simulated ns]."""
        sec, nanosec = divmod(ns, NS_PER_S)
        return self._pack_clock(CDR_LE, sec, nanosec)

    def joints(self, ns: int, names: Sequence[str], positions: Sequence[float],
               velocities: Sequence[float], efforts: Sequence[float]) -> bytes | JointState:
        """Serialise a ``sensor_msgs/JointState`` of the joints ``names`` (see JointStates)."""
        key = names if isinstance(names, tuple) else tuple(names)
        layout = self._joint_states.get(key)
        if layout is None:
            layout = self._joint_states[key] = JointStates(self._frame_id, key)
        return layout.pack(ns, positions, velocities, efforts)

    def wrench(self, ns: int, wrench: Wrench) -> bytes:
        """
        Serialise a ``geometry_msgs/WrenchStamped`` of ``wrench`` at ``ns``.

        The medium's force on the rod [N] and its torque about the hinge [N m]: now for
        ``~/thrust``, the mean over the period that ended at ``ns`` for ``~/mean_thrust``.
        """
        sec, nanosec = divmod(ns, NS_PER_S)
        return self._pack_wrench(sec, nanosec, wrench.force_x, wrench.force_y, 0.0,
                                 0.0, 0.0, wrench.torque)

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
