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
The one table of the simulator's parameters, and the SI configuration built from it.

Every parameter the ``sim`` node declares, its default, unit, range and description live in
:data:`PARAMETERS`; the node builds its ``ParameterDescriptor`` objects from it, the YAML
defaults in ``config/`` follow it, and :class:`FlapperConfig` validates against it.  No rclpy
here.

The default medium is that of :mod:`flapper_ros.core.medium`.  The absolute values of
``C_F`` and ``C_S`` are illustrative magnitudes only: the dimensionless dynamics depend on
their ratio alone, and the force scale ``C_par L = 2 r C_F L`` on ``C_F``.  The defaults put
the flapper at ``b = 1``, ``K_g = 1.3``, the paper's optimum.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
import math
from typing import Any

from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, MEDIA, RATIO

# C_F sets the force scale; C_S follows from the default ratio C_S/C_F.
_C_F = 2000.0


@dataclass(frozen=True)
class Parameter:
    """One row of the parameter table."""

    name: str
    default: Any
    unit: str
    description: str
    minimum: float | None = None
    maximum: float | None = None
    min_exclusive: bool = False
    choices: tuple[str, ...] = ()
    # Physical parameters go into FlapperConfig; the others drive the node's clock.
    physical: bool = True

    @property
    def kind(self) -> type:
        return type(self.default)

    def rule(self) -> str:
        """Say in words which values are allowed."""
        if self.choices:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.kind is str:
            return 'a non-empty string'
        low = '>' if self.min_exclusive else '>='
        parts = ['finite']
        if self.minimum is not None:
            parts.append(f'{low} {self.minimum:g}')
        if self.maximum is not None:
            parts.append(f'<= {self.maximum:g}')
        return ' and '.join(parts)

    def check(self, value: Any) -> Any:
        """
        Return ``value`` converted to this parameter's type, or raise ``ValueError``.

        Integers are accepted for floating-point parameters (``ros2 param set ... 2``).
        """
        if self.kind is str:
            if not isinstance(value, str) or not value or (
                    self.choices and value not in self.choices):
                raise ValueError(f'{self.name} must be {self.rule()}, got {value!r}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(
                f'{self.name} must be a number ({self.rule()}), got {type(value).__name__}')
        if self.kind is int:
            if not isinstance(value, int):
                raise ValueError(
                    f'{self.name} must be an integer ({self.rule()}), got {value!r}')
        else:
            value = float(value)
        ok = math.isfinite(value)
        if ok and self.minimum is not None:
            ok = value > self.minimum if self.min_exclusive else value >= self.minimum
        if ok and self.maximum is not None:
            ok = value <= self.maximum
        if not ok:
            raise ValueError(f'{self.name} must be {self.rule()}, got {value!r}')
        return value


def _positive(name: str, default: float, unit: str, description: str,
              maximum: float | None = None, physical: bool = True) -> Parameter:
    return Parameter(name, default, unit, description, 0.0, maximum, True, physical=physical)


PARAMETERS: tuple[Parameter, ...] = (
    Parameter('medium', 'granular', '', 'Surrounding medium: granular RFT or viscous RFT.',
              choices=MEDIA),
    _positive('amplitude', 0.1, 'm', 'Actuation amplitude y0 of the driven end.', 1e3),
    _positive('frequency', 1.0, 'Hz', 'Actuation frequency f = omega / (2 pi).', 1e4),
    _positive('stiffness', 0.26, 'N*m/rad', 'Torsional spring constant kappa.', 1e9),
    _positive('length', 0.1, 'm', 'Rod length L.', 1e3),
    _positive('radius', 0.005, 'm', 'Rod radius r (slender: r < L).', 1e3),
    _positive('C_S', RATIO * _C_F, 'N/m^2', 'Granular RFT coefficient C_S.', 1e12),
    _positive('C_F', _C_F, 'N/m^2', 'Granular RFT coefficient C_F (C_par = 2 r C_F).', 1e12),
    Parameter('gamma0', GAMMA0, 'rad', 'Granular RFT angle gamma0.',
              0.0, math.pi / 2, True),
    _positive('xi_perp', 2.0, 'N*s/m^2', 'Viscous normal resistance coefficient xi_perp.',
              1e12),
    _positive('drag_ratio', DRAG_RATIO, '', 'Viscous resistance ratio gamma = xi_perp / xi_par.',
              1e6),
    Parameter('initial_angle', 0.0, 'rad', 'Rod angle theta at start and on reset.',
              -math.pi / 2, math.pi / 2),
    _positive('time_step', 1e-3, 's', 'Integration step of simulated time.', 1.0,
              physical=False),
    _positive('publish_rate', 100.0, 'Hz', 'Publishing rate, per second of simulated time.',
              1e5, physical=False),
    Parameter('real_time_factor', 1.0, '',
              'Simulated seconds per wall second; 0 runs as fast as possible.',
              0.0, 1e4, physical=False),
    Parameter('frame_id', 'flapper_base', '',
              'Frame of the published messages: origin at the mean hinge position, '
              'x along the rod rest direction, y along the actuation.', physical=False),
    Parameter('step_count', 1, '', 'Integration steps that one call of ~/step advances.',
              1, 1_000_000, physical=False),
)

