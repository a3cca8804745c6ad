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
The figures drawn (matplotlib), each from its CSV tables and key numbers alone.

:func:`draw` reads a figure's tables back from the files that
:mod:`flapper_ros.studies.figure_data` and :mod:`flapper_ros.studies.links_numbers` wrote,
so every line and marker of a PNG is a number of its CSV files (or of ``key_numbers.csv``,
given as ``keys``); each ``draw_*`` returns the figure, which the tests read back.  A
footnote gives the accuracy asked (``rtol``) and what it is in pixels of the plot.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Callable

from flapper_ros.core.waveform import SHAPE_MAX
from flapper_ros.studies.figure_data import B_PAPER, FIG3B_K, INSET_K, LARGE_B, read_csv, THETA_K
from flapper_ros.system.files import write_output
import numpy as np

# Colours of the paper: numerical red, asymptotic blue.
NUMERICAL, ASYMPTOTIC = 'tab:red', 'tab:blue'
GRANULAR_F = r'mean thrust $F$ [units of $C_\parallel L$]'
VISCOUS_F = r'mean thrust $F$ [units of $\xi_\perp L^2\omega$]'
SAVE_DPI = 150
LINK_COLOURS = ('tab:red', 'tab:orange', 'tab:green', 'tab:blue', 'tab:purple', 'tab:brown')
Tables = dict[str, list[dict[str, Any]]]


def pyplot() -> Any:
    """Return ``matplotlib.pyplot`` on the Agg backend with the figures' style."""
    import matplotlib

    matplotlib.use('Agg')  # files only, no display
    import matplotlib.pyplot as plt

    # A fixed title height: matplotlib's automatic one looks for top tick labels, which none
    # of these axes has, at every layout and draw (a tenth of the drawing time).
    plt.rcParams.update({'font.size': 10, 'axes.titlesize': 10, 'legend.fontsize': 9,
                         'savefig.dpi': SAVE_DPI, 'axes.titley': 1.0,
                         # so that save_png's set_layout_engine(None) leaves none
                         'figure.autolayout': False, 'figure.constrained_layout.use': False})
    return plt


