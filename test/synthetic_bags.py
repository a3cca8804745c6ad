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
Bags of a made-up run, written with ``rosbags`` alone, whose mean thrust is known exactly.

Each stretch of the run has its own frequency, a whole number of periods and exactly
``samples_per_period`` samples per period (so every period begins and ends on a sample), with

    theta = a sin(phi - lag),    -force.x = F0 + A cos(phi) + B sin(2 phi) + T exp(-s / tau)

in the actuation phase ``phi`` (continuous across stretches) and the time ``s`` since the
stretch began.  With ``T = 0`` the trapezoid rule over a period is exact for the cosine terms,
so each period's mean is ``F0`` to rounding, also between theta's zero crossings (the
linear interpolant of a periodic sequence has the same integral over any whole period);
``~/mean_thrust`` holds that same mean.  A stretch starts with a ``/parameter_events``
message of the node changing its parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

NS = 1_000_000_000
# Receive times: a wall clock in 2026, so that they look nothing like the stamps.
EPOCH = 1_780_000_000 * NS
STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


@dataclass
class Stretch:
    """A part of the run at one frequency [Hz] and mean thrust [N], after ``parameters``."""

    frequency: float
    periods: int
    mean_thrust: float
    parameters: dict[str, Any] = field(default_factory=dict)
    transient: float = 0.0
    decay: float = 0.5


def parameter_value(value: Any) -> Any:
    kinds = {bool: (1, 'bool_value'), int: (2, 'integer_value'), float: (3, 'double_value'),
             str: (4, 'string_value'), list: (8, 'double_array_value')}
    kind, name = kinds[type(value)]
    if kind == 8:
        value = np.array(value, dtype=np.float64)
    fields = {'type': kind, 'bool_value': False, 'integer_value': 0, 'double_value': 0.0,
              'string_value': '', 'byte_array_value': np.array([], dtype=np.uint8),
              'bool_array_value': np.array([], dtype=bool),
              'integer_array_value': np.array([], dtype=np.int64),
              'double_array_value': np.array([], dtype=np.float64), 'string_array_value': []}
    fields[name] = value
    return T['rcl_interfaces/msg/ParameterValue'](**fields)


def parameter_event(stamp_ns: int, node: str, *, new: dict | None = None,
                    changed: dict | None = None) -> Any:
    def params(values):
        return [T['rcl_interfaces/msg/Parameter'](name=k, value=parameter_value(v))
                for k, v in (values or {}).items()]

    return T['rcl_interfaces/msg/ParameterEvent'](
        stamp=time_msg(stamp_ns), node=node, new_parameters=params(new),
        changed_parameters=params(changed), deleted_parameters=[])


def time_msg(ns: int) -> Any:
    return T['builtin_interfaces/msg/Time'](sec=ns // NS, nanosec=ns % NS)


def header(ns: int) -> Any:
    return T['std_msgs/msg/Header'](stamp=time_msg(ns), frame_id='flapper_base')


def wrench(ns: int, force_x: float, force_y: float = 0.0) -> Any:
    vector = T['geometry_msgs/msg/Vector3']
    return T['geometry_msgs/msg/WrenchStamped'](
        header=header(ns), wrench=T['geometry_msgs/msg/Wrench'](
            force=vector(x=force_x, y=force_y, z=0.0), torque=vector(x=0.0, y=0.0, z=0.0)))


def joint_state(ns: int, theta: float) -> Any:
    return T['sensor_msgs/msg/JointState'](
        header=header(ns), name=['hinge'], position=np.array([theta]),
        velocity=np.array([0.0]), effort=np.array([0.0]))


def run_messages(stretches: list[Stretch], *, samples_per_period: int = 100,
                 amplitude: float = 0.9, theta_lag: float = 0.0, node: str = 'flapper_sim',
                 initial: dict[str, Any] | None = None, mean_thrust: bool = True,
                 thrust: bool = True, joint_states: bool = True
                 ) -> Iterator[tuple[str, int, Any]]:
    """
    Yield ``(topic, stamp ns, message)`` of the run in time order.

    :param theta_lag: phase lag [rad] of theta behind the actuation, which puts theta's zero
        crossings between samples when it is not a multiple of the sampling step.
    """
    if initial is not None:
        yield '/parameter_events', 0, parameter_event(EPOCH, f'/{node}', new=initial)
    stamp = 0
    last = None  # thrust of the last sample, which also begins the next period
    for stretch in stretches:
        period_ns = round(NS / stretch.frequency)
        assert period_ns % samples_per_period == 0, 'choose a frequency that divides'
        step = period_ns // samples_per_period
        if stretch.parameters:
            yield '/parameter_events', stamp, parameter_event(
                EPOCH + stamp, f'/{node}', changed=stretch.parameters)
        begin = stamp
        for _ in range(stretch.periods):
            values = [] if last is None else [last]
            for k in range(0 if last is None else 1, samples_per_period + 1):
                ns = stamp + k * step
                phi = 2.0 * math.pi * k / samples_per_period
                last = (stretch.mean_thrust + 0.7 * stretch.mean_thrust * math.cos(phi)
                        + 0.3 * math.sin(2.0 * phi)
                        + stretch.transient * math.exp(-(ns - begin) / NS / stretch.decay))
                values.append(last)
                if joint_states:
                    theta = amplitude * math.sin(phi - theta_lag)
                    yield '/joint_states', ns, joint_state(ns, theta)
                if thrust:
                    yield f'/{node}/thrust', ns, wrench(ns, -last, 0.1 * math.cos(phi))
            stamp += period_ns
            if mean_thrust:
                # The trapezoid rule over the period's samples, as the analysis takes it.
                mean = step * (sum(values) - 0.5 * (values[0] + values[-1])) / period_ns
                yield f'/{node}/mean_thrust', stamp, wrench(stamp, -mean)


def write_bag(path: Path, messages, *, mcap_file: bool = False) -> Path:
    """
    Write ``(topic, stamp ns, message)`` as a rosbag2 MCAP bag; received at stamp + EPOCH.

    A fourth item, ``(topic, stamp ns, message, received ns)``, gives the receive time
    (after EPOCH) instead: for a bag of several runs, each with its stamps from 0.

    :return: the bag directory, or its ``.mcap`` file if ``mcap_file``.
    """
    types = {'/joint_states': 'sensor_msgs/msg/JointState',
             '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
             '/flapper_sim/parameters': 'rcl_interfaces/msg/ParameterEvent',
             '/clock': 'rosgraph_msgs/msg/Clock'}
    connections = {}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, ns, message, *received in messages:
            if topic not in connections:
                kind = types.get(topic, 'geometry_msgs/msg/WrenchStamped')
                connections[topic] = writer.add_connection(topic, kind, typestore=STORE)
            connection = connections[topic]
            data = STORE.serialize_cdr(message, connection.msgtype)
            writer.write(connection, EPOCH + (received[0] if received else ns), data)
    if mcap_file:
        return next(path.glob('*.mcap'))
    return path
