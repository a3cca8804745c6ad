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
Every figure of Peng et al. from the core, as PNG plus the numbers as CSV.

- ``fig2_viscous``: viscous ``F(K_v)`` at ``b = 1``, numerical and both asymptotes, with the
  small-``K_v`` inset;
- ``fig3_granular``: (a) granular ``F(K_g)`` at ``b = 1`` with ``theta(t)`` insets at ``K_g =
  0.1, 1.3, 10``; (b) ``F(b)`` for several ``K_g``;
- ``fig4_theta``: ``theta(t)`` from ``theta(0) = 0``, numerical against leading order, granular
  ``K_g = 10`` and viscous ``K_v = 10``, ``b = 1``;
- ``fig5_large_b``: ``F(K_g)`` at ``b = 10`` against the steady (large-``b``) limit and the
  large-``K_g`` asymptote;
- ``fig6_map`` (not in the paper): ``F`` over the ``(b, K_g)`` plane with the optimum ridge
  ``K_g*(b)`` and the steady-limit optimum ``K_opt``;
- ``fig7_waveforms`` (not in the paper): granular ``F(K_g)`` at ``b = 1`` for the drive
  waveforms of :mod:`flapper_ros.core.waveform` (sine, triangle, tanh shapes), and the best
  tanh shape at each ``K_g`` with its gain over the sine, by the stroke method;
- ``links`` (not in the paper, made on request: ``figures=('links',)``): mean thrust against
  the filament stiffness ``K`` for chains of N links (:mod:`flapper_ros.core.chain`) in both
  media at ``b = 1``, with the rigid-chain limit and, in viscous fluid, the continuous
  filament's linear theory (:mod:`flapper_ros.core.filament`); numbers by :func:`links_data`.

All thrust points go through one :func:`flapper_ros.studies.sweep.sweep` on a process pool, which
also runs the time series and the located maxima.  The key numbers, with the paper's values,
are printed and written to ``key_numbers.csv``.  Dimensionless throughout: force per
``C_par L`` (granular) or ``xi_perp L^2 omega`` (viscous), time per ``1/omega``.  The
command line is :mod:`flapper_ros.cli.figures`.
"""

from __future__ import annotations

from concurrent.futures import Executor, Future
import csv
from dataclasses import dataclass
import io
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence

from flapper_ros.core import asymptotics, chain, filament
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper
from flapper_ros.core.stroke import waveform_thrusts
from flapper_ros.core.thrust import half_period, make_model, mean_thrust, uniform_steps
from flapper_ros.core.waveform import SHAPE_MAX, Waveform
from flapper_ros.studies.sweep import grid, process_pool, stop_pool, sweep
from flapper_ros.system.files import make_output_directory, write_output
import numpy as np
from scipy.optimize import minimize_scalar

B_PAPER = 1.0
INSET_K = (0.1, 1.3, 10.0)
FIG3B_K = (0.1, 0.5, 1.3, 5.0, 10.0)
THETA_K = 10.0
LARGE_B = 10.0
# Colours of the paper: numerical red, asymptotic blue.
NUMERICAL, ASYMPTOTIC = 'tab:red', 'tab:blue'
GRANULAR_F = r'mean thrust $F$ [units of $C_\parallel L$]'
VISCOUS_F = r'mean thrust $F$ [units of $\xi_\perp L^2\omega$]'


@dataclass(frozen=True)
class Sizes:
    """Grid sizes and accuracy: the paper's figures, or a quick look for tests."""

    rtol: float
    map_rtol: float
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
            return cls(1e-3, 1e-3, 4, 12, 16, 400, 256, 1e-3, 1e-6)
        return cls(1e-4, 1e-3, 16, 60, 100, 4000, 2048, 1e-4, 1e-7)


def _log_grid(lo: float, hi: float, per_decade: int, anchors: Sequence[float] = ()
              ) -> list[float]:
    """Return ``10^(k / per_decade)`` from ``lo`` to ``hi``, with exact ``anchors`` added."""
    k = np.arange(math.floor(math.log10(lo) * per_decade),
                  math.ceil(math.log10(hi) * per_decade) + 1)
    values = {float(v) for v in 10.0 ** (k / per_decade) if lo * (1 - 1e-9) <= v <= hi * 1.0001}
    return sorted(values | {float(a) for a in anchors})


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


# --- output --------------------------------------------------------------------------------