def warm() -> None:
    """Import matplotlib and load its fonts and math parser (one small figure, not saved)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(1.0, 1.0), constrained_layout=True)
    ax.semilogx([0.1, 10.0], [0.0, 1.0])
    ax.set_xlabel(r'$K_g$')
    fig.canvas.draw()
    plt.close(fig)


def save_png(fig: Any, path: Path) -> None:
    """Write a figure whole (see :func:`~flapper_ros.system.files.write_output`)."""
    data = io.BytesIO()
    engine = fig.get_layout_engine()
    if engine is not None:
        # Lay out once at the saved resolution and save without the engine: with one,
        # savefig draws the whole figure an extra time (rendering off) only to lay it out,
        # a quarter of the drawing time, for the same pixels.
        fig.set_dpi(SAVE_DPI)
        engine.execute(fig)
        fig.set_layout_engine(None)
    # zlib's fastest level: a tenth of a second less per figure, files 3 % larger.
    fig.savefig(data, format='png', dpi=SAVE_DPI, pil_kwargs={'compress_level': 1})
    write_output(path, data.getvalue())


def _column(rows: list[dict[str, Any]], name: str) -> np.ndarray:
    return np.array([r[name] for r in rows], dtype=float)


def accuracy_note(fig: Any, ax: Any, rtol: float, f_max: float) -> str:
    """
    Write the accuracy asked in the figure's corner: ``rtol`` and its size in pixels.

    An error of ``rtol f_max`` on ``ax`` (a linear ``y`` axis, as laid out before the
    layout engine shrinks it: an upper bound) at the saved resolution.
    """
    lo, hi = ax.get_ylim()
    height = ax.get_position().height * fig.get_size_inches()[1] * SAVE_DPI
    pixels = rtol * abs(f_max) * height / (hi - lo)
    text = f'F computed to rtol {rtol:.0e}: at most {pixels:.2g} px on this plot'
    note(fig, text)
    return text


def note(fig: Any, text: str) -> None:
    """Write ``text`` small at the figure's bottom left, below the axes' labels."""
    # A figure-level x label: the layout engine makes room for it.
    fig.supxlabel(text, x=0.005, ha='left', fontsize=6, color='0.45')


def draw_viscous(tables: Tables, keys: dict[str, float]) -> Any:
    """Fig. 2: viscous ``F(K_v)`` with the large-``K_v`` asymptote; inset: small ``K_v``."""
    plt = pyplot()
    rows = tables['fig2_viscous']
    main = [r for r in rows if 'main' in str(r['panel']).split('+')]
    small = [r for r in rows if 'inset' in str(r['panel']).split('+')]
    k, f, large = (_column(main, c) for c in ('K_v', 'F_numerical', 'F_large_K'))
    best = (keys['viscous b=1 optimum K_v'], keys['viscous b=1 max F'])
    fig, ax = plt.subplots(figsize=(5.2, 3.9), constrained_layout=True)
    ax.semilogx(k, f, '-', color=NUMERICAL, lw=2, label='numerical')
    ax.semilogx(k, large, '--', color=ASYMPTOTIC, lw=1.5,
                label=r'large $K_v$: $(\gamma-1)b^2/(4\gamma K_v)$')
    ax.plot(*best, 'o', color='k', ms=4)  # the annotation says what it is
    # Under the peak, inside the hump: above it is the legend.
    ax.annotate(f'max $F$ = {best[1]:.4f}\nat $K_v$ = {best[0]:.3f}', best,
                xytext=(best[0], 0.4 * best[1]), textcoords='data', fontsize=8,
                ha='center', va='top', arrowprops={'arrowstyle': '-', 'color': '0.4',
                                                   'lw': 0.6, 'shrinkB': 3})
    ax.set_ylim(0.0, 1.35 * f.max())
    ax.set_xlim(k[0], k[-1])
    ax.set_xlabel(r'dimensionless spring constant $K_v = \kappa/(\xi_\perp L^3\omega)$')
    ax.set_ylabel(VISCOUS_F)
    ax.set_title(rf'Fig. 2: viscous fluid, $b$ = {B_PAPER:g}, $\gamma$ = 2')
    ax.legend(loc='upper left', fontsize=8)
    # Top right is free: the numerical curve has fallen there and the asymptote is steep.
    inset = ax.inset_axes((0.66, 0.45, 0.31, 0.4))
    ki = _column(small, 'K_v')
    inset.plot(ki, _column(small, 'F_numerical'), '-', color=NUMERICAL, lw=2,
               label='numerical')
    inset.plot(ki, _column(small, 'F_small_K'), '--', color=ASYMPTOTIC, lw=1.5,
               label=r'small $K_v$: $O(K_v)$')
    inset.set_xlim(0.0, ki[-1])
    # Headroom for the legend above the lines.
    inset.set_ylim(0.0, 1.7 * max(_column(small, 'F_small_K').max(),
                                  _column(small, 'F_numerical').max()))
    inset.set_title(r'inset: small $K_v$', fontsize=8, pad=2)
    inset.set_xlabel('$K_v$', fontsize=8, labelpad=1)
    inset.set_ylabel('$F$', fontsize=8, labelpad=1)
    inset.tick_params(labelsize=7)
    inset.legend(loc='upper left', fontsize=7, frameon=False)
    accuracy_note(fig, ax, max(_column(rows, 'rtol')), f.max())
    return fig


def draw_granular(tables: Tables, keys: dict[str, float]) -> Any:
    """Fig. 3: (a) ``F(K_g)`` at ``b = 1`` with ``theta(t)`` insets; (b) ``F(b)``."""
    plt = pyplot()
    a_rows, b_rows = tables['fig3a_granular_K'], tables['fig3b_granular_b']
    insets = tables['fig3a_insets_theta']
    best = (keys['granular b=1 optimum K_g'], keys['granular b=1 max F'])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.5, 4.2), constrained_layout=True)
    k, f = _column(a_rows, 'K_g'), _column(a_rows, 'F')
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
        rows = [r for r in insets if r['K_g'] == kk]
        theta = _column(rows, 'theta')
        # Narrow enough that each inset's tick labels clear its left neighbour's frame.
        inset = ax.inset_axes((0.075 + 0.325 * i, 0.62, 0.235, 0.3))
        inset.plot(_column(rows, 't'), theta, '-', color=NUMERICAL, lw=1.2)
        inset.axhline(0.0, color='0.7', lw=0.5)
        inset.set_xlim(0.0, 2.0 * math.pi)
        inset.set_xticks((0.0, math.pi, 2.0 * math.pi), ('0', r'$\pi$', r'$2\pi$'))
        # Ticks at 0 and the amplitude only, to two digits: the insets stand side by side.
        top = float(f'{np.abs(theta).max():.2g}')
        inset.set_yticks((-top, 0.0, top), (f'{-top:g}', '0', f'{top:g}'))
        inset.set_ylim(-1.25 * top, 1.25 * top)
        inset.tick_params(labelsize=7, pad=1)
        inset.set_title(f'({label}) $K_g$ = {kk:g}', fontsize=8, pad=2)
        inset.set_xlabel(r'$\omega t$', fontsize=7, labelpad=0)
        if i == 0:
            inset.set_ylabel(r'$\theta$ [rad]', fontsize=7, labelpad=0)
        at = float(f[np.argmin(np.abs(k - kk))])  # a grid point: INSET_K are anchors
        ax.plot([kk], [at], 's', color='0.3', ms=3)
        ax.annotate(label, (kk, at), xytext=(3, 3), textcoords='offset points', fontsize=7,
                    color='0.3')
    ax.legend(loc='lower center')
    colours = ('tab:purple', 'tab:blue', 'tab:red', 'tab:orange', 'tab:green')
    for kk, colour in zip(FIG3B_K, colours):
        rows = sorted((r for r in b_rows if r['K_g'] == kk), key=lambda r: r['b'])
        bx.plot([0.0, *_column(rows, 'b')], [0.0, *_column(rows, 'F')], '-', color=colour,
                lw=1.8, label=f'$K_g$ = {kk:g}')
        bx.axhline(rows[0]['F_steady'], color=colour, lw=0.8, ls=':')
    bx.plot([], [], ':', color='0.4', lw=0.8, label=r'$b\to\infty$ (steady limit)')
    bx.set_xlim(0.0, max(r['b'] for r in b_rows))
    bx.set_ylim(0.0, 1.5)
    bx.set_xlabel('dimensionless actuation amplitude $b = y_0/L$')
    bx.set_ylabel(GRANULAR_F)
    bx.set_title(r'(b) granular: $F(b)$ for several $K_g$')
    bx.legend(loc='center right', bbox_to_anchor=(1.0, 0.45), ncol=2, fontsize=8)
    fig.suptitle('Fig. 3: propulsion in granular media')
    accuracy_note(fig, bx, max(_column(a_rows + b_rows, 'rtol')), 1.5)
    return fig


def draw_theta(tables: Tables, keys: dict[str, float]) -> Any:
    """Fig. 4: ``theta(t)`` from ``theta(0) = 0``, numerical against the leading order."""
    plt = pyplot()
    rows = tables['fig4_theta']
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 3.8), constrained_layout=True)
    for ax, medium, title in (
            (axes[0], 'granular', f'(a) granular, $K_g$ = {THETA_K:g}'),
            (axes[1], 'viscous', f'(b) viscous, $K_v$ = {THETA_K:g}, $\\gamma$ = 2')):
        picked = [r for r in rows if r['medium'] == medium]
        t, th, asym = (_column(picked, c) for c in ('t', 'theta_numerical',
                                                    'theta_leading_order'))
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
        ax.set_title(f'{title}, $b$ = {B_PAPER:g}')
        # One row above the curves: at the right the granular plateau runs to the edge.
        ax.legend(loc='upper center', fontsize=8, ncol=2)
        ax.set_ylim(1.45 * min(th.min(), asym.min()), 1.6 * max(th.max(), asym.max()))
    fig.suptitle(r'Fig. 4: $\theta(t)$, numerical against the large-$K$ asymptote')
    t = _column([r for r in rows if r['medium'] == 'granular'], 't')
    note(fig, 'theta(t) by the stepper of the sim (Radau IIA, order 3), '
              f'{round(2.0 * math.pi / (t[1] - t[0]))} steps a period')
    return fig


def draw_large_b(tables: Tables, keys: dict[str, float]) -> Any:
    """Fig. 5: ``F(K_g)`` at ``b = 10`` against the steady limit and the large-``K_g`` one."""
    plt = pyplot()
    rows, limits = tables['fig5_large_b'], tables['fig5_limits']
    k, f = _column(rows, 'K_g'), _column(rows, 'F_numerical')
    fine = _column(limits, 'K_g')
    k_opt, f_max = keys['steady limit K_opt'], keys['steady limit F_max']
    best = (keys['granular b=10 optimum K_g'], keys['granular b=10 max F'])
    fig, ax = plt.subplots(figsize=(5.4, 4.0), constrained_layout=True)
    ax.semilogx(fine, _column(limits, 'F_steady'), '-', color=ASYMPTOTIC, lw=1.8,
                label=r'steady limit $b\gg1$ (eqs. 4.4-4.5)')
    ax.semilogx(fine, _column(limits, 'F_large_K'), '--', color='k', lw=1.2,
                label=r'large $K_g$: $F_1/K_g$ (eq. 4.2)')
    ax.semilogx(k, f, 'o', color=NUMERICAL, ms=4, label=f'numerical, $b$ = {LARGE_B:g}')
    ax.plot([k_opt], [f_max], '*', color=ASYMPTOTIC, ms=11, mec='k', mew=0.5,
            label='steady-limit optimum')
    ax.plot(*best, 'D', color=NUMERICAL, ms=5, mec='k', mew=0.5,
            label=f'$b$ = {LARGE_B:g}: maximum, located')
    ax.annotate(f'$F_{{max}}$ = {f_max:.3f} at $K_{{opt}}$ = {k_opt:.3f},\n'
                rf'$\Theta_{{opt}}$ = {keys["steady limit Theta_opt [deg]"]:.1f}°',
                (k_opt, f_max), xytext=(-8, 10), textcoords='offset points', fontsize=8,
                ha='right')
    ax.set_xlim(k[0], k[-1])
    ax.set_ylim(0.0, 1.75)
    ax.set_xlabel(r'dimensionless spring constant $K_g = \kappa/(C_\parallel L^2)$')
    ax.set_ylabel(GRANULAR_F)
    ax.set_title(f'Fig. 5: granular, $b$ = {LARGE_B:g} against the limits')
    ax.legend(loc='lower center', fontsize=7)
    accuracy_note(fig, ax, max(_column(rows, 'rtol')), f.max())
    return fig


def draw_map(tables: Tables, keys: dict[str, float]) -> Any:
    """Fig. 6: ``F`` over ``(b, K_g)``, the ridge ``K_g*(b)`` and the steady-limit optimum."""
    plt = pyplot()
    rows, ridge_rows = tables['fig6_map'], tables['fig6_ridge']
    b = np.array(sorted({r['b'] for r in rows}))
    k = np.array(sorted({r['K_g'] for r in rows}))
    lookup = {(r['b'], r['K_g']): r['F'] for r in rows}
    f = np.array([[lookup[bb, kk] for kk in k] for bb in b])
    k_opt, f_max = keys['steady limit K_opt'], keys['steady limit F_max']
    fig, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    mesh = ax.pcolormesh(b, k, f.T, shading='gouraud', cmap='viridis', vmin=0.0, vmax=f_max)
    contours = ax.contour(b, k, f.T, levels=(0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4),
                          colors='w', linewidths=0.6, alpha=0.7)
    ax.clabel(contours, fontsize=7, fmt='%.1f')
    ax.plot(_column(ridge_rows, 'b'), _column(ridge_rows, 'K_g_optimum'), '-',
            color='tab:red', lw=2, label=r'optimum ridge $K_g^*(b)$')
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
    rtol = max(_column(rows, 'rtol'))
    note(fig, f'F computed to rtol {rtol:.0e}: {rtol * 256:.2g} of a colour step at F_max')
    return fig


def draw_waveforms(tables: Tables, keys: dict[str, float]) -> Any:
    """Fig. 7: (a) ``F(K_g)`` per drive waveform, optima starred; (b) ``F(S) / F_sine``."""
    plt = pyplot()
    rows, shapes = tables['fig7_waveforms'], tables['fig7_shapes']
    optima = tables['fig7_optima']
    k = _column(rows, 'K_g')
    names = [str(r['waveform']) for r in optima]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.4), constrained_layout=True)
    for j, (name, optimum) in enumerate(zip(names, optima)):
        line, = ax.plot(k, _column(rows, f'F_{name}'), lw=1.6 if j < 2 else 1.1,
                        ls='-' if j < 2 else '--', label=name)
        if optimum['located']:
            ax.plot([optimum['K_g_optimum']], [optimum['F_optimum']], '*',
                    color=line.get_color(), ms=9, mec='k', mew=0.4, zorder=5)
    ax.plot([], [], '*', color='0.4', ms=9, mec='k', mew=0.4, label='maximum, located')
    ax.set_xscale('log')
    ax.set_xlim(k[0], k[-1])
    ax.set_xlabel(r'$K_g$')
    ax.set_ylabel(GRANULAR_F)
    ax.set_title(r'(a) granular, $b$ = 1: mean thrust per drive waveform')
    ax.legend(fontsize=8, title=r'$y = b\,Y(t)$; tanh:S = $\tanh(S\sin t)/\tanh S$',
              title_fontsize=7)
    sine = _column(rows, 'F_sine')
    square = _column(rows, 'F_square')
    at_end = _column(rows, 'best_at_range_end').astype(bool)
    shown = sorted({int(np.argmin(np.abs(np.log(k / target)))) for target in INSET_K})
    for i in shown:
        curve = sorted((r for r in shapes if r['K_g'] == k[i]), key=lambda r: r['S'])
        line, = bx.plot(_column(curve, 'S'), _column(curve, 'F') / sine[i],
                        label=f'$K_g$ = {k[i]:.3g}')
        # A maximum at the range's end is no optimum: F(S) is still rising there, towards
        # the square wave's F (dotted, right of the legend).
        bx.plot([rows[i]['best_tanh_shape']], [rows[i]['F_best'] / sine[i]],
                '>' if at_end[i] else '*', color=line.get_color(),
                ms=7 if at_end[i] else 10, clip_on=False, zorder=5)
        s = _column(curve, 'S')
        bx.plot([s[s >= 3.0][0], SHAPE_MAX], [square[i] / sine[i]] * 2, ':',
                color=line.get_color(), lw=0.9)
    if np.any(at_end[shown]):
        bx.plot([], [], '>', color='0.4', ms=7,
                label=f'largest F at the range end, S = {SHAPE_MAX:g}:\n'
                      'still rising, no optimum inside')
    if not np.all(at_end[shown]):
        bx.plot([], [], '*', color='0.4', ms=9, label='the best shape $S^*$')
    bx.plot([], [], ':', color='0.4', lw=0.9,
            label=r'$S\to\infty$, the square wave: the bound')
    bx.axhline(1.0, color='k', lw=0.6)
    bx.set_xscale('symlog', linthresh=0.25)
    bx.set_xlim(0.0, 1.25 * SHAPE_MAX)  # room for the markers at the range's end
    bx.set_xlabel(r'tanh shape $S$ (0: the sine; large: towards a square wave)')
    bx.set_ylabel(r'$F(S) / F_{sine}$')
    bx.set_title(r'(b) thrust against the tanh shape $S$')
    bx.legend(fontsize=8, loc='upper left',
              title=f'the largest F is at S = {SHAPE_MAX:g} for {int(at_end.sum())} of '
                    f'{len(k)} $K_g$', title_fontsize=7)
    accuracy_note(fig, ax, max(_column(rows, 'rtol')), max(r['F_optimum'] for r in optima))
    return fig


def _links_panel(ax: Any, table: list[dict[str, Any]], optima: list[dict[str, Any]],
                 medium: str, amplitude: float, scale: float) -> float:
    """Draw one panel's curves; return the largest ``F`` drawn."""
    rows = [r for r in table if r['medium'] == medium and r['b'] == amplitude]
    top = 0.0
    failed_any = False
    for i, n in enumerate(sorted({int(r['links']) for r in rows})):
        curve = sorted((r for r in rows if r['links'] == n), key=lambda r: r['K'])
        k, f, rigid = (_column(curve, c) for c in ('K', 'F', 'F_rigid'))
        colour = LINK_COLOURS[i % len(LINK_COLOURS)]
        ax.plot(k, scale * f, 'o-', color=colour, lw=1.8, ms=3.5, label=f'$N$ = {n}')
        failed = ~np.isfinite(f)
        top = max(top, scale * float(np.nanmax(f)) if not failed.all() else 0.0)
        if amplitude != B_PAPER:
            continue
        failed_any |= bool(failed.any())
        # Stacked just above the axis, one row per N, so that every gap shows.
        ax.plot(k[failed], np.full(failed.sum(), 0.03 * (i + 1)), 'x', color=colour,
                ms=6, mew=1.5, transform=ax.get_xaxis_transform(), zorder=5)
        stiff = k >= 3.0
        ax.plot(k[stiff], rigid[stiff], '--', color=colour, lw=1.1)
        optimum = next(o for o in optima if o['medium'] == medium and o['links'] == n)
        if optimum['located']:  # no star where a gap or the grid's end hides the top
            ax.plot([optimum['K_optimum']], [optimum['F_optimum']], '*', color=colour,
                    ms=11, mec='k', mew=0.5, zorder=6)
    if amplitude == B_PAPER:
        limit = r'c_N F_1/K' if medium == 'granular' else r'c_N(\gamma-1)b^2/(4\gamma K)'
        ax.plot([], [], '--', color='0.4', lw=1.1, label=rf'rigid chain: ${limit}$')
        ax.plot([], [], '*', color='0.4', ms=10, mec='k', mew=0.5,
                label='maximum, located (parabola\nthrough the three best points)')
    if failed_any:
        ax.plot([], [], 'x', color='0.4', ms=6, mew=1.5,
                label='no result (solver failed\nor time limit): a gap')
    return top