BY_NAME: dict[str, Parameter] = {p.name: p for p in PARAMETERS}


@dataclass(frozen=True)
class FlapperConfig:
    """
    The physical parameters of a flapper, in SI units, validated on construction.

    The dimensionless numbers of the paper follow from them: :attr:`b` and :attr:`K`
    (``K_g`` in a granular medium, ``K_v`` in a viscous fluid).
    """

    medium: str = BY_NAME['medium'].default
    amplitude: float = BY_NAME['amplitude'].default
    frequency: float = BY_NAME['frequency'].default
    stiffness: float = BY_NAME['stiffness'].default
    length: float = BY_NAME['length'].default
    radius: float = BY_NAME['radius'].default
    C_S: float = BY_NAME['C_S'].default  # noqa: N815 (the paper's name)
    C_F: float = BY_NAME['C_F'].default  # noqa: N815
    gamma0: float = BY_NAME['gamma0'].default
    xi_perp: float = BY_NAME['xi_perp'].default
    drag_ratio: float = BY_NAME['drag_ratio'].default
    initial_angle: float = BY_NAME['initial_angle'].default

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, BY_NAME[f.name].check(getattr(self, f.name)))
        if self.radius >= self.length:
            raise ValueError(
                f'radius must be < length (a slender rod), got radius={self.radius!r} '
                f'and length={self.length!r}')

    def replace(self, **changes: Any) -> FlapperConfig:
        """Return a validated copy with ``changes`` applied."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def omega(self) -> float:
        """Angular frequency omega [rad/s]."""
        return 2.0 * math.pi * self.frequency

    @property
    def b(self) -> float:
        """Dimensionless amplitude b = y0 / L."""
        return self.amplitude / self.length

    @property
    def c_par(self) -> float:
        """Granular tangential coefficient C_par = 2 r C_F [N/m]."""
        return 2.0 * self.radius * self.C_F

    @property
    def force_scale(self) -> float:
        """Force that a dimensionless force of 1 stands for [N]."""
        if self.medium == 'granular':
            return self.c_par * self.length
        return self.xi_perp * self.length ** 2 * self.omega

    @property
    def torque_scale(self) -> float:
        """Torque that a dimensionless torque of 1 stands for [N*m]."""
        return self.force_scale * self.length

    @property
    def K(self) -> float:  # noqa: N802 (the paper's name)
        """Dimensionless stiffness: K_g = kappa/(C_par L^2), or K_v = kappa/(xi_perp L^3 omega)."""
        return self.stiffness / self.torque_scale

    def with_dimensionless(self, b: float, K: float) -> FlapperConfig:  # noqa: N803
        """Return a copy whose amplitude and stiffness give ``b`` and ``K`` exactly."""
        BY_NAME['amplitude'].check(b * self.length)
        return self.replace(amplitude=b * self.length, stiffness=K * self.torque_scale)


# The fields of FlapperConfig: the physical rows of the table, in its order.
CONFIG_FIELDS: tuple[str, ...] = tuple(p.name for p in PARAMETERS if p.physical)


def default_values() -> dict[str, Any]:
    """Return the default value of every parameter, by name."""
    return {p.name: p.default for p in PARAMETERS}
