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
The option groups that several commands share, each defined once with one set of defaults.

- :func:`add_model_options`: the dimensionless model, ``--medium -b -K --links --ratio
  --gamma0 --drag-ratio --waveform --rtol`` (``flapper thrust`` and ``flapper sweep``); one
  value each, or, for a grid, any number of values and ``START:STOP:COUNT[:log]`` ranges (one
  waveform; ``--links`` takes integers).  ``flapper thrust`` also takes
  ``--stiffness-profile``.
- :func:`add_pool_options`: ``--workers`` and ``--no-progress`` (``flapper sweep`` and
  ``flapper figures``).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, MEDIA, Medium, RATIO
from flapper_ros.core.parameters import MAX_LINKS
from flapper_ros.core.waveform import Waveform, WAVEFORMS
import numpy as np

# The accuracy of F asked for by default: that of flapper_ros.core.thrust.mean_thrust.
RTOL = 1e-6
# Most values one range may span, and most points a grid may hold: checked before anything
# is allocated (a range of 1e9 values asked numpy for 7.45 GiB; a point of a sweep is a few
# hundred bytes and a CSV row, and a million of them are days of computing already).
MAX_VALUES = 1_000_000
MAX_POINTS = 1_000_000


def values(text: str) -> list[float]:
    """
    Parse one value, or ``START:STOP:COUNT`` (evenly spaced) or ``START:STOP:COUNT:log``.

    :raises ConfigurationError: (a ``ValueError``) naming the rule, for anything else.
    """
    parts = text.split(':')
    try:
        if len(parts) == 1:
            return [float(text)]
        if len(parts) in (3, 4) and (len(parts) == 3 or parts[3] in ('lin', 'log')):
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1:
                raise ValueError
            if count > MAX_VALUES:
                raise ConfigurationError(f'a range may span at most {MAX_VALUES} values, got '
                                         f'{count} in {text!r}')
            if len(parts) == 4 and parts[3] == 'log':
                if not (start > 0.0 and stop > 0.0):
                    raise ValueError
                return [float(v) for v in np.geomspace(start, stop, count)]
            return [float(v) for v in np.linspace(start, stop, count)]
    except ConfigurationError:
        raise
    except ValueError:
        pass
    raise ConfigurationError(
        f'a value must be a number or START:STOP:COUNT[:log] (COUNT >= 1, log needs START, '
        f'STOP > 0), got {text!r}')


def _values_type(text: str) -> list[float]:
    try:
        return values(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _profile_type(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'a stiffness profile is numbers separated by commas, got {text!r}') from None


def _waveform_type(text: str) -> Waveform:
    try:
        return Waveform.parse(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_model_options(parser: argparse.ArgumentParser, *, grid: bool = False) -> None:
    """
    Add the model's options to ``parser``.

    Unless given, ``--ratio``, ``--gamma0`` and ``--drag-ratio`` are None, which stands for the
    core's default medium (:mod:`flapper_ros.core.medium`); :func:`model_values` fills them in.

    :param grid: take any number of values for each (``--medium`` included), each value a
        number or a range; then every option holds a flat list.
    """
    group = parser.add_argument_group('model (dimensionless)')
    many: dict[str, Any] = {'nargs': '+', 'type': _values_type, 'metavar': 'VALUE'} if grid \
        else {'type': float}
    stiffness: dict[str, Any] = many if grid else {'type': float, 'nargs': '+'}
    media: dict[str, Any] = {'nargs': '+'} if grid else {}
    group.add_argument('--medium', choices=MEDIA, default=Medium.GRANULAR,
                       **media,
                       help='granular or viscous (default granular)')
    group.add_argument('-b', **many, required=grid, help='dimensionless amplitude b = y0/L')
    group.add_argument('-K', **stiffness, required=grid,
                       help='dimensionless stiffness K_g (granular) or K_v (viscous); for a '
                            "chain the filament's, A/(C_par L^3) or A/(xi_perp omega L^4), "
                            'spring i being N K profile[i]')
    group.add_argument('--links', type=int, nargs='+' if grid else None,
                       default=[1] if grid else 1, metavar='N',
                       help='rigid links of the chain, each on its torsional spring (default '
                            f"1, the paper's flapper; at most {MAX_LINKS}; N > 1: sine drive "
                            'only)')
    if not grid:
        group.add_argument('--stiffness-profile', type=_profile_type, metavar='P0,P1,...',
                           help='relative spring stiffnesses, spring 0 at the driven end (N '
                                'values > 0, default all 1; spring 0 may be 0, a free hinge, '
                                'in a viscous fluid)')
    group.add_argument('--ratio', **many,
                       help=f'granular C_S/C_F (default {RATIO:g}, loosely packed)')
    group.add_argument('--gamma0', **many,
                       help=f'granular gamma0 [rad] (default {GAMMA0:.6g}, '
                            f'{math.degrees(GAMMA0):g} deg)')
    group.add_argument('--drag-ratio', **many,
                       help=f'viscous resistance ratio xi_perp/xi_par (default {DRAG_RATIO:g})')
    group.add_argument('--waveform', type=_waveform_type, default=Waveform(),
                       metavar='|'.join(WAVEFORMS[:2]) + '|tanh:S',
                       help='drive waveform of the driven end: sine (default, the paper), '
                            'triangle (constant-speed strokes), or tanh:S, '
                            'y = b tanh(S sin t)/tanh(S), from the sine (S -> 0) towards a '
                            'square wave (S >> 1)')
    group.add_argument('--rtol', type=float, default=RTOL,
                       help=f'accuracy of F (default {RTOL:g})')


def model_values(args: argparse.Namespace) -> dict[str, list[Any]]:
    """
    Return a grid's axes from options added with ``grid=True``: flat lists, defaults filled in.

    :return: ``{'medium': [...], 'b': [...], 'K': [...], 'links': [...], 'ratio': [...],
        'gamma0': [...], 'drag_ratio': [...]}``.
    :raises ConfigurationError: if the grid would hold more than :data:`MAX_POINTS` points.
    """
    def flat(name: str, default: float | None = None) -> list[Any]:
        given = getattr(args, name)
        if given is None:
            return [default]
        return [v for part in given for v in part]

    media = args.medium if isinstance(args.medium, list) else [args.medium]
    axes = {'medium': [Medium(m) for m in media], 'b': flat('b'), 'K': flat('K'),
            'links': list(args.links), 'ratio': flat('ratio', RATIO),
            'gamma0': flat('gamma0', GAMMA0),
            'drag_ratio': flat('drag_ratio', DRAG_RATIO)}
    size = math.prod(len(axis) for axis in axes.values())
    if size > MAX_POINTS:
        raise ConfigurationError(f'a grid may hold at most {MAX_POINTS} points, these options '
                                 f'span {size}')
    return axes


def add_pool_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--workers`` and ``--no-progress``, for commands that compute on a process pool."""
    group = parser.add_argument_group('computing')
    group.add_argument('--workers', type=int, metavar='N',
                       help='processes (default: every core; 1 computes in this process)')
    group.add_argument('--no-progress', action='store_true', help='no progress bar')


def check_pool_options(args: argparse.Namespace) -> None:
    """
    Check the pool options beyond their type.

    :raises ConfigurationError: if ``--workers`` is below 1.
    """
    if args.workers is not None and args.workers < 1:
        raise ConfigurationError(f'--workers must be >= 1, got {args.workers}')


def positive_seconds(text: str) -> float:
    """Parse a time limit: a finite number of seconds > 0 (argparse's usage error otherwise)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number of seconds: {text!r}') from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'must be finite and > 0 s, got {text!r}')
    return value
