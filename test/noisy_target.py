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
A noisy stand-in for the simulator, run as its own process by the optimizer tests and bench.

Node ``noisy_target`` (rename with ``--ros-args -r __node:=NAME``) integrates the real core's
:class:`~flapper_ros.core.stepper.Stepper` at the default configuration, ``--steps`` steps of
1 ms per timer tick (so a parameter change lands mid-period, as in the sim), and publishes on
``~/mean_thrust`` (``geometry_msgs/WrenchStamped``) the mean wrench of each completed period,
once per period, stamped at the period's end, with Gaussian noise of ``--noise`` times the
period's ``F`` added to ``force.x`` (seeded by ``--seed``).  Its double parameter ``stiffness``
[N*m/rad] has the sim's descriptor range and is applied from the next step on.  For the
refusal tests it also has ``length`` (a read-only double), ``label`` (a string) and ``count``
(an integer).  SIGINT stops it.
"""

from __future__ import annotations

import argparse
import sys

from flapper_ros.core.parameters import BY_NAME, FlapperConfig
from flapper_ros.core.stepper import Stepper
from flapper_ros.nodes.signals import init_rclpy, shut_down, spin_until_stopped
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

DT_NS = 1_000_000


class NoisyTarget(Node):
    """The core's flapper, period means with noise, and a tunable ``stiffness``."""

    def __init__(self, noise: float, seed: int, steps: int) -> None:
        super().__init__('noisy_target')
        row = BY_NAME['stiffness']
        self.declare_parameter('stiffness', row.default, ParameterDescriptor(
            description=row.description, floating_point_range=[FloatingPointRange(
                from_value=row.minimum, to_value=row.maximum, step=0.0)]))
        self.declare_parameter('length', 0.1, ParameterDescriptor(read_only=True))
        self.declare_parameter('label', 'noisy')
        self.declare_parameter('count', 1)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self._config = FlapperConfig(stiffness=self.get_parameter('stiffness').value)
        self._stepper = Stepper(self._config)
        self._rng = np.random.default_rng(seed)
        self._noise, self._steps = noise, steps
        self._clock_ns = 0
        self._pub = self.create_publisher(WrenchStamped, '~/mean_thrust', QoSProfile(depth=100))
        self.create_timer(0.001, self._tick)

    def _validate(self, parameters) -> SetParametersResult:
        for p in parameters:
            if p.name == 'stiffness':
                try:
                    self._config.replace(stiffness=p.value)
                except ValueError as err:
                    return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply(self, parameters) -> None:
        for p in parameters:
            if p.name == 'stiffness':
                self._config = self._config.replace(stiffness=p.value)
                self._stepper.reconfigure(self._config)

    def _tick(self) -> None:
        stepper = self._stepper
        for _ in range(self._steps):
            periods = stepper.periods
            stepper.step(DT_NS * 1e-9)
            self._clock_ns += DT_NS
            if stepper.periods == periods or stepper.period_mean is None:
                continue
            mean = stepper.period_mean
            msg = WrenchStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self._clock_ns,
                                                                    1_000_000_000)
            msg.header.frame_id = 'flapper_base'
            noise = self._noise * abs(mean.force_x) * self._rng.standard_normal()
            msg.wrench.force.x = mean.force_x + noise
            msg.wrench.force.y = mean.force_y
            msg.wrench.torque.z = mean.torque
            self._pub.publish(msg)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--noise', type=float, default=0.01, help='noise, relative to F')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--steps', type=int, default=100, help='1 ms steps per tick')
    args = parser.parse_args(rclpy.utilities.remove_ros_args(sys.argv)[1:])
    init_rclpy(sys.argv)
    # The nodes' own way out (a SIGINT, or the optimizer's test shutting it down).
    node = None
    try:
        node = NoisyTarget(args.noise, args.seed, args.steps)
        spin_until_stopped(node)
    finally:
        shut_down(node)
    return 0


if __name__ == '__main__':
    sys.exit(main())
