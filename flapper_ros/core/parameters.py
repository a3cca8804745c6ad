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

from collections import OrderedDict
from dataclasses import asdict, dataclass, fields, replace
import math
import sys
import threading
from typing import Any, Callable, Generic, Hashable, TypeVar

from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, MEDIA, Medium, RATIO
from flapper_ros.core.waveform import SHAPE_MAX, Waveform, WAVEFORMS

# C_F sets the force scale; C_S follows from the default ratio C_S/C_F.
_C_F = 2000.0
# Largest dimensionless stiffness accepted: the rod then turns by less than 1e-12 rad, a
# rigid rod; the core runs far beyond (to K ~ 1e80) but nothing is gained there.
K_MAX = 1e12
# Most links of a chain, for every user of the chain (the core, the CLI, the sim's
# parameter, the URDF): at N links the chain's discrete bending changes its thrust by
# about 2/N ((1 + 1/N)^2 - 1 at large K, docs/model.md), 1 % at 200, as near the
# continuous filament as the figures read; the continuum itself is core/filament.py.
# Each Newton step solves a dense N x N system, so the cost grows as N^3 beyond.
MAX_LINKS = 200
# The largest factor of a stiffness profile.
PROFILE_MAX = 1e6
# What moves the driven end: the waveform, or commanded samples.
DRIVE_SOURCES = ('waveform', 'command')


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
    max_exclusive: bool = False
    choices: tuple[str, ...] = ()
    # Physical parameters (the chain's shape among them) go into FlapperConfig; the drive's
    # source, the node's clock and presentation stay outside it.
    physical: bool = True
    # Set by the node itself and never changed (RUN_IDENTITY); the rest can be set.
    read_only: bool = False

    @property
    def kind(self) -> type:
        return type(self.default)

    def rule(self) -> str:
        """Say in words which values are allowed."""
        if self.kind is list:
            return f'empty, or a list of numbers each {self._bounds()}'
        if self.choices:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.kind is str:
            return 'a non-empty string'
        if self.kind is bool:
            return 'true or false'
        return self._bounds()

    def _bounds(self) -> str:
        low = '>' if self.min_exclusive else '>='
        high = '<' if self.max_exclusive else '<='
        parts = ['finite']
        if self.minimum is not None:
            parts.append(f'{low} {self.minimum:g}')
        if self.maximum is not None:
            parts.append(f'{high} {self.maximum:g}')
        return ' and '.join(parts)

    def range_error(self, value: Any) -> str:
        """
        Say that ``value`` is out of range, in the words rclpy uses for a declared range.

        rclpy checks the descriptor's ``FloatingPointRange`` itself, before any callback of
        ours, and reports ``Parameter NAME out of range Min: ..., Max: ..., value: ...``; the
        bounds it cannot express (exclusive ones) are reported the same way, so a user sees
        one kind of message whichever check caught the value.
        """
        low = f'{self.minimum}' + (' (exclusive)' if self.min_exclusive else '')
        high = f'{self.maximum}' + (' (exclusive)' if self.max_exclusive else '')
        dot = '.' if self.kind is int else ''  # rclpy's integer message has one, its float not
        return f'Parameter {self.name} out of range{dot} Min: {low}, Max: {high}, value: {value}'

    def check(self, value: Any) -> Any:
        """
        Return ``value`` converted to this parameter's type, or raise ``ValueError``.

        Integers are accepted for floating-point parameters (``ros2 param set ... 2``), and
        in the lists of an array parameter, which is returned as a tuple of floats.
        """
        if self.kind is list:
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) and (
                    not hasattr(value, 'tolist')):
                raise ConfigurationError(f'{self.name} must be {self.rule()}, got {value!r}')
            items = list(value)
            for k, item in enumerate(items):
                if isinstance(item, bool) or not isinstance(item, (int, float)):
                    raise ConfigurationError(f'{self.name} must be {self.rule()}, got {value!r}')
                if not self._within(float(item)):
                    raise ConfigurationError(
                        f'{self.name}[{k}] must be {self._bounds()}, got {item!r} '
                        f'(in {list(value)!r})')
            return tuple(float(item) for item in items)
        if self.kind is str:
            if not isinstance(value, str) or not value or (
                    self.choices and value not in self.choices):
                raise ConfigurationError(f'{self.name} must be {self.rule()}, got {value!r}')
            return value
        if self.kind is bool:
            # No 0/1 for false/true: ROS keeps BOOL and INTEGER apart, and so does the table.
            if not isinstance(value, bool):
                raise ConfigurationError(f'{self.name} must be {self.rule()}, got {value!r}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigurationError(
                f'{self.name} must be a number ({self.rule()}), got {type(value).__name__}')
        if self.kind is int:
            if not isinstance(value, int):
                raise ConfigurationError(
                    f'{self.name} must be an integer ({self.rule()}), got {value!r}')
        else:
            value = float(value)
        if not self._within(value):
            raise ConfigurationError(self.range_error(value))
        return value

    def _within(self, value: float) -> bool:
        ok = math.isfinite(value)
        if ok and self.minimum is not None:
            ok = value > self.minimum if self.min_exclusive else value >= self.minimum
        if ok and self.maximum is not None:
            ok = value < self.maximum if self.max_exclusive else value <= self.maximum
        return ok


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
    # Exclusive at pi/2 as well: the granular model needs 0 < gamma0 < pi/2 (tan, cot).
    Parameter('gamma0', GAMMA0, 'rad', 'Granular RFT angle gamma0.',
              0.0, math.pi / 2, True, True),
    _positive('xi_perp', 2.0, 'N*s/m^2', 'Viscous normal resistance coefficient xi_perp.',
              1e12),
    # Symmetric in decades about a slender rod's 2: at 5e-324 xi_par, and with it the
    # tangential force, overflows.
    Parameter('drag_ratio', DRAG_RATIO, '', 'Viscous resistance ratio gamma = xi_perp / xi_par.',
              1e-6, 1e6),
    Parameter('initial_angle', 0.0, 'rad', 'Rod angle theta at start and on reset.',
              -math.pi / 2, math.pi / 2),
    Parameter('waveform', 'sine', '',
              'Drive waveform of the driven end, y = y0 Y(omega t): sine (the paper), '
              'triangle (constant-speed strokes) or tanh, Y = tanh(S sin)/tanh(S) with '
              'S = waveform_shape.', choices=WAVEFORMS),
    Parameter('waveform_shape', 4.0, '',
              'Shape S of the tanh waveform: 0 is the sine, large S a smoothed square wave; '
              'unused by the others.', 0.0, SHAPE_MAX),
    # The N-link flapper of flapper_ros.core.chain (sine drive only).
    Parameter('links', 1, '',
              'Rigid links: 1 is the rod on one spring (the paper); N > 1 a chain of N links '
              'of length L/N on N springs, spring 0 at the driven end, spring i of '
              'N * stiffness * stiffness_profile[i] (stiffness is then A / L of the filament '
              'of bending stiffness A); sine waveform only.',
              1, MAX_LINKS),
    # A list, as ROS and YAML give arrays (check() returns a tuple, hashable).
    Parameter('stiffness_profile', [], '',
              'Factor of each spring on the uniform one, one per link (spring 0 at the driven '
              'end); empty: uniform.', 0.0, PROFILE_MAX, True),
    # What moves the driven end (flapper_ros.core.commanded for the commands; one link).
    Parameter('drive_source', 'waveform', '',
              'What moves the driven end: waveform (amplitude, frequency, waveform) or command '
              '(the drive joint of sensor_msgs/JointState on ~/joint_commands, within the '
              'travel +-amplitude and the peak velocity of the waveform; one link only).',
              choices=DRIVE_SOURCES, physical=False),
    # Stamps are whole nanoseconds: from 1 us on, rounding each stamp costs < 1e-3 of a step.
    Parameter('time_step', 1e-3, 's', 'Integration step of simulated time.', 1e-6, 1.0,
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
    Parameter('publish_clock', True, '',
              'Publish simulated time on /clock; false leaves /clock to another source '
              '(Gazebo, ros2 bag play --clock).', physical=False),
)

