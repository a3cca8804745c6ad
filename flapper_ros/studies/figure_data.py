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
The numbers of the paper's figures (2 to 7): grids, the pool's tasks, tables and key numbers.

Each ``*_tables`` function turns computed results into the figure's tables, ``{CSV name:
(columns, rows)}``, and its key numbers; :mod:`flapper_ros.studies.figure_plots` draws a
figure from those tables alone, as read back from the CSV files, so a PNG shows what its CSV
holds.  Every table has an ``rtol`` column: the accuracy asked of its ``F`` (see
:class:`Sizes` for why each is enough).  The driver is :mod:`flapper_ros.studies.figures`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
import io
import math
import os
from pathlib import Path
from typing import Any, Sequence

from flapper_ros.core import asymptotics
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper
from flapper_ros.core.stroke import waveform_thrusts
from flapper_ros.core.thrust import half_period, make_model, mean_thrust, uniform_steps
from flapper_ros.core.waveform import SHAPE_MAX, Waveform
from flapper_ros.system.files import write_output
import numpy as np
from scipy.optimize import minimize_scalar

B_PAPER = 1.0
INSET_K = (0.1, 1.3, 10.0)
FIG3B_K = (0.1, 0.5, 1.3, 5.0, 10.0)
THETA_K = 10.0
LARGE_B = 10.0
# Fig. 7: the waveforms drawn, and the tanh shapes searched for the best one.
WAVEFORM_CURVES = (Waveform('sine'), Waveform('triangle'), Waveform('tanh', 2.0),
                   Waveform('tanh', 8.0), Waveform('tanh', SHAPE_MAX))
SHAPES = (0.0, *(float(s) for s in np.geomspace(0.25, SHAPE_MAX, 24)))
# Rows of a table: what a CSV holds, one tuple per line.
Table = tuple[Sequence[str], Sequence[Sequence[Any]]]


@dataclass(frozen=True)
class Sizes:
    """
    Grid sizes and accuracy: the paper's figures, or a quick look for tests.

    Why each ``rtol`` is enough: a curve's axes are about 450 px tall at 150 dpi and span
    about twice the curve's largest ``F``, so an error of ``rtol F`` is ``rtol x 225`` px at
    most: 0.02 to 0.05 px at ``rtol = 1e-4`` (figs. 2, 3, 5 and 7, whose stroke tables cost
    a quarter more than at ``1e-3``); the map's colours step by 1/256 of ``F_max``, and
    ``map_rtol = 1e-3`` is a quarter of a step.  The located maxima are key numbers, printed
    to 6 digits: ``max_rtol``.  The links figure's panels are about 480 px tall for 1.15
    times the largest ``F``: 0.4 px at ``links_rtol = 1e-3``, where a soft granular chain of
    20 links costs half its time at ``1e-4`` (and its error estimate, in ``links.csv``, is
    about a quarter of ``rtol``).  Fig. 4's ``theta(t)`` at 1000 steps a period is within
    8e-5 rad of 4000 steps (granular; viscous 2e-6): 0.1 px on its 0.42 rad of axis.
    """

    rtol: float
    map_rtol: float
    wave_rtol: float
    links_rtol: float
    k_points: int  # per decade, fig. 2, 3a, 5
    b_points: int  # fig. 3b
    map_points: int  # each axis of fig. 6
    theta_steps: int  # steps per period, fig. 4
    inset_steps: int  # steps per period, fig. 3a insets
    xatol: float  # of log K, located maxima
    max_rtol: float  # of F, located maxima

    @classmethod
    def of(cls, quick: bool) -> Sizes:
        if quick:
            return cls(1e-3, 1e-3, 1e-3, 1e-3, 4, 12, 16, 400, 256, 1e-3, 1e-6)
        return cls(1e-4, 1e-3, 1e-4, 1e-3, 16, 60, 100, 1000, 2048, 1e-4, 1e-7)


def log_grid(lo: float, hi: float, per_decade: int, anchors: Sequence[float] = ()
             ) -> list[float]:
    """Return ``10^(k / per_decade)`` from ``lo`` to ``hi``, with exact ``anchors`` added."""
    k = np.arange(math.floor(math.log10(lo) * per_decade),
                  math.ceil(math.log10(hi) * per_decade) + 1)
    values = {float(v) for v in 10.0 ** (k / per_decade) if lo * (1 - 1e-9) <= v <= hi * 1.0001}
    return sorted(values | {float(a) for a in anchors})


