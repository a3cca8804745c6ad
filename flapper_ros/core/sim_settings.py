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
chain's.  :meth:`SimSettings.stepper` builds the core's stepper those settings integrate:
the one-link :class:`~flapper_ros.core.stepper.Stepper`, the commanded drive's
:class:`~flapper_ros.core.commanded.CommandedStepper`, or the N-link
:class:`~flapper_ros.core.chain.ChainStepper`.  The node (:mod:`flapper_ros.nodes.sim_node`)
only paces it and publishes its state.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from flapper_ros.core.chain import ChainModel, ChainStepper, config_chain
from flapper_ros.core.commanded import CommandedStepper
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.medium import Medium
from flapper_ros.core.parameters import BY_NAME, CONFIG_FIELDS, FlapperConfig, K_MAX, rod_config
from flapper_ros.core.stepper import Stepper
from flapper_ros.core.urdf import DRIVE, hinge_names

# The physics the node steps: the one-link core for links = 1, the chain's for more, the
# commanded drive's for drive_source command.
AnyStepper = Stepper | ChainStepper | CommandedStepper

# time_step must resolve the actuation: at least this many steps per period, and the driven
# end moving at most this many rod lengths per step (beyond a few, Newton's method on the
# collocation equations can land on spurious roots tens of radians away).
MIN_STEPS_PER_PERIOD = 20
MAX_TRAVEL_PER_STEP = 1.0
# And at most this many steps per period: the phase, a float below 2 pi, must advance by
# many of its rounding units each step.
MAX_STEPS_PER_PERIOD = 1e9


def orbit_chain(config: FlapperConfig, links: int,
                profile: tuple[float, ...]) -> ChainModel | None:
    """Return the chain whose orbit a stepper of these settings starts on, or None."""
    if links == 1 or config.medium != 'granular':
        return None
    return config_chain(config, links, profile or None)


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
    links: int
    stiffness_profile: tuple[float, ...]
    drive_source: str

    @classmethod
    def from_values(cls, values: dict[str, Any]) -> SimSettings:
        """
        Validate parameter values by name against the table and the cross-field rules.

        :raises ValueError: naming the parameter and the rule it breaks.
        """
        checked = {name: BY_NAME[name].check(value) for name, value in values.items()}
        config = FlapperConfig(**{name: checked[name] for name in CONFIG_FIELDS})
        settings = cls(config, *(checked[f.name] for f in fields(cls) if f.name != 'config'))
        dt = settings.time_step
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
        settings._check_chain()
        return settings

    def _check_chain(self) -> None:
        config, links, profile = self.config, self.links, self.stiffness_profile
        if profile and len(profile) != links:
            raise ConfigurationError(
                f'stiffness_profile needs one factor per link, {links} for links = {links} '
                f'(or none: uniform springs), got {len(profile)}: {list(profile)!r}')
        if links == 1:
            rod_config(config, profile)
            return
        if self.drive_source == 'command':
            raise ConfigurationError(
                f'drive_source command needs links = 1 (the chain core drives '
                f'only the sine), got links={links}')
        if config.waveform != 'sine':
            raise ConfigurationError(
                f'links > 1 needs waveform sine (the chain core drives no other), '
                f'got links={links} and waveform={config.waveform!r}')
        stiffest = config.K * links * max(profile, default=1.0)
        if stiffest > K_MAX:
            k_name = Medium(config.medium).k_name
            raise ConfigurationError(f'the stiffest joint, links * {k_name} * stiffness_profile = '
                                     f'{stiffest:.6g}, must be <= {K_MAX:g}')
        config_chain(config, links, profile or None)

    @property
    def model(self) -> tuple[FlapperConfig, int, tuple[float, ...], str]:
        """Return what the stepper integrates: the physics, the chain's shape, the drive."""
        return self.config, self.links, self.stiffness_profile, self.drive_source

    @property
    def orbit_chain(self) -> ChainModel | None:
        """Return the chain whose periodic orbit the stepper starts on, or None."""
        return orbit_chain(self.config, self.links, self.stiffness_profile)

    def stepper(self) -> AnyStepper:
        """
        Return a stepper at its start for these settings.

        :raises SolverError: if the chain's core finds no state to start from.
        """
        if self.links == 1:
            rod = rod_config(self.config, self.stiffness_profile)
            return CommandedStepper(rod) if self.drive_source == 'command' else Stepper(rod)
        # Snaps worked out ahead, in a thread of their own: a tick cannot take one (issue 23).
        return ChainStepper(self.config, self.links, self.stiffness_profile or None, ahead=True)

    def runs_in(self, stepper: AnyStepper) -> bool:
        """Whether ``stepper`` has these settings' links and configuration."""
        if isinstance(stepper, ChainStepper):
            return stepper.links == self.links and stepper.config == self.config
        rod = rod_config(self.config, self.stiffness_profile)
        commanded = isinstance(stepper, CommandedStepper)
        return (self.links == 1 and stepper.config == rod
                and commanded == (self.drive_source == 'command'))

    def reconfigure(self, stepper: AnyStepper) -> None:
        """Put these settings in force in ``stepper``, which has ``links`` links already."""
        if isinstance(stepper, ChainStepper):
            stepper.reconfigure(self.config, stiffness_profile=self.stiffness_profile or None)
        else:
            stepper.reconfigure(rod_config(self.config, self.stiffness_profile))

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