BY_NAME: dict[str, Parameter] = {p.name: p for p in PARAMETERS}

T = TypeVar('T')


class Outcomes(Generic[T]):
    """
    The outcomes of a pure check by its arguments' key, value or ``ValueError``, the last kept.

    A value set with ``ros2 param set`` passes five places that need it checked (the setting
    service's look-ahead, the batch's verdict, rclpy's on-set callback, the settings it
    leads to, and those put in force after it is set): each asks here, and the check runs
    at the first only, and the configuration is built once (issue 21).
    """

    def __init__(self, size: int) -> None:
        self._kept: OrderedDict[Hashable, tuple[bool, Any]] = OrderedDict()
        self._size = size
        self._lock = threading.Lock()

    def get(self, key: Hashable, check: Callable[[], T]) -> T:
        """Return ``check()``'s value, or raise its ``ValueError``, from the first time."""
        outcome: tuple[bool, Any] | None
        with self._lock:
            outcome = self._kept.get(key)
            if outcome is not None:
                self._kept.move_to_end(key)
        if outcome is None:
            try:
                outcome = (True, check())
            except ValueError as err:
                outcome = (False, err)
            self._keep(key, outcome)
        value: Any = outcome[1]
        if not outcome[0]:
            raise value.with_traceback(None)
        result: T = value
        return result

    def keep(self, key: Hashable, value: T) -> None:
        """Keep ``value`` as the outcome of the check of ``key`` (known without running it)."""
        self._keep(key, (True, value))

    def _keep(self, key: Hashable, outcome: tuple[bool, Any]) -> None:
        with self._lock:
            self._kept[key] = outcome
            while len(self._kept) > self._size:
                self._kept.popitem(last=False)


