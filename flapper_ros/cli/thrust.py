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
``flapper thrust``: the periodic-steady mean thrust ``F`` for given ``b`` and ``K``.

Dimensionless by default (``-b``, ``-K``, and for granular media ``--ratio`` = C_S/C_F and
``--gamma0``).  Any SI option (length, radius, stiffness, amplitude, frequency, medium
coefficients) switches to a :class:`~flapper_ros.core.parameters.FlapperConfig` built from the
parameter table's defaults and those options; ``b`` and ``K`` then follow from it unless
given, and each row also carries the thrust in newtons.

``--links N`` (``N > 1``, or a ``--stiffness-profile``) computes the chain of N links of
:mod:`flapper_ros.core.chain` instead: ``K`` is then the filament's bending stiffness as that
module defines it (for one link the paper's ``K_g`` or ``K_v``; an SI ``--stiffness`` is read
as ``A / L``), and each row carries the sperm number ``Sp`` (viscous ``K^(-1/4)``, its
granular analogue ``K^(-1/3)``) in place of the rod's amplitude.

Each row may take ``--time-limit`` seconds of CPU time (default :data:`TIME_LIMIT`); one
that runs out ends the command with exit status 1 and says which point it was.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from typing import Iterator

from flapper_ros.cli import options
from flapper_ros.cli.exits import run_command, SUCCESS
from flapper_ros.core import chain
from flapper_ros.core.errors import ConfigurationError, TimeLimitError
from flapper_ros.core.parameters import BY_NAME, FlapperConfig
from flapper_ros.core.stepper import orbit_violation
from flapper_ros.core.thrust import mean_thrust, SolverError

PROG = 'flapper thrust'
# CPU seconds a row may take by default: the one-link core takes well under a second, a
# 10-link granular chain at K = 0.1 about 7 s (rtol 1e-6).
TIME_LIMIT = 60.0

# option -> FlapperConfig field, for the SI options.
SI_OPTIONS = {
    'length': 'length', 'radius': 'radius', 'amplitude': 'amplitude',
    'frequency': 'frequency', 'C_S': 'C_S', 'C_F': 'C_F', 'xi_perp': 'xi_perp',
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description='Mean propulsive force F at periodic steady state (Peng et al., eq. 2.2).')
    options.add_model_options(parser)
    parser.add_argument('--json', action='store_true', help='print a JSON list, one object per K')
    parser.add_argument('--time-limit', type=options.positive_seconds, default=TIME_LIMIT,
                        metavar='SECONDS', help='CPU time a row may take before the command '
                        f'gives up on it (default {TIME_LIMIT:g})')
    si = parser.add_argument_group('SI options (thrust in newtons as well)')
    for option, field in SI_OPTIONS.items():
        p = BY_NAME[field]
        si.add_argument('--' + option.replace('_', '-'), dest=option, type=float,
                        help=f'{p.description} [{p.unit}] (default {p.default:g})')
    si.add_argument('--stiffness', type=float, nargs='+',
                    help='torsional spring constant(s) kappa [N*m/rad], one row each; for a '
                         'chain A/L, spring i being N profile[i] kappa')
    return parser


def _chain(args: argparse.Namespace) -> bool:
    """Whether the command computes a chain rather than the paper's one-link flapper."""
    return args.links != 1 or args.stiffness_profile is not None


def _rows(args: argparse.Namespace) -> list[dict]:
    si_given = {k: getattr(args, k) for k in SI_OPTIONS if getattr(args, k) is not None}
    if args.stiffness is not None and args.K is not None:
        raise ConfigurationError('give either -K or --stiffness, not both')
    si_mode = bool(si_given) or args.stiffness is not None
    medium_kw = {}
    if args.ratio is not None:
        medium_kw['ratio'] = args.ratio
    if args.gamma0 is not None:
        medium_kw['gamma0'] = args.gamma0
    if args.drag_ratio is not None:
        medium_kw['drag_ratio'] = args.drag_ratio
    configs: list[FlapperConfig | None]
    if si_mode:
        fields = dict(si_given, medium=args.medium)
        if 'ratio' in medium_kw:
            fields['C_S'] = medium_kw['ratio'] * fields.get('C_F', BY_NAME['C_F'].default)
        for name in ('gamma0', 'drag_ratio'):
            if name in medium_kw:
                fields[name] = medium_kw[name]
        base = FlapperConfig(**fields)
        if args.b is not None:
            base = base.with_dimensionless(args.b, base.K)
        if args.stiffness is not None:
            built = [base.replace(stiffness=k) for k in args.stiffness]
        elif args.K is not None:
            built = [base.with_dimensionless(base.b, k) for k in args.K]
        else:
            built = [base]
        pairs = [(c.b, c.K) for c in built]
        configs = list(built)
        medium_kw = {'ratio': base.C_S / base.C_F, 'gamma0': base.gamma0,
                     'drag_ratio': base.drag_ratio}
    else:
        if args.b is None or args.K is None:
            raise ConfigurationError(
                'give -b and -K (or SI options such as --amplitude, --stiffness)')
        pairs = [(args.b, k) for k in args.K]
        configs = [None] * len(pairs)
    if args.medium == 'granular':
        medium_kw.pop('drag_ratio', None)
    else:
        medium_kw.pop('ratio', None)
        medium_kw.pop('gamma0', None)
    if _chain(args):
        return _chain_rows(args, pairs, configs, medium_kw)
    rows = []
    for (b, k), config in zip(pairs, configs):
        with _point(args, b, k):
            state = mean_thrust(args.medium, b, k, rtol=args.rtol, waveform=args.waveform,
                                time_limit=args.time_limit, **medium_kw)
        violation = orbit_violation(args.medium, b, k, state.mean_thrust,
                                    state.theta_amplitude, args.waveform.peak_velocity)
        if violation is not None:
            raise SolverError(f'no physical steady state at b = {b:g}, K = {k:g}: {violation}')
        row = {'medium': args.medium, 'waveform': str(args.waveform), 'b': b, 'K': k,
               'mean_thrust': state.mean_thrust,
               'theta_amplitude': state.theta_amplitude, 'error_estimate': state.error}
        _add_si(row, config)
        rows.append(row)
    return rows


