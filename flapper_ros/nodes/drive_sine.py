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
An example controller: streams a sine drive command to the sim's ``~/joint_commands``.

``ros2 run flapper_ros drive_sine`` (or ``flapper drive-sine``) publishes
``sensor_msgs/JointState`` samples of the ``drive`` joint, ``y = amplitude sin(2 pi
frequency (t - t0))`` and its velocity, ``sample_rate`` per second of simulated time, each
stamped with the simulated time it is for and sent once ``/clock`` is within ``lead`` of it
(``t0``: the first sample's time, so the drive starts from 0 rising).  Its time is the sim's
``/clock`` (``use_sim_time`` is on), so it keeps pace at any ``real_time_factor``; with the
samples sent ``lead`` ahead of the clock, the sim's drive follows the sine without delay
(see :mod:`flapper_ros.core.commanded`).  A template for other controllers: replace
:meth:`DriveSine.command` (a CPG, a planner's trajectory).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from flapper_ros.core.urdf import DRIVE
from flapper_ros.nodes.ros_args import node_or_exit, own_args_or_exit
from flapper_ros.nodes.signals import init_rclpy, shut_down, spin_until_stopped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

NODE_NAME = 'drive_sine'
NS_PER_S = 1_000_000_000

# name, default, description, minimum, maximum
DRIVE_SINE_PARAMETERS: tuple[tuple[str, Any, str, float, float], ...] = (
    ('amplitude', 0.1, 'Amplitude of the sine [m] (the sim refuses more than its own).',
     0.0, 1e3),
    ('frequency', 1.0, 'Frequency of the sine [Hz].', 1e-6, 1e4),
    ('sample_rate', 200.0, 'Samples per second of simulated time [Hz].', 1.0, 1e5),
    ('lead', 1.0, 'How far ahead of /clock each sample is sent [s of simulated time]: '
     'a stall of the controller shorter than this leaves the drive on time.',
     0.0, 10.0),
)


class DriveSine(Node):
    """Publish a sine drive command ahead of the simulated clock."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME, parameter_overrides=[
            Parameter('use_sim_time', Parameter.Type.BOOL, True)])
        for name, default, text, low, high in DRIVE_SINE_PARAMETERS:
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text, floating_point_range=[FloatingPointRange(
                    from_value=low, to_value=high, step=0.0)]))
        self.declare_parameter('topic', '/flapper_sim/joint_commands',
                               ParameterDescriptor(description='Where the commands go.'))
        topic = self.get_parameter('topic').value
        self._pub = self.create_publisher(JointState, topic, QoSProfile(depth=1000))
        # As ROS clock readers take it (rclcpp's ClockQoS): the latest only, best effort and
        # volatile, which matches every /clock publisher; a lost one is made up by the next.
        # A sim paused at its start has published no clock yet: after one ~/step it has, and
        # the first lead's samples go out before it runs.
        self.create_subscription(Clock, '/clock', self._on_clock, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._next: int | None = None      # index of the next sample
        self._t0 = 0.0                     # time of the first sample [s]
        self.sent = 0
        self.get_logger().info(f'streaming the drive on {topic}')

    def _value(self, name: str) -> float:
        return float(self.get_parameter(name).value)

    def _on_clock(self, msg: Clock) -> None:
        now = msg.clock.sec + msg.clock.nanosec / NS_PER_S
        rate, lead = self._value('sample_rate'), self._value('lead')
        if self._next is None or now + lead < self._next / rate - 1.0 - lead:
            # First clock, or the clock went back (a replay looped): start afresh after it.
            self._next = math.floor(now * rate) + 1
            self._t0 = self._next / rate
        while self._next / rate <= now + lead:
            t = self._next / rate
            position, velocity = self.command(t - self._t0)
            ns = round(t * NS_PER_S)
            sample = JointState(name=[DRIVE], position=[position], velocity=[velocity])
            sample.header.stamp.sec, sample.header.stamp.nanosec = divmod(ns, NS_PER_S)
            self._pub.publish(sample)
            self.sent += 1
            self._next += 1

    def command(self, t: float) -> tuple[float, float]:
        """Return the drive's position [m] and velocity [m/s] ``t`` s after the start."""
        amplitude, omega = self._value('amplitude'), 2.0 * math.pi * self._value('frequency')
        return amplitude * math.sin(omega * t), amplitude * omega * math.cos(omega * t)


def main(argv: list[str] | None = None) -> int:
    """Run the controller until SIGINT or SIGTERM; exit code 0."""
    # Named as it was started (drive_sine, or flapper drive-sine), as every node's main: two
    # lines of the same shape in each, too short to be worth a helper.
    prog = 'drive_sine' if argv is None else 'flapper drive-sine'
    argv = sys.argv if argv is None else [prog, *argv]
    parser = argparse.ArgumentParser(
        prog=prog, description='Stream a sine drive command to the flapper sim '
        '(parameters: --ros-args -p NAME:=VALUE).')
    own = own_args_or_exit(argv, parser.prog)
    parser.parse_args(own[1:])
    init_rclpy(argv)
    node = None
    # As every node's main ends (sim's the same lines): shut_down whatever happened; each
    # main makes its node, and maps its errors, its way.
    try:
        node = node_or_exit(DriveSine, prog)
        spin_until_stopped(node)
    finally:
        shut_down(node)
    return 0


if __name__ == '__main__':
    sys.exit(main())