def value_key(value: Any) -> tuple[type, str]:
    """Return a key that tells values apart as a check does: ``True`` from 1, -0.0 from 0.0."""
    return type(value), repr(value)


# Every value of every parameter in force, and as many on their way in.
_CHECKED: Outcomes[Any] = Outcomes(4 * len(PARAMETERS))


def checked(name: str, value: Any) -> Any:
    """
    Return ``BY_NAME[name].check(value)``, checked the first time only (see :class:`Outcomes`).

    :raises KeyError: for a name not in the table.
    :raises ConfigurationError: (a ``ValueError``) as :meth:`Parameter.check`.
    """
    row = BY_NAME[name]
    result = _CHECKED.get((name, *value_key(value)), lambda: row.check(value))
    # A checked value checks as itself (a list comes back a tuple, 2 as 2.0): kept as well,
    # so that FlapperConfig, given the checked value, does not check it again.
    _CHECKED.keep((name, *value_key(result)), result)
    return result


# What tells one run of the sim (one start of the node) from another: read-only parameters
# the node declares at start, outside PARAMETERS (nothing to configure, no default), which
# ~/parameters carries with every set and the diagnostics show.
RUN_ID = 'run_id'
RUN_STARTED = 'run_started'
RUN_IDENTITY: tuple[Parameter, ...] = (
    Parameter(RUN_ID, '', '',
              'Identity of this run of the node: 16 random hexadecimal digits (64 bits), '
              'drawn at start; kept across ~/reset and parameter changes.',
              physical=False, read_only=True),
    Parameter(RUN_STARTED, '', '',
              'Wall-clock time the run started, ISO 8601 in UTC '
              '(2026-12-23T20:38:46.123456Z).', physical=False, read_only=True),
)


