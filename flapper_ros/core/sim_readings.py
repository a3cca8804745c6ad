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
What the ``sim`` node reads off a stepper of any kind, through the one stepping interface.

Every stepper (the rod's, the commanded one, the chain's) implements
:class:`~flapper_ros.core.stepping.FlapperStepper`, and these functions call its methods; for
the tests' stand-ins that wrap a one-link stepper they read the same values off its own
attributes.  Callers outside the core use these, never the stepper's class.
"""

from __future__ import annotations

import math
from typing import Any

from flapper_ros.core.sim_settings import AnyStepper
from flapper_ros.core.stepping import FlapperStepper, JointValues, Wrench

__all__ = ['advance', 'chain_points', 'finite', 'joint_values', 'state_text', 'stepper_b',
           'stepper_K', 'takes_commands', 'warm_up', 'Wrench']


def stepper_b(stepper: AnyStepper) -> float:
    """Return the dimensionless amplitude: a chain's is its model's."""
    return stepper.b


def stepper_K(stepper: AnyStepper) -> float:  # noqa: N802 (the paper's name)
    """Return the dimensionless stiffness: a chain's is the filament's (``config.K``)."""
    return stepper.K


def joint_values(stepper: AnyStepper) -> JointValues:
    """
    Return the positions, velocities and efforts of ``joint_states`` and the wrench.

    Hinges, then drive (see :meth:`FlapperStepper.joint_values`).  A chain: ``hinge_i`` is
    joint i's angle (link i against link i - 1, link 0 against the rest direction), its rate
    and its spring's torque on link i.
    """
    if isinstance(stepper, FlapperStepper):
        return stepper.joint_values()
    wrench = stepper.wrench()
    # A stand-in for the one-link stepper (the tests' wrappers): its properties.
    rod: Any = stepper
    return JointValues([rod.theta, rod.hinge_position], [rod.theta_dot, rod.hinge_velocity],
                       [rod.spring_torque, -wrench.force_y], wrench)


def chain_points(stepper: AnyStepper) -> list[tuple[float, float]]:
    """Return the driven end, the joints and the tip [m] in the node's frame."""
    if isinstance(stepper, FlapperStepper):
        return stepper.chain_points()
    rod: Any = stepper
    length, hinge_y = rod.config.length, rod.hinge_position
    return [(0.0, hinge_y), (length * math.cos(rod.theta),
                             hinge_y + length * math.sin(rod.theta))]


def state_text(stepper: AnyStepper, exact: bool = False) -> str:
    """
    Say where the flapper is, for a log line or a fault.

    The rod's angle (``exact``: as ``repr``, and its rate), or the chain's link angles.
    """
    rod: Any = stepper
    if exact and stepper.links == 1:
        return f'theta = {rod.theta!r}, theta_dot = {rod.theta_dot!r}'
    if isinstance(stepper, FlapperStepper):
        return stepper.state_text()
    return f'theta = {rod.theta:.9g} rad'


def finite(stepper: AnyStepper) -> bool:
    """Return whether the angles it publishes are all finite, a stand-in's ``theta`` too."""
    if isinstance(stepper, FlapperStepper):
        return stepper.finite()
    return math.isfinite(stepper.theta)


def advance(stepper: AnyStepper, dt: float, count: int) -> None:
    """
    Take up to ``count`` steps of ``dt`` in one call (see :meth:`FlapperStepper.advance`).

    A chain takes its steps one :meth:`~FlapperStepper.step` at a time (it has no plain
    runs), to the same states and messages as one call each; a stand-in takes one step.
    """
    if isinstance(stepper, FlapperStepper):
        stepper.advance(dt, count)
    else:
        stepper.step(dt)


def warm_up(stepper: AnyStepper, dt: float) -> None:
    """Step a scratch copy so the stepper starts at full speed (:meth:`FlapperStepper.warm_up`)."""
    if isinstance(stepper, FlapperStepper):
        stepper.warm_up(dt)
    else:
        stepper.step(dt)


def takes_commands(stepper: AnyStepper) -> bool:
    """Return whether the driven end follows commands (``~/joint_commands``)."""
    return bool(getattr(stepper, 'takes_commands', False))