def draw_links(tables: Tables, keys: dict[str, float]) -> Any:
    """Draw the links figure: chains of ``N`` links in both media, against their limits."""
    plt = pyplot()
    table, optima, theory = tables['links'], tables['links_optima'], tables['links_filament']
    b = B_PAPER
    small_b = min(r['b'] for r in table)
    fig, axes = plt.subplots(2, 2, figsize=(11.0, 8.6), constrained_layout=True)
    panels = [(axes[0, 0], 'granular', b), (axes[0, 1], 'viscous', b)]
    if small_b != b:
        panels.append((axes[1, 1], 'viscous', small_b))
    k_all = _column(table, 'K')
    for ax, medium, amplitude in panels:
        scale = 1.0 if amplitude == b else amplitude ** -2  # the small-b panel: F / b^2
        top = _links_panel(ax, table, optima, medium, amplitude, scale)
        if medium == 'viscous':
            fine = [r for r in theory if r['b'] == amplitude]
            ax.plot(_column(fine, 'K'), scale * _column(fine, 'F_filament'), '-', color='k',
                    lw=1.4, label=r'filament, linear theory ($N\to\infty$)')
            if amplitude == b:
                best = next(o for o in optima if o['links'] == 0)
                ax.plot([best['K_optimum']], [best['F_optimum']], '*', color='k', ms=11,
                        zorder=6)
                top = max(top, best['F_optimum'])
        ax.set_xscale('log')
        ax.set_xlim(k_all.min(), k_all.max())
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
        rows = [r for r in table if r['medium'] == medium and r['b'] == b]
        for i, n in enumerate(sorted({int(r['links']) for r in rows})):
            curve = sorted((r for r in rows if r['links'] == n), key=lambda r: r['K'])
            ra.plot(_column(curve, 'K'), _column(curve, 'F') / _column(curve, 'F_rigid'),
                    style, color=LINK_COLOURS[i % len(LINK_COLOURS)], lw=1.6, marker='o',
                    ms=2.5, label=f'$N$ = {n}' if medium == 'granular' else None)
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
    accuracy_note(fig, ga, max(_column(table, 'rtol')), ga.get_ylim()[1] / 1.15)
    return fig