@dataclass(frozen=True)
class FlapperConfig:
    """
    The physical parameters of a flapper, in SI units, validated on construction.

    The dimensionless numbers of the paper follow from them: :attr:`b` and :attr:`K`
    (``K_g`` in a granular medium, ``K_v`` in a viscous fluid).  ``links`` and
    ``stiffness_profile`` are the chain's shape (:mod:`flapper_ros.core.chain`; ``stiffness``
    is then ``A / L`` of the filament); one link with a profile is the rod of :attr:`rod`.
    """

    # One line a field, typed for mypy: the table cannot declare them (a dataclass made
    # from it would not type-check), so the same shape repeats, each default the table's.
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
    waveform: str = BY_NAME['waveform'].default
    waveform_shape: float = BY_NAME['waveform_shape'].default
    links: int = BY_NAME['links'].default
    stiffness_profile: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, checked(f.name, getattr(self, f.name)))
        if self.radius >= self.length:
            raise ConfigurationError(
                f'radius must be < length (a slender rod), got radius={self.radius!r} '
                f'and length={self.length!r}')
        self._check_model_domain()
        self._check_chain()

    def _check_chain(self) -> None:
        """Check the chain's shape against the rest, and build :attr:`rod` once."""
        links, profile = self.links, self.stiffness_profile
        if profile and len(profile) != links:
            raise ConfigurationError(
                f'stiffness_profile needs one factor per link, {links} for links = {links} '
                f'(or none: uniform springs), got {len(profile)}: {list(profile)!r}')
        if links == 1:
            # Not a field: derived, so equality and hashing stay the fields'.
            object.__setattr__(self, '_rod', self._scaled_rod() if profile else self)
            return
        if self.waveform != 'sine':
            raise ConfigurationError(
                f'links > 1 needs waveform sine (the chain core drives no other), '
                f'got links={links} and waveform={self.waveform!r}')
        stiffest = self.K * links * max(profile, default=1.0)
        if stiffest > K_MAX:
            k_name = Medium(self.medium).k_name
            raise ConfigurationError(f'the stiffest joint, links * {k_name} * stiffness_profile = '
                                     f'{stiffest:.6g}, must be <= {K_MAX:g}')

    def _scaled_rod(self) -> FlapperConfig:
        stiffness = self.stiffness * self.stiffness_profile[0]
        try:
            return replace(self, stiffness=stiffness, stiffness_profile=())
        except ValueError as err:
            raise ConfigurationError(f'stiffness * stiffness_profile[0] = {stiffness:g} '
                                     f'N*m/rad: {err}') from None

    @property
    def rod(self) -> FlapperConfig:
        """
        Return the one-link flapper with its spring scaled by the profile, if it has one.

        Built and validated once, on construction; a chain (``links > 1``) has none.

        :raises ConfigurationError: for a chain.
        """
        if self.links != 1:
            raise ConfigurationError(f'a chain of {self.links} links is no one-link rod')
        rod: FlapperConfig = self.__dict__['_rod']
        return rod

    def _check_model_domain(self) -> None:
        """
        Check that the dimensionless model the core builds from these values is defined.

        Each value lies in its own range, yet their products and quotients can still leave
        the floats (``C_F = 1e-320`` makes ``C_par L^2`` underflow and ``K_g`` divide by 0):
        the scales and ``b``, ``K`` (and ``C_S/C_F``) must be finite and, where they divide,
        normal floats, or the core would raise or publish garbage later.
        """
        granular = self.medium == 'granular'
        uses = 'radius, C_F or length' if granular else 'xi_perp, length or frequency'
        tiny = sys.float_info.min
        scale = (2.0 * self.radius * self.C_F * self.length if granular
                 else self.xi_perp * self.length ** 2 * self.omega)
        for name, value, unit in (('force scale', scale, 'N'),
                                  ('torque scale', scale * self.length, 'N*m')):
            if not (math.isfinite(value) and value >= tiny):
                raise ConfigurationError(
                    f'the {name} of the {self.medium} model is {value!r} {unit}, '
                    f'outside the normal floats: change {uses}')
        k_name = Medium(self.medium).k_name
        stiffness = self.stiffness / (scale * self.length)
        if not (math.isfinite(stiffness) and stiffness >= tiny):
            raise ConfigurationError(
                f'{k_name} = stiffness / torque scale is {stiffness!r}, outside '
                f'the normal floats: change stiffness or {uses}')
        if stiffness > K_MAX:
            raise ConfigurationError(
                f'{k_name} = stiffness / torque scale must be <= {K_MAX:g} (a '
                f'rigid rod beyond), got {stiffness:.6g}: change stiffness or '
                f'{uses}')
        if not math.isfinite(self.amplitude / self.length):
            raise ConfigurationError(
                'b = amplitude / length is not finite: change amplitude or length')
        if granular and not math.isfinite(self.C_S / self.C_F):
            raise ConfigurationError(f'C_S / C_F is not finite ({self.C_S!r} / {self.C_F!r}): '
                                     'change C_S or C_F')

    def replace(self, **changes: Any) -> FlapperConfig:
        """Return a validated copy with ``changes`` applied."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def drive(self) -> Waveform:
        """Return the drive waveform (``waveform_shape`` applies to ``tanh`` only)."""
        return Waveform(self.waveform, self.waveform_shape if self.waveform == 'tanh' else 0.0)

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
# Among them, the chain's shape (flapper_ros.core.chain), absent from bags before the chain.
CHAIN_FIELDS: tuple[str, ...] = ('links', 'stiffness_profile')
# With what moves the driven end, every parameter the motion depends on.
DRIVE_FIELDS: tuple[str, ...] = ('drive_source',)
MODEL_FIELDS: tuple[str, ...] = CONFIG_FIELDS + DRIVE_FIELDS


def default_values() -> dict[str, Any]:
    """Return the default value of every parameter, by name."""
    return {p.name: p.default for p in PARAMETERS}


# The README's range column: the cases of Parameter.rule, in interval notation, not words
# (kept apart so that the descriptors' text and the table's format can change alone).
def _range(row: Parameter) -> str:
    if row.kind is list:
        return f'each in ({row.minimum:g}, {row.maximum:g}]'
    if row.choices:
        return ', '.join(f'`{c}`' for c in row.choices)
    if row.kind is str:
        return 'non-empty'
    if row.kind is bool:
        return '`true`, `false`'
    low = '(' if row.min_exclusive else '['
    high = ')' if row.max_exclusive else ']'
    if row.kind is int:
        return f'{low}{row.minimum}, {row.maximum}{high}'
    return f'{low}{row.minimum:g}, {row.maximum:g}{high}'


def _default(row: Parameter) -> str:
    if row.kind is list:
        return f'`{list(row.default)}`'
    if row.kind is bool:
        return f'`{str(row.default).lower()}`'
    if row.kind is float:
        # With its decimal point, as the YAML files write it: ROS types 1 and 1.0 apart.
        text = f'{row.default:.6g}'
        return f'`{text}`' if '.' in text or 'e' in text else f'`{text}.0`'
    return f'`{row.default}`'


# Parameter types as `ros2 param describe` names them.
ROS_TYPES = {bool: 'bool', int: 'integer', float: 'double', str: 'string',
             list: 'double array'}


def markdown_table() -> str:
    """
    Return the table as the README shows it: one Markdown row per parameter.

    ``python -m flapper_ros.core.parameters`` prints it; a test keeps the README equal to it.
    """
    lines = ['| parameter | type | unit | default | range | description |',
             '|---|---|---|---|---|---|']
    for row in PARAMETERS:
        unit = row.unit.replace('*', r'\*') if row.unit else '-'
        lines.append(f'| `{row.name}` | {ROS_TYPES[row.kind]} | {unit} | {_default(row)} | '
                     f'{_range(row)} | {row.description} |')
    return '\n'.join(lines) + '\n'


def identity_table() -> str:
    """
    Return the README's table of the read-only run identity (:data:`RUN_IDENTITY`).

    ``python -m flapper_ros.core.parameters`` prints it after the parameter table.
    """
    lines = ['| parameter | type | description |', '|---|---|---|']
    for row in RUN_IDENTITY:
        lines.append(f'| `{row.name}` | {ROS_TYPES[row.kind]}, read-only | {row.description} |')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(markdown_table(), end='')
    print()
    print(identity_table(), end='')
