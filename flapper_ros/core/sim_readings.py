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
What the ``sim`` node reads off a stepper of any kind: ``b``, ``K``, the joints, the points.

Adapters between the one-link stepper and the chain, which expose their state differently,
until both offer one stepping interface.
"""

from __future__ import annotations

import math

from flapper_ros.core.chain import ChainStepper
from flapper_ros.core.commanded import CommandedStepper
from flapper_ros.core.sim_settings import AnyStepper
from flapper_ros.core.stepper import Stepper, Wrench


def stepper_b(stepper: AnyStepper) -> float:
    """Return the dimensionless amplitude: a chain's is its model's."""
    return stepper.model.b if isinstance(stepper, ChainStepper) else stepper.b


def stepper_K(stepper: AnyStepper) -> float:  # noqa: N802 (the paper's name)
    """Return the dimensionless stiffness: a chain's is the filament's (``config.K``)."""
    return stepper.model.K if isinstance(stepper, ChainStepper) else stepper.K


def joint_values(stepper: AnyStepper
                 ) -> tuple[list[float], list[float], list[float], Wrench]:
    """
    Return the positions, velocities and efforts of ``joint_states`` and the wrench.

    Hinges, then drive.  One link: ``hinge`` is theta [rad], theta dot [rad/s] and the
    spring's torque on the rod [N m] (one compiled call, :meth:`Stepper.sample`).  A chain:
    ``hinge_i`` is joint i's angle (link i against link i - 1, link 0 against the rest
    direction), its rate and its spring's torque on link i.  ``drive``: y0 sin(omega t) [m],
    its rate [m/s], and the actuator's force along y [N], which the massless rod or chain
    makes equal and opposite to the medium's ``force_y``.
    """
    if isinstance(stepper, (Stepper, CommandedStepper)):
        theta, theta_dot, position, velocity, torque, wrench = stepper.sample()
        return [theta, position], [theta_dot, velocity], [torque, -wrench.force_y], wrench
    wrench = stepper.wrench()
    if isinstance(stepper, ChainStepper):
        return ([*stepper.joint_angles.tolist(), stepper.hinge_position],
                [*stepper.joint_rates.tolist(), stepper.hinge_velocity],
                [*stepper.spring_torques.tolist(), -wrench.force_y], wrench)
    # A stand-in for the one-link stepper (the tests' wrappers): its properties.
    return ([stepper.theta, stepper.hinge_position],
            [stepper.theta_dot, stepper.hinge_velocity],
            [stepper.spring_torque, -wrench.force_y], wrench)


def chain_points(stepper: AnyStepper) -> list[tuple[float, float]]:
    """Return the driven end, the joints and the tip [m] in the node's frame."""
    if isinstance(stepper, ChainStepper):
        return [(float(x), float(y)) for x, y in stepper.joint_positions]
    length, hinge_y = stepper.config.length, stepper.hinge_position
    return [(0.0, hinge_y), (length * math.cos(stepper.theta),
                             hinge_y + length * math.sin(stepper.theta))]