def _add_si(row: dict, config: FlapperConfig | None) -> None:
    """Add the SI configuration's numbers to a row (nothing for a dimensionless one)."""
    if config is not None:
        row.update(amplitude=config.amplitude, stiffness=config.stiffness,
                   length=config.length, force_scale=config.force_scale,
                   mean_thrust_newtons=row['mean_thrust'] * config.force_scale)


def _chain_rows(args: argparse.Namespace, pairs: list[tuple[float, float]],
                configs: list[FlapperConfig | None], medium_kw: dict) -> list[dict]:
    """Return the rows of a chain (:func:`flapper_ros.core.chain.chain_mean_thrust`)."""
    if str(args.waveform) != 'sine':
        raise ConfigurationError(
            f'a chain (--links > 1) has the sine drive only, got --waveform {args.waveform}')
    # Every model first: a bad value is reported before anything is computed.
    models = [chain.chain_model(args.medium, b, k, args.links, args.stiffness_profile,
                                **medium_kw) for b, k in pairs]
    rows = []
    for model, config in zip(models, configs):
        with _point(args, model.b, model.K):
            state = chain.chain_mean_thrust(model, rtol=args.rtol, time_limit=args.time_limit)
        profile = args.stiffness_profile or [1.0] * model.links
        row = {'medium': args.medium, 'links': model.links, 'stiffness_profile': profile,
               'b': model.b, 'K': model.K, 'sperm_number': chain.sperm_number(
                   args.medium, model.K),
               'mean_thrust': state.mean_thrust, 'error_estimate': state.error,
               'orbit_start': list(state.orbit_start)}
        _add_si(row, config)
        rows.append(row)
    return rows


@contextlib.contextmanager
def _point(args: argparse.Namespace, b: float, k: float) -> Iterator[None]:
    """Name the point, and the option, in a time limit's error."""
    try:
        yield
    except TimeLimitError as err:
        raise TimeLimitError(f'b = {b:g}, K = {k:g}: {err} (--time-limit '
                             f'{args.time_limit:g})') from None


def _run(args: argparse.Namespace) -> int:
    rows = _rows(args)
    if args.json:
        sys.stdout.write(json.dumps(rows, indent=2) + '\n')
        return SUCCESS
    si = 'mean_thrust_newtons' in rows[0]
    if _chain(args):
        header = f"{'medium':<9} {'links':>5} {'b':>10} {'K':>10} {'Sp':>10} {'F':>13}"
    else:
        header = f"{'medium':<9} {'b':>10} {'K':>10} {'F':>13} {'theta_amp[rad]':>15}"
    print(header + (f" {'F [N]':>13}" if si else ''))
    for r in rows:
        if _chain(args):
            line = (f"{r['medium']:<9} {r['links']:>5} {r['b']:>10.6g} {r['K']:>10.6g} "
                    f"{r['sperm_number']:>10.6g} {r['mean_thrust']:>13.8f}")
        else:
            line = (f"{r['medium']:<9} {r['b']:>10.6g} {r['K']:>10.6g} "
                    f"{r['mean_thrust']:>13.8f} {r['theta_amplitude']:>15.6f}")
        print(line + (f" {r['mean_thrust_newtons']:>13.6g}" if si else ''))
    return SUCCESS


def main(argv: list[str] | None = None) -> int:
    """Run ``flapper thrust``; return the exit status."""
    args = _parser().parse_args(argv)
    return run_command(PROG, lambda: _run(args))


if __name__ == '__main__':
    sys.exit(main())