@dataclass(frozen=True)
class Grids:
    """The grids of the paper's figures for one :class:`Sizes`."""

    k_viscous: list[float]
    k_inset: list[float]
    k_granular: list[float]
    b_fig3: list[float]
    b_map: list[float]
    k_map: list[float]
    k_waves: list[float]

    @classmethod
    def of(cls, sizes: Sizes) -> Grids:
        # Denser around the peaks (K_g 0.4 to 5), so that no maximum is angular.
        per_decade = max(4, sizes.k_points)
        k_waves = sorted(set(log_grid(0.05, 20.0, per_decade, INSET_K))
                         | set(log_grid(0.4, 5.0, max(12, 2 * per_decade))))
        # Evenly spaced, and denser at small b where F(b) rises steeply for stiff springs.
        b_fig3 = sorted({float(v) for v in np.linspace(0.0, 10.0, sizes.b_points + 1)[1:]}
                        | {float(v) for v in np.geomspace(0.01, 1.0, sizes.b_points // 3)})
        return cls(
            k_viscous=log_grid(0.01, 100.0, sizes.k_points, (0.01, 10.0)),
            k_inset=sorted([float(v) for v in np.linspace(0.0, 0.1, 11)[1:]] + [0.005, 0.0025]),
            k_granular=log_grid(0.05, 20.0, sizes.k_points, INSET_K), b_fig3=b_fig3,
            b_map=[float(v) for v in np.geomspace(0.1, 100.0, sizes.map_points)],
            k_map=[float(v) for v in np.geomspace(0.05, 20.0, sizes.map_points)],
            k_waves=k_waves)


# --- tasks that run on the pool ------------------------------------------------------------

def periodic_theta(K: float, b: float, rtol: float, steps: int  # noqa: N803
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``theta(t)`` over one period ``t`` in ``[0, 2 pi]`` at the granular periodic orbit.

    The orbit's angle at the turning point ``t = -pi/2`` from :func:`mean_thrust`, one stroke
    traced from it with ``steps / 2`` steps, the other by the symmetry ``theta(t + pi) =
    -theta(t)``.
    """
    state = mean_thrust('granular', b, K, rtol=rtol)
    model = make_model('granular', b, K)
    trace: list[tuple[float, float]] = [(-0.5 * math.pi, state.theta_amplitude)]
    half_period(model, state.theta_amplitude, uniform_steps(steps // 2), forces=False,
                trace=trace)
    t, theta = np.array(trace).T
    t = np.concatenate((t, t[1:] + math.pi))
    theta = np.concatenate((theta, -theta[1:]))
    t = np.mod(t, 2.0 * math.pi)
    order = np.argsort(t, kind='stable')
    return t[order], theta[order]


def theta_from_rest(medium: str, b: float, K: float, periods: float,  # noqa: N803
                    steps_per_period: int) -> tuple[np.ndarray, np.ndarray]:
    """Return ``theta(t)`` from ``theta(0) = 0`` by the node's :class:`Stepper` (``omega = 1``)."""
    config = FlapperConfig(medium=medium, frequency=0.5 / math.pi).with_dimensionless(b, K)
    stepper = Stepper(config)
    dt = 2.0 * math.pi / steps_per_period
    n = int(round(periods * steps_per_period))
    t, theta = np.empty(n + 1), np.empty(n + 1)
    t[0], theta[0] = 0.0, stepper.theta
    for i in range(1, n + 1):
        stepper.step(dt)
        t[i], theta[i] = stepper.time, stepper.theta
    return t, theta


def locate_maximum(medium: str, b: float, bounds: tuple[float, float], rtol: float,
                   xatol: float) -> tuple[float, float]:
    """Return ``(K*, F*)``, the maximum of ``F(K)`` at fixed ``b`` within ``bounds``."""
    result = minimize_scalar(
        lambda x: -mean_thrust(medium, b, math.exp(x), rtol=rtol).mean_thrust,
        bounds=(math.log(bounds[0]), math.log(bounds[1])), method='bounded',
        options={'xatol': xatol})
    return math.exp(result.x), -result.fun


def square_wave_thrust(K: float, b: float, rtol: float) -> float:  # noqa: N803
    """
    Return the granular ``F`` of the square wave, the tanh family's limit as ``S`` grows.

    The driven end rests at one end of its stroke and then at the other, half a period
    each, on the orbit every waveform shares: ``F`` is the mean of the thrust densities
    ``-F_x`` at its two ends, ``phi = +-phi0`` (the orbit's amplitude from
    :func:`mean_thrust`).
    """
    model = make_model('granular', b, K)
    phi0 = mean_thrust('granular', b, K, rtol=rtol).theta_amplitude
    return 0.5 * sum(-model.forces(0.0, phi, model.solve(0.0, phi)[0], 1.0)[0]
                     for phi in (phi0, -phi0))


def waveform_rows(k_grid: Sequence[float], rtol: float) -> list[tuple[float, ...]]:
    """
    Return the granular thrust at ``b = 1`` per ``K_g`` for the waveforms of fig. 7.

    One row per ``K_g``: ``K_g``, the thrust of each of :data:`WAVEFORM_CURVES`, then of each
    tanh shape in :data:`SHAPES`, then the square wave's (:func:`square_wave_thrust`); one
    stroke table per ``K_g`` (a task for the pool).
    """
    waves = list(WAVEFORM_CURVES) + [Waveform('tanh', s) for s in SHAPES]
    return [(k, *waveform_thrusts(k, B_PAPER, waves, rtol=rtol),
             square_wave_thrust(k, B_PAPER, 0.1 * rtol)) for k in k_grid]


# --- tables --------------------------------------------------------------------------------

def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Write a table whole (see :func:`~flapper_ros.system.files.write_output`)."""
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(columns)
    writer.writerows(rows)
    write_output(path, text.getvalue().encode())


def read_csv(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Read a CSV written here; numbers as floats, anything else as it is."""
    def value(text: str) -> Any:
        try:
            return float(text)
        except ValueError:
            return text

    with open(path, newline='') as f:
        return [{k: value(v) for k, v in row.items()} for row in csv.DictReader(f)]


class KeyNumbers:
    """The figures' key numbers with the paper's values, printed as they come."""

    def __init__(self, echo: bool = True) -> None:
        self.rows: list[tuple[str, float, str, str]] = []
        self.echo = echo

    def add(self, name: str, value: float, paper: str = '', note: str = '') -> None:
        self.rows.append((name, float(value), paper, note))
        if self.echo:
            paper_text = f'   (paper: {paper})' if paper else ''
            print(f'  {name:<34} {value:>12.6g}{paper_text}{"   " + note if note else ""}')

    def write(self, path: Path) -> None:
        write_csv(path, ('name', 'value', 'paper', 'note'), self.rows)

    def __getitem__(self, name: str) -> float:
        return next(v for n, v, _, _ in self.rows if n == name)

    def values(self) -> dict[str, float]:
        """Return ``{name: value}``."""
        return {n: v for n, v, _, _ in self.rows}


def ridge(b_values: np.ndarray, k_values: np.ndarray, f: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``K*(b)`` and ``F*(b)``: the maximum over ``K`` of each row ``f[i, :]``.

    The grid's best point and a parabola in ``log K`` through it and its two neighbours.
    """
    x = np.log(k_values)
    k_star, f_star = np.empty(len(b_values)), np.empty(len(b_values))
    for i, row in enumerate(f):
        if np.isnan(row).all():
            k_star[i] = f_star[i] = math.nan
            continue
        j = int(np.clip(np.nanargmax(row), 1, len(x) - 2))
        xs, ys = x[j - 1:j + 2], row[j - 1:j + 2]
        a, bb, c = np.polyfit(xs - xs[1], ys, 2)
        shift = -bb / (2.0 * a) if a < 0.0 else 0.0
        shift = float(np.clip(shift, xs[0] - xs[1], xs[2] - xs[1]))
        k_star[i] = math.exp(xs[1] + shift)
        f_star[i] = a * shift * shift + bb * shift + c
    return k_star, f_star


def curve_optimum(k: np.ndarray, f: np.ndarray) -> tuple[float, float, bool]:
    """
    Return ``(K*, F*, located)``: the maximum of a sampled ``F(K)`` (NaN gaps allowed).

    A parabola in ``log K`` through the best point and its neighbours (:func:`ridge`);
    beside a gap or at an end of the curve the best point itself, not ``located``.
    """
    if np.isnan(f).all():
        return math.nan, math.nan, False
    j = int(np.nanargmax(f))
    if not (0 < j < len(f) - 1 and np.isfinite(f[j - 1:j + 2]).all()):
        return float(k[j]), float(f[j]), False
    k_star, f_star = ridge(np.array([0.0]), k[j - 1:j + 2], f[None, j - 1:j + 2])
    return float(k_star[0]), float(f_star[0]), True


def _thrusts(rows: list[dict[str, Any]], medium: str, b: float | None = None,
             K: float | None = None) -> list[dict[str, Any]]:  # noqa: N803
    picked = {(r['b'], r['K']): r for r in rows if r['medium'] == medium
              and (b is None or r['b'] == b) and (K is None or r['K'] == K)}
    return [picked[key] for key in sorted(picked)]


def steady_keys(keys: KeyNumbers) -> None:
    """Add the steady (large-``b``) limit's optimum, from its closed forms (figs. 5, 6)."""
    keys.add('steady limit F_max', asymptotics.steady_max_thrust(), '1.427')
    keys.add('steady limit Theta_opt [deg]', math.degrees(asymptotics.steady_optimum_angle()),
             '64')
    keys.add('steady limit K_opt', asymptotics.steady_optimum_stiffness(), '0.91')


def viscous_tables(rows: list[dict[str, Any]], grids: Grids, best: tuple[float, float],
                   keys: KeyNumbers) -> dict[str, Table]:
    """Fig. 2: ``F(K_v)`` with both asymptotes; ``panel`` says where a row is drawn."""
    b = B_PAPER
    slope = asymptotics.viscous_small_k_thrust(b, 1.0)  # F is linear in K_v to this order
    main, inset = set(grids.k_viscous), set(grids.k_inset)
    table = []
    for r in _thrusts(rows, 'viscous', b):
        k = r['K']
        panel = '+'.join(p for p, ks in (('main', main), ('inset', inset)) if k in ks)
        table.append((k, r['mean_thrust'], asymptotics.viscous_large_k_thrust(b, k),
                      slope * k, panel, r['method'], r['rtol']))
    by_k = {row[0]: row for row in table}
    nan = (math.nan,) * 4
    keys.add('viscous F(K_v=10) / large-K asym',
             by_k.get(10.0, nan)[1] / by_k.get(10.0, nan)[2], '~1 (matches)')
    keys.add('viscous F(K_v=0.01) / small-K asym',
             by_k.get(0.01, nan)[1] / by_k.get(0.01, nan)[3], '~1 (matches)')
    keys.add('viscous b=1 optimum K_v', best[0], '', 'small-b limit: 1/3')
    keys.add('viscous b=1 max F', best[1])
    return {'fig2_viscous': (('K_v', 'F_numerical', 'F_large_K', 'F_small_K', 'panel',
                              'method', 'rtol'), table)}


def plateau_fraction(theta: np.ndarray) -> float:
    """Fraction of a period (uniform samples) with ``|theta|`` within 5 % of its maximum."""
    return float(np.mean(np.abs(theta) >= 0.95 * np.abs(theta).max()))


def granular_tables(rows: list[dict[str, Any]], grids: Grids,
                    insets: dict[float, tuple[np.ndarray, np.ndarray]],
                    best: tuple[float, float], keys: KeyNumbers) -> dict[str, Table]:
    """Fig. 3: (a) ``F(K_g)`` at ``b = 1`` and ``theta(t)`` insets; (b) ``F(b)`` per ``K_g``."""
    k_grid, b_grid = set(grids.k_granular), set(grids.b_fig3)
    a_rows = [(r['K'], r['mean_thrust'], r['theta_amplitude'], r['method'], r['rtol'])
              for r in _thrusts(rows, 'granular', B_PAPER) if r['K'] in k_grid]
    b_table = [(k_b, r['b'], r['mean_thrust'], r['theta_amplitude'],
                asymptotics.steady_thrust(k_b), r['method'], r['rtol'])
               for k_b in FIG3B_K for r in _thrusts(rows, 'granular', K=k_b)
               if r['b'] in b_grid]
    for kk in INSET_K:
        t, theta = insets[kk]
        keys.add(f'theta plateau fraction K_g={kk:g}', plateau_fraction(
            np.interp(np.linspace(0, 2 * math.pi, 2000, endpoint=False), t, theta)),
            'smooth at 0.1, square-like at 10')
    keys.add('granular b=1 optimum K_g', best[0], '~1.3')
    keys.add('granular b=1 max F', best[1], '~0.85')
    for kk in FIG3B_K:
        pts = sorted((row[1], row[2]) for row in b_table if row[0] == kk)
        keys.add(f'granular F(b={pts[-1][0]:g}) K_g={kk:g}', pts[-1][1], '',
                 f'steady limit {asymptotics.steady_thrust(kk):.4f}')
    return {
        'fig3a_granular_K': (('K_g', 'F', 'theta_amplitude', 'method', 'rtol'), a_rows),
        'fig3b_granular_b': (('K_g', 'b', 'F', 'theta_amplitude', 'F_steady', 'method',
                              'rtol'), b_table),
        'fig3a_insets_theta': (('K_g', 't', 'theta'), [
            (k, t, th) for k, (ts, ths) in insets.items() for t, th in zip(ts, ths)]),
    }


def theta_tables(series: dict[str, tuple[np.ndarray, np.ndarray]], keys: KeyNumbers
                 ) -> dict[str, Table]:
    """Fig. 4: ``theta(t)`` from rest against the leading order, both media."""
    b, k = B_PAPER, THETA_K
    tg, thg = series['granular']
    tv, thv = series['viscous']
    asym_g = asymptotics.granular_large_k_theta1(tg) / k
    asym_v = -0.5 * b * np.cos(tv) / k  # theta1 / K_v (eq. 3.3), the leading order
    # Second period only: the transient from theta(0) = 0 has died out.
    late = tg >= 2.0 * math.pi
    stroke_mid = late & (np.abs(np.cos(tg)) > 0.5)
    keys.add('granular K=10 plateau theta / theta1', float(np.median(
        thg[stroke_mid] / asym_g[stroke_mid])), '', 'away from the turning points')
    late = tv >= 2.0 * math.pi
    keys.add('viscous K=10 max|theta - theta1/K|', float(np.max(np.abs(thv - asym_v)[late])),
             '', f'amplitude theta1/K = {b / (2 * k):g}')
    return {'fig4_theta': (('medium', 't', 'theta_numerical', 'theta_leading_order'),
                           [('granular', *v) for v in zip(tg, thg, asym_g)]
                           + [('viscous', *v) for v in zip(tv, thv, asym_v)])}


def large_b_tables(rows: list[dict[str, Any]], grids: Grids, best: tuple[float, float],
                   keys: KeyNumbers) -> dict[str, Table]:
    """Fig. 5: ``F(K_g)`` at ``b = 10`` with the steady limit and the large-``K_g`` asymptote."""
    picked = [r for r in _thrusts(rows, 'granular', LARGE_B) if r['K'] in set(grids.k_granular)]
    k = np.array([r['K'] for r in picked])
    f = np.array([r['mean_thrust'] for r in picked])
    steady = np.array([asymptotics.steady_thrust(x) for x in k])
    f1 = asymptotics.granular_large_k_f1()
    fine = np.geomspace(k[0], k[-1], 400)
    middle = (k >= 0.3) & (k <= 10.0)
    keys.add('b=10 min F/F_steady, K_g in [0.3,10]', float(np.min(f[middle] / steady[middle])),
             '< 1, close')
    keys.add('b=10 max F/F_steady, K_g in [0.3,10]', float(np.max(f[middle] / steady[middle])),
             '< 1 (below the limit)')
    keys.add('granular b=10 optimum K_g', best[0])
    keys.add('granular b=10 max F', best[1], '', 'close to F_max')
    return {
        'fig5_large_b': (('K_g', 'F_numerical', 'F_steady', 'F_large_K', 'method', 'rtol'),
                         [(r['K'], r['mean_thrust'], s, f1 / r['K'], r['method'], r['rtol'])
                          for r, s in zip(picked, steady)]),
        # The limits as drawn: closed forms on a fine grid.
        'fig5_limits': (('K_g', 'F_steady', 'F_large_K'),
                        [(x, asymptotics.steady_thrust(x), f1 / x) for x in fine]),
    }


def map_tables(rows: list[dict[str, Any]], grids: Grids, keys: KeyNumbers
               ) -> dict[str, Table]:
    """Fig. 6: ``F`` over ``(b, K_g)`` and its ridge ``K_g*(b)``."""
    lookup = {(r['b'], r['K']): (r['mean_thrust'], r['rtol']) for r in rows
              if r['medium'] == 'granular'}
    b, k = np.array(grids.b_map), np.array(grids.k_map)
    f = np.array([[lookup.get((bb, kk), (math.nan,))[0] for kk in k] for bb in b])
    rtol = max((v[1] for v in lookup.values()), default=math.nan)
    k_star, f_star = ridge(b, k, f)
    f_max = asymptotics.steady_max_thrust()
    for target in (1.0, 10.0, float(b[-1])):
        i = int(np.argmin(np.abs(np.log(b / target))))
        keys.add(f'map ridge K_g*(b={b[i]:.3g})', k_star[i], '~1.3' if target == 1.0 else '',
                 f'F* = {f_star[i]:.4f}')
    keys.add('map ridge F*(b) / F_max at largest b', f_star[-1] / f_max, '', '-> 1 as b grows')
    return {'fig6_map': (('b', 'K_g', 'F', 'rtol'), [(bb, kk, f[i, j], rtol) for i, bb in
                                                     enumerate(b) for j, kk in enumerate(k)]),
            'fig6_ridge': (('b', 'K_g_optimum', 'F_optimum'), list(zip(b, k_star, f_star)))}


def waveform_tables(rows: list[tuple[float, ...]], rtol: float, keys: KeyNumbers
                    ) -> dict[str, Table]:
    """
    Fig. 7: ``F(K_g)`` per waveform with each curve's located optimum, and ``F(S)``.

    ``best_at_range_end``: the largest ``F`` of the shapes is at ``S = SHAPE_MAX``, so it is
    not an optimum; ``F_square`` is the bound it tends to as ``S`` grows, the square wave's.
    """
    data = np.array(rows)
    k = data[:, 0]
    curves = data[:, 1:1 + len(WAVEFORM_CURVES)]
    shapes = data[:, 1 + len(WAVEFORM_CURVES):-1]
    square = data[:, -1]
    best = np.argmax(shapes, axis=1)
    best_shape = np.array(SHAPES)[best]
    best_f = shapes[np.arange(len(k)), best]
    sine = curves[:, 0]
    names = [str(w) for w in WAVEFORM_CURVES]
    optima = []
    for j, name in enumerate(names):
        k_star, f_star, located = curve_optimum(k, curves[:, j])
        optima.append((name, k_star, f_star, int(located)))
        keys.add(f'waveform {name}: max F (b=1)', f_star, '0.85 (sine)' if j == 0 else '',
                 f'at K_g = {k_star:.3g}' + ('' if located else ', the grid point'))
    i = int(np.argmin(np.abs(np.log(k / 1.3))))
    keys.add(f'triangle / sine at K_g={k[i]:.3g}', curves[i, 1] / sine[i])
    keys.add(f'best tanh shape at K_g={k[i]:.3g}', best_shape[i], '',
             f'F = {best_f[i]:.4f}, {best_f[i] / sine[i]:.3f} x sine'
             + ('; the range end: F still rising' if best[i] == len(SHAPES) - 1 else ''))
    keys.add(f'square wave / sine at K_g={k[i]:.3g}', square[i] / sine[i], '',
             'the bound of the tanh shapes as S grows')
    keys.add('best tanh shape, smallest over K_g', float(best_shape.min()), '',
             f'at K_g = {k[int(np.argmin(best_shape))]:.3g}; {SHAPE_MAX:g} = the range end')
    keys.add('triangle beats sine from K_g', float(k[np.argmax(curves[:, 1] > sine)])
             if np.any(curves[:, 1] > sine) else math.nan)
    return {
        'fig7_waveforms': (('K_g', *(f'F_{n}' for n in names), 'best_tanh_shape', 'F_best',
                            'best_at_range_end', 'F_square', 'rtol'),
                           [(kk, *c, bs, bf, int(bs == SHAPE_MAX), sq, rtol)
                            for kk, c, bs, bf, sq in zip(k, curves, best_shape, best_f,
                                                         square)]),
        'fig7_shapes': (('K_g', 'S', 'F'), [(kk, s, f) for kk, row in zip(k, shapes)
                                            for s, f in zip(SHAPES, row)]),
        'fig7_optima': (('waveform', 'K_g_optimum', 'F_optimum', 'located'), optima),
    }
