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
The simulator's settings, ROS-free: its parameters checked together, and its stepper.

:class:`SimSettings` is what the ``sim`` node's parameters set (the rows of
:data:`flapper_ros.core.parameters.PARAMETERS`), validated by name against the table and
the rules between them: the clock's (``publish_rate * time_step <= 1``, at least
:data:`MIN_STEPS_PER_PERIOD` and at most :data:`MAX_STEPS_PER_PERIOD` steps per period, the
driven end moving at most :data:`MAX_TRAVEL_PER_STEP` rod lengths per step) and the
drive's (the chain's shape is :class:`~flapper_ros.core.parameters.FlapperConfig`'s, checked
there).  :meth:`SimSettings.stepper` builds the core's stepper those settings integrate:
the one-link :class:`~flapper_ros.core.stepper.Stepper`, the commanded drive's
:class:`~flapper_ros.core.commanded.CommandedStepper`, or the N-link
:class:`~flapper_ros.core.chain.ChainStepper`.  The node (:mod:`flapper_ros.nodes.sim_node`)
only paces it and publishes its state.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from flapper_ros.core.chain import ChainModel, ChainStepper, config_chain
from flapper_ros.core.commanded import CommandedStepper
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.parameters import (checked, CONFIG_FIELDS, FlapperConfig, Outcomes,
                                         value_key)
from flapper_ros.core.stepper import Stepper
from flapper_ros.core.urdf import DRIVE, hinge_names

# The physics the node steps: the one-link core for links = 1, the chain's for more, the
# commanded drive's for drive_source command.
AnyStepper = Stepper | ChainStepper | CommandedStepper

# The settings of the last value sets asked for (from_values).
_SETTINGS: Outcomes[SimSettings] = Outcomes(16)

# time_step must resolve the actuation: at least this many steps per period, and the driven
# end moving at most this many rod lengths per step (beyond a few, Newton's method on the
# collocation equations can land on spurious roots tens of radians away).
MIN_STEPS_PER_PERIOD = 20
MAX_TRAVEL_PER_STEP = 1.0
# And at most this many steps per period: the phase, a float below 2 pi, must advance by
# many of its rounding units each step.
MAX_STEPS_PER_PERIOD = 1e9


@dataclass(frozen=True)
class SimSettings:
    """Everything the node's parameters set: the physics, the clock and the presentation."""

    config: FlapperConfig
    time_step: float
    publish_rate: float
    real_time_factor: float
    frame_id: str
    step_count: int
    publish_clock: bool
    drive_source: str
    # The chain whose periodic orbit the stepper starts on (a granular chain), or None.
    orbit_chain: ChainModel | None = field(default=None, compare=False)

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> SimSettings:
        """
        Validate parameter values by name against the table and the cross-field rules.

        The same values give the same settings, built and checked the first time only
        (:class:`~flapper_ros.core.parameters.Outcomes`).

        :raises ValueError: naming the parameter and the rule it breaks.
        """
        key = tuple((name, *value_key(value)) for name, value in values.items())
        return _SETTINGS.get(key, lambda: cls._checked(values))

    @classmethod
    def _checked(cls, values: dict[str, Any]) -> SimSettings:
        # Each value on its own first, in the order given (FlapperConfig asks again: kept).
        own = {name: checked(name, value) for name, value in values.items()}
        config = FlapperConfig(**{name: own[name] for name in CONFIG_FIELDS})
        dt = own['time_step']
        settings = cls(config, *(own[f.name] for f in fields(cls)
                                 if f.name not in ('config', 'orbit_chain')))
        if settings.publish_rate * dt > 1.0 + 1e-9:
            raise ConfigurationError(
                'publish_rate must be <= 1 / time_step (at most one message per step), got '
                f'publish_rate={settings.publish_rate!r} and time_step={dt!r}')
        if config.frequency * dt > 1.0 / MIN_STEPS_PER_PERIOD:
            raise ConfigurationError(
                f'time_step must resolve the period: at most 1 / ({MIN_STEPS_PER_PERIOD} '
                f'frequency) = {1.0 / (MIN_STEPS_PER_PERIOD * config.frequency):.6g} s, got '
                f'time_step={dt!r} and frequency={config.frequency!r}')
        if config.frequency * dt < 1.0 / MAX_STEPS_PER_PERIOD:
            raise ConfigurationError(
                f'time_step must be >= period / {MAX_STEPS_PER_PERIOD:g} (the phase must '
                f'advance), i.e. >= {1.0 / (MAX_STEPS_PER_PERIOD * config.frequency):.6g} s, '
                f'got time_step={dt!r} and frequency={config.frequency!r}')
        travel = config.b * config.omega * dt
        if not travel <= MAX_TRAVEL_PER_STEP:
            raise ConfigurationError(
                'time_step must resolve the stroke: the driven end may move at most '
                f'{MAX_TRAVEL_PER_STEP:g} rod length per step, i.e. time_step <= '
                f'length / (2 pi frequency amplitude) = '
                f'{MAX_TRAVEL_PER_STEP / (config.b * config.omega):.6g} s, got '
                f'time_step={dt!r} ({travel:.3g} rod lengths per step)')
        if config.links == 1:
            return settings
        if settings.drive_source == 'command':
            raise ConfigurationError(
                f'drive_source command needs links = 1 (the chain core drives '
                f'only the sine), got links={config.links}')
        chain = config_chain(config)
        if config.medium == 'granular':
            object.__setattr__(settings, 'orbit_chain', chain)
        return settings

    @property
    def links(self) -> int:
        return self.config.links

    @property
    def stiffness_profile(self) -> tuple[float, ...]:
        return self.config.stiffness_profile

    @property
    def model(self) -> tuple[FlapperConfig, str]:
        """Return what the stepper integrates: the physics (the chain's shape in it), the drive."""
        return self.config, self.drive_source

    def stepper(self) -> AnyStepper:
        """
        Return a stepper at its start for these settings.

        :raises SolverError: if the chain's core finds no state to start from.
        """
        config = self.config
        if config.links == 1:
            return CommandedStepper(config.rod) if self.drive_source == 'command' else (
                Stepper(config.rod))
        # Snaps worked out ahead, in a thread of their own: a tick cannot take one (issue 23).
        return ChainStepper(config, ahead=True)

    def runs_in(self, stepper: AnyStepper) -> bool:
        """Whether ``stepper`` has these settings' links and configuration."""
        if isinstance(stepper, ChainStepper):
            return stepper.links == self.links and stepper.config == self.config
        commanded = isinstance(stepper, CommandedStepper)
        return (self.links == 1 and stepper.config == self.config.rod
                and commanded == (self.drive_source == 'command'))

    def reconfigure(self, stepper: AnyStepper) -> None:
        """Put these settings in force in ``stepper``, which has ``links`` links already."""
        if isinstance(stepper, ChainStepper):
            stepper.reconfigure(self.config)
        else:
            stepper.reconfigure(self.config.rod)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Return the joints of ``joint_states``: the hinges, then the drive."""
        return (*hinge_names(self.links), DRIVE)

    @property
    def steps_per_message(self) -> int:
        return max(1, round(1.0 / (self.publish_rate * self.time_step)))

    @property
    def effective_publish_rate(self) -> float:
        """Return the rate that a whole number of steps per message gives [Hz of sim time]."""
        return 1.0 / (self.steps_per_message * self.time_step)