def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Write a table whole (see :func:`~flapper_ros.system.files.write_output`)."""
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(columns)
    writer.writerows(rows)
    write_output(path, text.getvalue().encode())


def save_png(fig: Any, path: Path) -> None:
    """Write a figure whole (see :func:`~flapper_ros.system.files.write_output`)."""
    data = io.BytesIO()
    fig.savefig(data, format='png')
    write_output(path, data.getvalue())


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


# --- the figures ---------------------------------------------------------------------------

def _pyplot():
    import matplotlib

    matplotlib.use('Agg')  # files only, no display
    import matplotlib.pyplot as plt

    plt.rcParams.update({'font.size': 10, 'axes.titlesize': 10, 'legend.fontsize': 9,
                         'savefig.dpi': 150})
    return plt


def _thrusts(rows: list[dict[str, Any]], medium: str, b: float | None = None,
             K: float | None = None) -> list[dict[str, Any]]:  # noqa: N803
    picked = {(r['b'], r['K']): r for r in rows if r['medium'] == medium
              and (b is None or r['b'] == b) and (K is None or r['K'] == K)}
    return [picked[key] for key in sorted(picked)]


def figure_viscous(out: Path, rows: list[dict[str, Any]], k_main: list[float],
                   k_inset: list[float], best: tuple[float, float], keys: KeyNumbers) -> None:
    plt = _pyplot()
    b = B_PAPER
    slope = asymptotics.viscous_small_k_thrust(b, 1.0)  # F is linear in K_v to this order
    table = []
    for r in _thrusts(rows, 'viscous', b):
        k = r['K']
        table.append((k, r['mean_thrust'], asymptotics.viscous_large_k_thrust(b, k),
                      slope * k, r['method']))
    write_csv(out / 'fig2_viscous.csv',
              ('K_v', 'F_numerical', 'F_large_K', 'F_small_K', 'method'), table)
    by_k = {row[0]: row for row in table}
    k_main = [x for x in k_main if x in by_k]  # a failed point is left out
    k_inset = [x for x in k_inset if x in by_k]
    k, f, large, small = (np.array([by_k[x][i] for x in k_main]) for i in range(4))
    fig, ax = plt.subplots(figsize=(5.2, 3.9), constrained_layout=True)
    ax.semilogx(k, f, '-', color=NUMERICAL, lw=2, label='numerical')
    ax.semilogx(k, large, '--', color=ASYMPTOTIC, lw=1.5,
                label=r'large $K_v$: $(\gamma-1)b^2/(4\gamma K_v)$')
    ax.plot(*best, 'o', color='k', ms=4)
    ax.annotate(f'max $F$ = {best[1]:.4f}\nat $K_v$ = {best[0]:.3f}', best,
                xytext=(-10, 8), textcoords='offset points', fontsize=8, ha='right')
    ax.set_ylim(0.0, 1.35 * f.max())
    ax.set_xlim(k[0], k[-1])
    ax.set_xlabel(r'dimensionless spring constant $K_v = \kappa/(\xi_\perp L^3\omega)$')
    ax.set_ylabel(VISCOUS_F)
    ax.set_title(rf'Fig. 2: viscous fluid, $b$ = {b:g}, $\gamma$ = 2')
    ax.legend(loc='upper left', fontsize=8)
    # Top right is free: the numerical curve has fallen there and the asymptote is steep.
    inset = ax.inset_axes((0.66, 0.45, 0.31, 0.4))
    ki = np.array(k_inset)
    inset.plot(ki, [by_k[x][1] for x in k_inset], '-', color=NUMERICAL, lw=2,
               label='numerical')
    inset.plot(ki, slope * ki, '--', color=ASYMPTOTIC, lw=1.5,
               label=r'small $K_v$: $O(K_v)$')
    inset.set_xlim(0.0, ki[-1])
    inset.set_ylim(0.0, None)
    inset.set_title(r'inset: small $K_v$', fontsize=8, pad=2)
    inset.set_xlabel('$K_v$', fontsize=8, labelpad=1)
    inset.set_ylabel('$F$', fontsize=8, labelpad=1)
    inset.tick_params(labelsize=7)
    inset.legend(loc='upper left', fontsize=7, frameon=False)
    save_png(fig, out / 'fig2_viscous.png')
    plt.close(fig)
    nan = (math.nan,) * 4
    keys.add('viscous F(K_v=10) / large-K asym',
             by_k.get(10.0, nan)[1] / by_k.get(10.0, nan)[2], '~1 (matches)')
    keys.add('viscous F(K_v=0.01) / small-K asym',
             by_k.get(0.01, nan)[1] / by_k.get(0.01, nan)[3], '~1 (matches)')
    keys.add('viscous b=1 optimum K_v', best[0], '', 'small-b limit: 1/3')
    keys.add('viscous b=1 max F', best[1])


def _plateau_fraction(theta: np.ndarray) -> float:
    """Fraction of a period (uniform samples) with ``|theta|`` within 5 % of its maximum."""
    return float(np.mean(np.abs(theta) >= 0.95 * np.abs(theta).max()))


def figure_granular(out: Path, rows: list[dict[str, Any]], k_grid: list[float],
                    b_grid: list[float], insets: dict[float, tuple[np.ndarray, np.ndarray]],
                    best: tuple[float, float], keys: KeyNumbers) -> None:
    plt = _pyplot()
    a_rows = [r for r in _thrusts(rows, 'granular', B_PAPER) if r['K'] in set(k_grid)]
    write_csv(out / 'fig3a_granular_K.csv', ('K_g', 'F', 'theta_amplitude', 'method'),
              [(r['K'], r['mean_thrust'], r['theta_amplitude'], r['method']) for r in a_rows])
    b_table = []
    for k_b in FIG3B_K:
        for r in _thrusts(rows, 'granular', K=k_b):
            if r['b'] in set(b_grid):
                b_table.append((k_b, r['b'], r['mean_thrust'], r['theta_amplitude'],
                                r['method']))
    write_csv(out / 'fig3b_granular_b.csv', ('K_g', 'b', 'F', 'theta_amplitude', 'method'),
              b_table)
    write_csv(out / 'fig3a_insets_theta.csv', ('K_g', 't', 'theta'),
              [(k, t, th) for k, (ts, ths) in insets.items() for t, th in zip(ts, ths)])

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.5, 4.2), constrained_layout=True)
    k = np.array([r['K'] for r in a_rows])
    f = np.array([r['mean_thrust'] for r in a_rows])
    ax.semilogx(k, f, '-', color=NUMERICAL, lw=2, label=f'numerical, $b$ = {B_PAPER:g}')
    ax.plot(*best, 'o', color='k', ms=4)
    # Under the peak, between the curve and the legend: above it sit the insets.
    ax.annotate(f'max $F$ = {best[1]:.3f}\nat $K_g$ = {best[0]:.2f}', best,
                xytext=(best[0], 0.55 * best[1]), textcoords='data', fontsize=8,
                ha='center', va='top', arrowprops={'arrowstyle': '-', 'color': '0.4',
                                                   'lw': 0.6, 'shrinkB': 3})
    ax.set_xlim(k[0], k[-1])
    ax.set_ylim(0.0, 1.75)
    ax.set_yticks(np.arange(0.0, 1.01, 0.2))  # the insets take the top
    ax.set_xlabel(r'dimensionless spring constant $K_g = \kappa/(C_\parallel L^2)$')
    ax.set_ylabel(GRANULAR_F)
    ax.set_title(f'(a) granular, $b$ = {B_PAPER:g}: '
                 r'$F(K_g)$; insets: $\theta(t)$ over a period')
    for i, (kk, label) in enumerate(zip(INSET_K, ('i', 'ii', 'iii'))):
        t, theta = insets[kk]
        inset = ax.inset_axes((0.04 + 0.33 * i, 0.62, 0.27, 0.3))
        inset.plot(t, theta, '-', color=NUMERICAL, lw=1.2)
        inset.axhline(0.0, color='0.7', lw=0.5)
        inset.set_xlim(0.0, 2.0 * math.pi)
        inset.set_xticks((0.0, math.pi, 2.0 * math.pi), ('0', r'$\pi$', r'$2\pi$'))
        # Three y ticks at most: the insets stand side by side, and more labels run into
        # the neighbour's axis.
        inset.yaxis.set_major_locator(plt.MaxNLocator(3, symmetric=True))
        inset.tick_params(labelsize=7, pad=1)
        inset.set_title(f'({label}) $K_g$ = {kk:g}', fontsize=8, pad=2)
        inset.set_xlabel(r'$\omega t$', fontsize=7, labelpad=0)
        if i == 0:
            inset.set_ylabel(r'$\theta$ [rad]', fontsize=7, labelpad=0)
        ax.plot([kk], [np.interp(math.log(kk), np.log(k), f)], 's', color='0.3', ms=3)
        ax.annotate(label, (kk, np.interp(math.log(kk), np.log(k), f)), xytext=(3, 3),
                    textcoords='offset points', fontsize=7, color='0.3')
        keys.add(f'theta plateau fraction K_g={kk:g}', _plateau_fraction(
            np.interp(np.linspace(0, 2 * math.pi, 2000, endpoint=False), t, theta)),
            'smooth at 0.1, square-like at 10')
    ax.legend(loc='lower center')
    colours = ('tab:purple', 'tab:blue', 'tab:red', 'tab:orange', 'tab:green')
    for kk, colour in zip(FIG3B_K, colours):
        pts = sorted((row[1], row[2]) for row in b_table if row[0] == kk)
        bx.plot([0.0] + [p[0] for p in pts], [0.0] + [p[1] for p in pts], '-', color=colour,
                lw=1.8, label=f'$K_g$ = {kk:g}')
        bx.axhline(asymptotics.steady_thrust(kk), color=colour, lw=0.8, ls=':')
    bx.plot([], [], ':', color='0.4', lw=0.8, label=r'$b\to\infty$ (steady limit)')
    bx.set_xlim(0.0, max(b_grid))
    bx.set_ylim(0.0, 1.5)
    bx.set_xlabel('dimensionless actuation amplitude $b = y_0/L$')
    bx.set_ylabel(GRANULAR_F)
    bx.set_title(r'(b) granular: $F(b)$ for several $K_g$')
    bx.legend(loc='center right', bbox_to_anchor=(1.0, 0.45), ncol=2, fontsize=8)
    fig.suptitle('Fig. 3: propulsion in granular media')
    save_png(fig, out / 'fig3_granular.png')
    plt.close(fig)
    keys.add('granular b=1 optimum K_g', best[0], '~1.3')
    keys.add('granular b=1 max F', best[1], '~0.85')
    for kk in FIG3B_K:
        pts = sorted((row[1], row[2]) for row in b_table if row[0] == kk)
        keys.add(f'granular F(b={pts[-1][0]:g}) K_g={kk:g}', pts[-1][1], '',
                 f'steady limit {asymptotics.steady_thrust(kk):.4f}')


def figure_theta(out: Path, series: dict[str, tuple[np.ndarray, np.ndarray]],
                 keys: KeyNumbers) -> None:
    plt = _pyplot()
    b, k = B_PAPER, THETA_K
    tg, thg = series['granular']
    tv, thv = series['viscous']
    asym_g = asymptotics.granular_large_k_theta1(tg) / k
    asym_v = -0.5 * b * np.cos(tv) / k  # theta1 / K_v (eq. 3.3), the leading order
    write_csv(out / 'fig4_theta.csv',
              ('medium', 't', 'theta_numerical', 'theta_leading_order'),
              [('granular', *v) for v in zip(tg, thg, asym_g)]
              + [('viscous', *v) for v in zip(tv, thv, asym_v)])
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 3.8), constrained_layout=True)
    for ax, t, th, asym, title in (
            (axes[0], tg, thg, asym_g, f'(a) granular, $K_g$ = {k:g}'),
            (axes[1], tv, thv, asym_v, f'(b) viscous, $K_v$ = {k:g}, $\\gamma$ = 2')):
        ax.plot(t, th, '-', color=NUMERICAL, lw=1.8, label='numerical, $\\theta(0)$ = 0')
        ax.plot(t, asym, '--', color=ASYMPTOTIC, lw=1.5,
                label=r'leading order $\theta_1/K$')
        ax.axhline(0.0, color='0.7', lw=0.5)
        ax.set_xlim(0.0, t[-1])
        ticks = np.arange(0, t[-1] / math.pi + 0.5) * math.pi
        ax.set_xticks(ticks, ['0' if i == 0 else rf'${i:d}\pi$' if i > 1 else r'$\pi$'
                              for i in range(len(ticks))])
        ax.set_xlabel(r'dimensionless time $\omega t$')
        ax.set_ylabel(r'rod angle $\theta$ [rad]')
        ax.set_title(f'{title}, $b$ = {b:g}')
        ax.legend(loc='upper right', fontsize=8)
        ax.set_ylim(1.45 * min(th.min(), asym.min()), 1.45 * max(th.max(), asym.max()))
    fig.suptitle(r'Fig. 4: $\theta(t)$, numerical against the large-$K$ asymptote')
    save_png(fig, out / 'fig4_theta.png')
    plt.close(fig)
    # Second period only: the transient from theta(0) = 0 has died out.
    late = tg >= 2.0 * math.pi
    stroke_mid = late & (np.abs(np.cos(tg)) > 0.5)
    keys.add('granular K=10 plateau theta / theta1', float(np.median(
        thg[stroke_mid] / asym_g[stroke_mid])), '', 'away from the turning points')
    late = tv >= 2.0 * math.pi
    keys.add('viscous K=10 max|theta - theta1/K|', float(np.max(np.abs(thv - asym_v)[late])),
             '', f'amplitude theta1/K = {b / (2 * k):g}')


def figure_large_b(out: Path, rows: list[dict[str, Any]], k_grid: list[float],
                   best: tuple[float, float], keys: KeyNumbers) -> None:
    plt = _pyplot()
    picked = [r for r in _thrusts(rows, 'granular', LARGE_B) if r['K'] in set(k_grid)]
    k = np.array([r['K'] for r in picked])
    f = np.array([r['mean_thrust'] for r in picked])
    steady = np.array([asymptotics.steady_thrust(x) for x in k])
    f1 = asymptotics.granular_large_k_f1()
    write_csv(out / 'fig5_large_b.csv', ('K_g', 'F_numerical', 'F_steady', 'F_large_K',
                                         'method'),
              [(r['K'], r['mean_thrust'], s, f1 / r['K'], r['method'])
               for r, s in zip(picked, steady)])
    k_opt = asymptotics.steady_optimum_stiffness()
    f_max = asymptotics.steady_max_thrust()
    fine = np.geomspace(k[0], k[-1], 400)
    fig, ax = plt.subplots(figsize=(5.4, 4.0), constrained_layout=True)
    ax.semilogx(fine, [asymptotics.steady_thrust(x) for x in fine], '-', color=ASYMPTOTIC,
                lw=1.8, label=r'steady limit $b\gg1$ (eqs. 4.4-4.5)')
    ax.semilogx(fine, f1 / fine, '--', color='k', lw=1.2,
                label=r'large $K_g$: $F_1/K_g$ (eq. 4.2)')
    ax.semilogx(k, f, 'o', color=NUMERICAL, ms=4, label=f'numerical, $b$ = {LARGE_B:g}')
    ax.plot([k_opt], [f_max], '*', color=ASYMPTOTIC, ms=11, mec='k', mew=0.5)
    ax.annotate(f'$F_{{max}}$ = {f_max:.3f} at $K_{{opt}}$ = {k_opt:.3f},\n'
                rf'$\Theta_{{opt}}$ = {math.degrees(asymptotics.steady_optimum_angle()):.1f}°',
                (k_opt, f_max), xytext=(-8, 10), textcoords='offset points', fontsize=8,
                ha='right')
    ax.set_xlim(k[0], k[-1])
    ax.set_ylim(0.0, 1.75)
    ax.set_xlabel(r'dimensionless spring constant $K_g = \kappa/(C_\parallel L^2)$')
    ax.set_ylabel(GRANULAR_F)
    ax.set_title(f'Fig. 5: granular, $b$ = {LARGE_B:g} against the limits')
    ax.legend(loc='lower center', fontsize=8)
    save_png(fig, out / 'fig5_large_b.png')
    plt.close(fig)
    keys.add('steady limit F_max', f_max, '1.427')
    keys.add('steady limit Theta_opt [deg]', math.degrees(asymptotics.steady_optimum_angle()),
             '64')
    keys.add('steady limit K_opt', k_opt, '0.91')
    middle = (k >= 0.3) & (k <= 10.0)
    keys.add('b=10 min F/F_steady, K_g in [0.3,10]', float(np.min(f[middle] / steady[middle])),
             '< 1, close')
    keys.add('b=10 max F/F_steady, K_g in [0.3,10]', float(np.max(f[middle] / steady[middle])),
             '< 1 (below the limit)')
    keys.add('granular b=10 optimum K_g', best[0])
    keys.add('granular b=10 max F', best[1], '', 'close to F_max')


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


def figure_map(out: Path, rows: list[dict[str, Any]], b_grid: list[float],
               k_grid: list[float], keys: KeyNumbers) -> None:
    plt = _pyplot()
    lookup = {(r['b'], r['K']): r['mean_thrust'] for r in rows if r['medium'] == 'granular'}
    b = np.array(b_grid)
    k = np.array(k_grid)
    f = np.array([[lookup.get((bb, kk), math.nan) for kk in k_grid] for bb in b_grid])
    write_csv(out / 'fig6_map.csv', ('b', 'K_g', 'F'),
              [(bb, kk, f[i, j]) for i, bb in enumerate(b) for j, kk in enumerate(k)])
    k_star, f_star = ridge(b, k, f)
    write_csv(out / 'fig6_ridge.csv', ('b', 'K_g_optimum', 'F_optimum'),
              list(zip(b, k_star, f_star)))
    k_opt, f_max = asymptotics.steady_optimum_stiffness(), asymptotics.steady_max_thrust()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    mesh = ax.pcolormesh(b, k, f.T, shading='gouraud', cmap='viridis', vmin=0.0, vmax=f_max)
    contours = ax.contour(b, k, f.T, levels=(0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4),
                          colors='w', linewidths=0.6, alpha=0.7)
    ax.clabel(contours, fontsize=7, fmt='%.1f')
    ax.plot(b, k_star, '-', color='tab:red', lw=2, label=r'optimum ridge $K_g^*(b)$')
    ax.axhline(k_opt, color='w', ls='--', lw=1.2,
               label=f'steady-limit optimum $K_{{opt}}$ = {k_opt:.3f} ($F_{{max}}$ = '
                     f'{f_max:.3f})')
    ax.plot([b[-1]], [k_opt], '*', color='w', ms=12, mec='k', mew=0.6, clip_on=False,
            zorder=5, label=r'$b\to\infty$: the ridge tends to $K_{opt}$ (drawn at the '
                            r'range end)')
    ax.plot([1.0], [1.3], 'o', color='w', ms=5, mec='k', mew=0.6, zorder=5,
            label=r'paper, $b$ = 1: optimum $K_g\approx1.3$')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(b[0], b[-1])
    ax.set_ylim(k[0], k[-1])
    ax.set_xlabel('dimensionless actuation amplitude $b = y_0/L$')
    ax.set_ylabel(r'dimensionless spring constant $K_g = \kappa/(C_\parallel L^2)$')
    ax.set_title('Beyond the paper: granular mean thrust over $(b, K_g)$')
    ax.legend(loc='upper left', fontsize=8, framealpha=0.85)
    fig.colorbar(mesh, ax=ax, label=GRANULAR_F)
    save_png(fig, out / 'fig6_map.png')
    plt.close(fig)
    for target in (1.0, 10.0, float(b[-1])):
        i = int(np.argmin(np.abs(np.log(b / target))))
        keys.add(f'map ridge K_g*(b={b[i]:.3g})', k_star[i], '~1.3' if target == 1.0 else '',
                 f'F* = {f_star[i]:.4f}')
    keys.add('map ridge F*(b) / F_max at largest b', f_star[-1] / f_max, '', '-> 1 as b grows')


# Fig. 7: the waveforms drawn, and the tanh shapes searched for the best one.
WAVEFORM_CURVES = (Waveform('sine'), Waveform('triangle'), Waveform('tanh', 2.0),
                   Waveform('tanh', 8.0), Waveform('tanh', SHAPE_MAX))
SHAPES = (0.0, *(float(s) for s in np.geomspace(0.25, SHAPE_MAX, 24)))


def waveform_rows(k_grid: Sequence[float], rtol: float) -> list[tuple[float, ...]]:
    """
    Return the granular thrust at ``b = 1`` per ``K_g`` for the waveforms of fig. 7.

    One row per ``K_g``: ``K_g``, the thrust of each of :data:`WAVEFORM_CURVES`, then of each
    tanh shape in :data:`SHAPES`; one stroke table per ``K_g`` (a task for the pool).
    """
    waves = list(WAVEFORM_CURVES) + [Waveform('tanh', s) for s in SHAPES]
    return [(k, *waveform_thrusts(k, B_PAPER, waves, rtol=rtol)) for k in k_grid]


def figure_waveforms(out: Path, rows: list[tuple[float, ...]], keys: KeyNumbers) -> None:
    plt = _pyplot()
    data = np.array(rows)
    k = data[:, 0]
    curves = data[:, 1:1 + len(WAVEFORM_CURVES)]
    shapes = data[:, 1 + len(WAVEFORM_CURVES):]
    best = np.argmax(shapes, axis=1)
    best_shape = np.array(SHAPES)[best]
    best_f = shapes[np.arange(len(k)), best]
    sine = curves[:, 0]
    names = [str(w) for w in WAVEFORM_CURVES]
    # best_at_range_end: the largest F of the shapes is at S = SHAPE_MAX, so it is a bound,
    # not an optimum.
    write_csv(out / 'fig7_waveforms.csv', ('K_g', *(f'F_{n}' for n in names),
                                           'best_tanh_shape', 'F_best', 'best_at_range_end'),
              [(kk, *c, bs, bf, int(bs == SHAPE_MAX))
               for kk, c, bs, bf in zip(k, curves, best_shape, best_f)])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.4), constrained_layout=True)
    for j, name in enumerate(names):
        ax.plot(k, curves[:, j], lw=1.6 if j < 2 else 1.1,
                ls='-' if j < 2 else '--', label=name)
    ax.set_xscale('log')
    ax.set_xlabel(r'$K_g$')
    ax.set_ylabel(GRANULAR_F)
    ax.set_title(r'(a) granular, $b$ = 1: mean thrust per drive waveform')
    ax.legend(fontsize=8, title=r'$y = b\,Y(t)$; tanh:S = $\tanh(S\sin t)/\tanh S$',
              title_fontsize=7)
    shown = sorted({int(np.argmin(np.abs(np.log(k / target)))) for target in INSET_K})
    at_end = best == len(SHAPES) - 1
    for i in shown:
        line, = bx.plot(SHAPES, shapes[i] / sine[i], label=f'$K_g$ = {k[i]:.3g}')
        # A maximum at the range's end is no optimum: F(S) is still rising there.
        bx.plot([best_shape[i]], [best_f[i] / sine[i]], '>' if at_end[i] else '*',
                color=line.get_color(), ms=8 if at_end[i] else 10, clip_on=False)
    if np.any(at_end[shown]):
        bx.plot([], [], '>', color='0.4', ms=7,
                label=f'largest F at the range end, S = {SHAPE_MAX:g}:\n'
                      'still rising, no optimum inside')
    if not np.all(at_end[shown]):
        bx.plot([], [], '*', color='0.4', ms=9, label='the best shape $S^*$')
    bx.axhline(1.0, color='k', lw=0.6)
    bx.set_xscale('symlog', linthresh=0.25)
    bx.set_xlim(0.0, 1.25 * SHAPE_MAX)  # room for the markers at the range's end
    bx.set_xlabel(r'tanh shape $S$ (0: the sine; large: towards a square wave)')
    bx.set_ylabel(r'$F(S) / F_{sine}$')
    bx.set_title(r'(b) thrust against the tanh shape $S$')
    ends = int(np.count_nonzero(at_end))
    bx.legend(fontsize=8, loc='upper left',
              title=f'the largest F is at S = {SHAPE_MAX:g} for {ends} of {len(k)} $K_g$',
              title_fontsize=7)
    save_png(fig, out / 'fig7_waveforms.png')
    plt.close(fig)
    for j, name in enumerate(names):
        i = int(np.argmax(curves[:, j]))
        keys.add(f'waveform {name}: max F (b=1)', curves[i, j], '0.85 (sine)' if j == 0 else '',
                 f'at K_g = {k[i]:.3g}')
    i = int(np.argmin(np.abs(np.log(k / 1.3))))
    keys.add(f'triangle / sine at K_g={k[i]:.3g}', curves[i, 1] / sine[i])
    keys.add(f'best tanh shape at K_g={k[i]:.3g}', best_shape[i], '',
             f'F = {best_f[i]:.4f}, {best_f[i] / sine[i]:.3f} x sine'
             + ('; the range end: F still rising' if at_end[i] else ''))
    keys.add('best tanh shape, smallest over K_g', float(best_shape.min()), '',
             f'at K_g = {k[int(np.argmin(best_shape))]:.3g}; {SHAPE_MAX:g} = the range end')
    keys.add('triangle beats sine from K_g', float(k[np.argmax(curves[:, 1] > sine)])
             if np.any(curves[:, 1] > sine) else math.nan)


# Beyond the paper: chains of N links (flapper_ros.core.chain) against one spring.
LINKS = (1, 2, 5, 20)
LINKS_MEDIA = ('granular', 'viscous')
# CPU seconds a chain's point may take: the granular orbit search can take minutes to fail.
LINKS_TIME_LIMIT = 10.0
# The viscous amplitude at which the chain is compared with the (linear) filament theory.
LINKS_SMALL_B = 0.1
# Points added between each curve's best point and each neighbour (:func:`peak_points`).
PEAK_POINTS = 2
LINK_COLOURS = ('tab:red', 'tab:orange', 'tab:green', 'tab:blue', 'tab:purple', 'tab:brown')


def links_k_grid(per_decade: int) -> list[float]:
    """Return the stiffnesses of the links figure: ``10^(k / per_decade)`` in ``[0.03, 100]``."""
    return _log_grid(0.03, 100.0, per_decade)


def rigid_chain_thrust(medium: str, links: int, b: float, K: float) -> float:  # noqa: N803
    """
    Return the uniform chain's thrust at ``K >> 1``, the nearly rigid rod's limit.

    Granular: :func:`~flapper_ros.core.chain.large_stiffness_thrust`, ``c_N F_1 / K``.  Viscous:
    the same argument with the viscous torque ``v0 (1 - x_j)^2 / 2`` on each sub-chain and
    the thrust density ``(1 - 1/gamma) v0 theta(x)`` gives ``c_N (gamma - 1) b^2 / (4 gamma
    K)``: the paper's large-``K_v`` asymptote times the same ``c_N = (1/N) sum_j (1 -
    j/N)^3`` (1 for one link, 1/4 for the filament).
    """
    if medium == 'granular':
        return chain.large_stiffness_thrust(links, K)
    c_n = chain.large_stiffness_thrust(links, 1.0) / chain.large_stiffness_thrust(1, 1.0)
    return c_n * asymptotics.viscous_large_k_thrust(b, K)


def links_data(k_grid: Sequence[float], links: Sequence[int] = LINKS, b: float = B_PAPER, *,
               rtol: float = 1e-4, executor: Executor | None = None,
               workers: int | None = None, time_limit: float | None = LINKS_TIME_LIMIT,
               small_b: float | None = LINKS_SMALL_B, media: Sequence[str] = LINKS_MEDIA,
               progress: bool = False) -> list[dict[str, Any]]:
    """
    Return the numbers of the links figure: one row per medium, ``N`` and ``K``.

    Each row: ``medium, links, b, K, F`` (NaN where the point failed), ``F_rigid``
    (:func:`rigid_chain_thrust`), ``F_filament`` (viscous: the continuous filament of
    :func:`flapper_ros.core.filament.mean_thrust`, clamped at the driven end, the uniform
    chain's limit as ``N`` grows since its first spring is ``N K``; granular: NaN) and the
    sweep's ``status``; viscous rows at ``small_b`` too, where the linear theory holds.
    Computed by one :func:`~flapper_ros.studies.sweep.sweep`.
    """
    points = grid(media, b, k_grid, links=links)
    if small_b is not None and 'viscous' in media:
        points += grid('viscous', small_b, k_grid, links=links)
    rows = sweep(points, rtol=rtol, executor=executor, workers=workers, progress=progress,
                 time_limit=time_limit)
    refined = [point for medium, amplitude, k, n in peak_points(rows)
               for point in grid(medium, amplitude, [k], links=(n,))]
    if refined:
        rows += sweep(refined, rtol=rtol, executor=executor, workers=workers,
                      progress=progress, time_limit=time_limit)
    return [{'medium': str(r['medium']), 'links': r['links'], 'b': r['b'], 'K': r['K'],
             'F': r['mean_thrust'],
             'F_rigid': rigid_chain_thrust(r['medium'], r['links'], r['b'], r['K']),
             'F_filament': filament.mean_thrust(r['b'], r['K']) if r['medium'] == 'viscous'
             else math.nan, 'status': r['status']} for r in rows]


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


def peak_points(rows: list[dict[str, Any]], per_side: int = PEAK_POINTS
                ) -> list[tuple[str, float, float, int]]:
    """
    Return the points that resolve each curve's maximum: ``(medium, b, K, links)``.

    Per curve (medium, ``b``, ``N``) of a sweep's ``rows``, ``per_side`` log-spaced
    stiffnesses between its best point and each neighbour, so that the drawn curve has no
    corner at its peak and the located optimum (a parabola through the three best points)
    lies on it.
    """
    curves: dict[tuple[str, float, int], list[tuple[float, float]]] = {}
    for r in rows:
        curves.setdefault((str(r['medium']), r['b'], r['links']), []).append(
            (r['K'], r['mean_thrust']))
    fractions = np.arange(1, per_side + 1) / (per_side + 1)
    points = []
    for (medium, b, n), curve in curves.items():
        k, f = (np.array(c) for c in zip(*sorted(curve)))
        if np.isnan(f).all():
            continue
        j = int(np.nanargmax(f))
        for i in (j - 1, j + 1):
            if 0 <= i < len(k):
                points += [(medium, b, float(k[j] * (k[i] / k[j]) ** x), n)
                           for x in fractions]
    return points


def filament_optimum(b: float = B_PAPER) -> tuple[float, float]:
    """Return ``(K*, F*)``, the maximum of the filament theory's ``F(K)``."""
    result = minimize_scalar(lambda x: -filament.mean_thrust(b, math.exp(x)),
                             bounds=(math.log(1e-3), math.log(10.0)), method='bounded',
                             options={'xatol': 1e-8})
    return math.exp(result.x), -result.fun


def _link_curves(table: list[dict[str, Any]], medium: str, b: float
                 ) -> dict[int, list[np.ndarray]]:
    """Return ``{N: [K, F, F_rigid, F_filament]}`` of one panel, sorted by ``K``."""
    rows = [r for r in table if r['medium'] == medium and r['b'] == b]
    curves = {}
    for n in sorted({r['links'] for r in rows}):
        curve = sorted((r for r in rows if r['links'] == n), key=lambda r: r['K'])
        curves[n] = [np.array([r[c] for r in curve]) for c in
                     ('K', 'F', 'F_rigid', 'F_filament')]
    return curves


def figure_links(out: Path, table: list[dict[str, Any]], keys: KeyNumbers) -> None:
    plt = _pyplot()
    columns = ('medium', 'links', 'b', 'K', 'F', 'F_rigid', 'F_filament', 'status')
    write_csv(out / 'links.csv', columns, [[r[c] for c in columns] for r in table])
    b = B_PAPER
    small_b = min(r['b'] for r in table)
    fig, axes = plt.subplots(2, 2, figsize=(11.0, 8.6), constrained_layout=True)
    optima: dict[tuple[str, int], tuple[float, float, bool]] = {}
    incomplete: dict[tuple[str, int], str] = {}
    panels = [(axes[0, 0], 'granular', b), (axes[0, 1], 'viscous', b)]
    if small_b != b:
        panels.append((axes[1, 1], 'viscous', small_b))
    for ax, medium, amplitude in panels:
        curves = _link_curves(table, medium, amplitude)
        scale = 1.0 if amplitude == b else amplitude ** -2  # the small-b panel: F / b^2
        top = 0.0
        for i, (n, (k, f, rigid, theory)) in enumerate(curves.items()):
            colour = LINK_COLOURS[i % len(LINK_COLOURS)]
            ax.plot(k, scale * f, 'o-', color=colour, lw=1.8, ms=3.5, label=f'$N$ = {n}')
            failed = ~np.isfinite(f)
            top = max(top, scale * float(np.nanmax(f)) if not failed.all() else 0.0)
            if amplitude != b:
                continue
            optima[medium, n] = curve_optimum(k, f)
            if failed.any():
                incomplete[medium, n] = f'{failed.sum()} of {len(f)} points without a result'
            # Stacked just above the axis, one row per N, so that every gap shows.
            ax.plot(k[failed], np.full(failed.sum(), 0.03 * (i + 1)), 'x', color=colour,
                    ms=6, mew=1.5, transform=ax.get_xaxis_transform(), zorder=5)
            stiff = k >= 3.0
            ax.plot(k[stiff], rigid[stiff], '--', color=colour, lw=1.1)
            if optima[medium, n][2]:  # no star where a gap or the grid's end hides the top
                ax.plot(*optima[medium, n][:2], '*', color=colour, ms=11, mec='k', mew=0.5,
                        zorder=6)
        if medium == 'viscous':
            fine = np.geomspace(k[0], k[-1], 300)
            ax.plot(fine, [scale * filament.mean_thrust(amplitude, x) for x in fine], '-',
                    color='k', lw=1.4, label=r'filament, linear theory ($N\to\infty$)')
            k_f, f_f = filament_optimum(amplitude)
            ax.plot([k_f], [scale * f_f], '*', color='k', ms=11, zorder=6)
            top = max(top, scale * f_f)
        if amplitude == b:
            limit = r'c_N F_1/K' if medium == 'granular' else r'c_N(\gamma-1)b^2/(4\gamma K)'
            ax.plot([], [], '--', color='0.4', lw=1.1, label=rf'rigid chain: ${limit}$')
        if any(m == medium for m, _ in incomplete) and amplitude == b:
            ax.plot([], [], 'x', color='0.4', ms=6, mew=1.5,
                    label='no result (solver failed\nor time limit): a gap')
        ax.set_xscale('log')
        ax.set_xlim(k[0], k[-1])
        ax.set_ylim(0.0, 1.15 * top)
        ax.legend(loc='upper right', fontsize=8)
    (ga, va), (ra, sa) = axes
    ga.set_ylabel(GRANULAR_F)
    va.set_ylabel(VISCOUS_F)
    ga.set_xlabel(r'filament stiffness $K = A/(C_\parallel L^3)$ ($N$ = 1: $K_g$)')
    va.set_xlabel(r'filament stiffness $K = A/(\xi_\perp\omega L^4) = Sp^{-4}$ ($N$ = 1: $K_v$)')
    ga.set_title(rf'(a) granular, $b$ = {b:g}; $\star$ the optima located')
    va.set_title(rf'(b) viscous, $b$ = {b:g}, $\gamma$ = 2: large deflections, below the '
                 'linear theory', fontsize=9)
    sa.set_title(rf'(d) viscous, small amplitude $b$ = {small_b:g}: the chain tends to the '
                 'filament', fontsize=9)
    sa.set_xlabel(va.get_xlabel())
    sa.set_ylabel(r'$F/b^2$ [units of $\xi_\perp L^2\omega$]')
    # (c) every curve against its rigid-chain limit: F / F_rigid -> 1 as K grows.
    for medium, style in (('granular', '-'), ('viscous', ':')):
        for i, (n, (k, f, rigid, _)) in enumerate(_link_curves(table, medium, b).items()):
            ra.plot(k, f / rigid, style, color=LINK_COLOURS[i % len(LINK_COLOURS)], lw=1.6,
                    marker='o', ms=2.5, label=f'$N$ = {n}' if medium == 'granular' else None)
    ra.axhline(1.0, color='k', ls='--', lw=1.1)
    ra.plot([], [], '-', color='0.4', label='granular')
    ra.plot([], [], ':', color='0.4', label='viscous')
    ra.set_xscale('log')
    ra.set_ylim(0.0, 1.2)
    ra.set_xlim(va.get_xlim())
    ra.set_xlabel(r'filament stiffness $K$')
    ra.set_ylabel(r'$F / F_{rigid}$')
    ra.set_title(r'(c) against the rigid-chain limit, $b$ = 1: $F_{rigid}$ = $c_N \times$ '
                 r'one link, $c_N = \frac{1}{N}\sum_j (1 - j/N)^3 \to \frac{1}{4}$', fontsize=9)
    ra.legend(loc='lower right', fontsize=8, ncol=2)
    fig.suptitle(r'Beyond the paper: $N$ rigid links of length $L/N$ on springs $NK$, a '
                 r'filament of stiffness $A$ as $N\to\infty$ (theory: clamped driven end, '
                 'Wiggins & Goldstein 1998)', fontsize=10)
    save_png(fig, out / 'links.png')
    plt.close(fig)
    for (medium, n), (k_star, f_star, located) in optima.items():
        notes = ([] if located else ['best grid point: a gap or the end beside it']) + (
            [incomplete[medium, n]] if (medium, n) in incomplete else [])
        keys.add(f'links {medium} N={n} optimum K', k_star, '', '; '.join(notes))
        keys.add(f'links {medium} N={n} max F', f_star)
    k_f, f_f = filament_optimum(b)
    keys.add('links viscous filament optimum K', k_f, '', f'Sp = {k_f ** -0.25:.4f}')
    keys.add('links viscous filament max F', f_f, '', 'linear theory, F ~ b^2')
    for medium in LINKS_MEDIA:
        counts = sorted(n for m, n in optima if m == medium)
        if len(counts) > 1:
            last = (medium, counts[-1])
            keys.add(f'links {medium} max F, N={counts[-1]} / N={counts[0]}',
                     optima[last][1] / optima[medium, counts[0]][1], '',
                     incomplete.get(last, 'what distributed flexibility buys'))
        failed = sum(1 for r in table if r['medium'] == medium and r['status'] != 'ok')
        keys.add(f'links {medium} points without a result', failed)
    if small_b != b:
        n = max(n for m, n in optima if m == 'viscous')
        k, f, _, theory = _link_curves(table, 'viscous', small_b)[n]
        keys.add(f'links viscous b={small_b:g} N={n} max |F/F_filament - 1|',
                 float(np.nanmax(np.abs(f / theory - 1.0))), '', 'O(1/N)')


# --- driver --------------------------------------------------------------------------------

def _now(fn: Callable, *args: Any) -> Future:
    """Call ``fn`` here and now; return its result as a done future."""
    future: Future = Future()
    future.set_result(fn(*args))
    return future


def render(figure: Callable, *args: Any) -> list[tuple[str, float, str, str]]:
    """Draw one figure (a task for the pool); return its key numbers."""
    keys = KeyNumbers(echo=False)
    figure(*args, keys)
    return keys.rows


FIGURES = ('paper', 'links')


def _paper_figures(out: Path, sizes: Sizes, executor: Executor, draw: Callable,
                   progress: bool) -> tuple[list[dict[str, Any]], list[tuple[str, Future]]]:
    """Compute the paper's figures (2 to 7) and start drawing them; return rows and drawings."""
    # Longest first: the time series and the located maxima, then the sweep.
    jobs: dict[str, Future] = {
        'max_granular_1': executor.submit(locate_maximum, 'granular', B_PAPER, (0.6, 3.0),
                                          sizes.max_rtol, sizes.xatol),
        'max_granular_10': executor.submit(locate_maximum, 'granular', LARGE_B,
                                           (0.3, 3.0), sizes.max_rtol, sizes.xatol),
        'max_viscous_1': executor.submit(locate_maximum, 'viscous', B_PAPER, (0.05, 2.0),
                                         0.1 * sizes.max_rtol, sizes.xatol),
        'theta_granular': executor.submit(theta_from_rest, 'granular', B_PAPER, THETA_K,
                                          2.0, sizes.theta_steps),
        'theta_viscous': executor.submit(theta_from_rest, 'viscous', B_PAPER, THETA_K,
                                         2.0, sizes.theta_steps),
    }
    for k in INSET_K:
        jobs[f'inset_{k:g}'] = executor.submit(periodic_theta, k, B_PAPER, 1e-6,
                                               sizes.inset_steps)
    # Three times denser around the peaks (K_g 1.3 to 1.8), so that no maximum is angular;
    # in four tasks, so that the pool's workers share them.
    per_decade = max(4, sizes.k_points // 2)
    k_waves = sorted(set(_log_grid(0.05, 20.0, per_decade, INSET_K))
                     | set(_log_grid(0.4, 5.0, 3 * per_decade)))
    waves = [executor.submit(waveform_rows, k_waves[i::4], 10.0 * sizes.rtol)
             for i in range(4)]
    k_viscous = _log_grid(0.01, 100.0, sizes.k_points, (0.01, 10.0))
    k_inset = [float(v) for v in np.linspace(0.0, 0.1, 11)[1:]] + [0.005, 0.0025]
    k_granular = _log_grid(0.05, 20.0, sizes.k_points, INSET_K)
    # Evenly spaced, and denser at small b where F(b) rises steeply for stiff springs.
    b_fig3 = sorted({float(v) for v in np.linspace(0.0, 10.0, sizes.b_points + 1)[1:]}
                    | {float(v) for v in np.geomspace(0.01, 1.0, sizes.b_points // 3)})
    b_map = [float(v) for v in np.geomspace(0.1, 100.0, sizes.map_points)]
    k_map = [float(v) for v in np.geomspace(0.05, 20.0, sizes.map_points)]
    points = list(dict.fromkeys(  # figs. 3a, 3b and 5 share some points
        grid('viscous', B_PAPER, sorted(set(k_viscous) | set(k_inset)))
        + grid('granular', (B_PAPER, LARGE_B), k_granular)
        + grid('granular', b_fig3, FIG3B_K)))
    rows = sweep(points, rtol=sizes.rtol, executor=executor, progress=progress)
    # The map is for the eye and the ridge: a looser rtol serves it (the stroke method's
    # actual error is still far below it, see stroke_thrust).
    map_rows = sweep(grid('granular', b_map, k_map), rtol=sizes.map_rtol,
                     executor=executor, progress=progress)
    results = {name: job.result() for name, job in jobs.items()}
    results['waveforms'] = sorted(row for job in waves for row in job.result())
    ok = [r for r in rows + map_rows if r['status'] == 'ok']
    renders = [
        ('fig2', draw(render, figure_viscous, out, ok, k_viscous, sorted(k_inset),
                      results['max_viscous_1'])),
        ('fig3', draw(render, figure_granular, out, ok, k_granular, b_fig3,
                      {k: results[f'inset_{k:g}'] for k in INSET_K},
                      results['max_granular_1'])),
        ('fig4', draw(render, figure_theta, out,
                      {'granular': results['theta_granular'],
                       'viscous': results['theta_viscous']})),
        ('fig5', draw(render, figure_large_b, out, ok, k_granular,
                      results['max_granular_10'])),
        ('fig6', draw(render, figure_map, out, ok, b_map, k_map)),
        ('fig7', draw(render, figure_waveforms, out, results['waveforms'])),
    ]
    return rows + map_rows, renders


def _warn_failed(rows: list[dict[str, Any]]) -> None:
    failed = [r for r in rows if r['status'] != 'ok']
    if failed:
        first = failed[0]
        where = f"{first['medium']} b={first['b']:g} K={first['K']:g}"
        if first['links'] != 1:
            where += f" N={first['links']}"
        sys.stderr.write(f'flapper figures: warning: {len(failed)} of {len(rows)} points '
                         f"failed and are left out (first: {where}: {first['status']})\n")


def make_figures(out: str | os.PathLike, *, figures: Sequence[str] = ('paper',),
                 quick: bool = False, workers: int | None = None,
                 executor: Executor | None = None, progress: bool = True,
                 echo: bool = True, time_limit: float | None = LINKS_TIME_LIMIT,
                 chains: Sequence[int] = LINKS) -> KeyNumbers:
    """
    Compute and write the figures into ``out``; return the key numbers.

    :param figures: any of :data:`FIGURES`: ``paper``, the paper's (figs. 2 to 7, key
        numbers in ``key_numbers.csv``); ``links``, the chains against one spring
        (``links.png``, ``links.csv``, key numbers in ``links_key_numbers.csv``).
    :param executor: where to compute; default a process pool of ``workers`` processes.
    :param time_limit: CPU seconds per point of the links figure (see
        :func:`~flapper_ros.studies.sweep.cpu_time_limit`).
    :param chains: the numbers of links ``N`` of the links figure.
    """
    unknown = set(figures) - set(FIGURES)
    if unknown or not figures:
        raise ValueError(f'figures must be some of {", ".join(FIGURES)}, got {list(figures)}')
    sizes = Sizes.of(quick)
    out = make_output_directory(out)  # its parent must exist
    start = time.perf_counter()
    pool = None
    if executor is None:
        pool = executor = process_pool(workers or os.cpu_count() or 1)
    # Drawing takes seconds per figure: draw them side by side too, if the pool is ours
    # (another executor's workers may not share this file system).
    draw = executor.submit if pool is not None else _now
    rows: list[dict[str, Any]] = []
    renders: list[tuple[str, Future]] = []
    links: list[dict[str, Any]] = []
    try:
        if 'paper' in figures:
            rows, renders = _paper_figures(out, sizes, executor, draw, progress)
        if 'links' in figures:
            links_start = time.perf_counter()
            links = links_data(links_k_grid(2 if quick else 4), chains, rtol=sizes.rtol,
                               executor=executor, time_limit=time_limit, progress=progress)
            links_seconds = time.perf_counter() - links_start
            renders.append(('links', draw(render, figure_links, out, links)))
        for _, job in renders:
            job.result()
    except BaseException:
        if pool is not None:  # interrupted or failed: end the running tasks too
            stop_pool(pool)
            pool = None
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    computed = time.perf_counter() - start
    _warn_failed(rows)
    for r in links:
        if r['status'] != 'ok':
            sys.stderr.write(f"flapper figures: warning: links figure: {r['medium']} "
                             f"N={r['links']} K={r['K']:.4g} has no result, left as a gap "
                             f"({r['status']})\n")
    keys = KeyNumbers(echo)
    if echo:
        points = sum(r['status'] == 'ok' for r in rows + links)
        print(f'flapper figures: {points} thrust points, computed and drawn in '
              f'{computed:.1f} s; key numbers:')
    for _, job in renders:
        for row in job.result():
            keys.add(*row)
    if 'paper' in figures:
        keys.add('seconds, all figures', time.perf_counter() - start, '', 'goal < 30 s')
    if links:
        keys.add('links seconds', links_seconds, '', f'{len(links)} points, computed')
    for name, wanted in (('key_numbers.csv', 'paper' in figures),
                         ('links_key_numbers.csv', bool(links))):
        if wanted:
            part = KeyNumbers(echo=False)
            part.rows = [r for r in keys.rows
                         if r[0].startswith('links ') == (name == 'links_key_numbers.csv')]
            part.write(out / name)
    return keys