# Each figure: its drawing and the CSV tables it is drawn from.
DRAWINGS: dict[str, tuple[Callable[[Tables, dict[str, float]], Any], tuple[str, ...]]] = {
    'fig2_viscous': (draw_viscous, ('fig2_viscous',)),
    'fig3_granular': (draw_granular, ('fig3a_granular_K', 'fig3b_granular_b',
                                      'fig3a_insets_theta')),
    'fig4_theta': (draw_theta, ('fig4_theta',)),
    'fig5_large_b': (draw_large_b, ('fig5_large_b', 'fig5_limits')),
    'fig6_map': (draw_map, ('fig6_map', 'fig6_ridge')),
    'fig7_waveforms': (draw_waveforms, ('fig7_waveforms', 'fig7_shapes', 'fig7_optima')),
    'links': (draw_links, ('links', 'links_optima', 'links_filament')),
}


def figure(name: str, out: Path, keys: dict[str, float]) -> Any:
    """Return the figure ``name`` drawn from its tables in ``out`` and ``keys``."""
    draw_fn, table_names = DRAWINGS[name]
    return draw_fn({t: read_csv(out / f'{t}.csv') for t in table_names}, keys)


def draw(name: str, out: Path, keys: dict[str, float]) -> None:
    """Draw the figure ``name`` from its tables in ``out``; write ``out/name.png``."""
    fig = figure(name, out, keys)
    save_png(fig, out / f'{name}.png')
    pyplot().close(fig)
