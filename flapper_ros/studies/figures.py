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
  filament's linear theory (:mod:`flapper_ros.core.filament`).

The driver: every computation runs on one process pool (the thrust points through
:func:`flapper_ros.studies.sweep.sweep`, the time series, the located maxima and fig. 7's
stroke tables as tasks of their own); as soon as a figure's numbers are in, its tables are
written (:mod:`flapper_ros.studies.figure_data`, :mod:`flapper_ros.studies.links_numbers`)
and it is drawn from them on the same pool (:mod:`flapper_ros.studies.figure_plots`) while
the rest computes.  The key numbers, with the paper's values, are printed and written to
``key_numbers.csv``.  Dimensionless throughout: force per ``C_par L`` (granular) or ``xi_perp
L^2 omega`` (viscous), time per ``1/omega``.  The command line is
:mod:`flapper_ros.cli.figures`.
"""

from __future__ import annotations

from concurrent.futures import Executor, Future
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence

from flapper_ros.core.chain import chain_mean_thrust, chain_model
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.thrust import mean_thrust
from flapper_ros.studies import figure_plots
from flapper_ros.studies.figure_data import (
    B_PAPER, curve_optimum, FIG3B_K, granular_tables, Grids, INSET_K, KeyNumbers, LARGE_B,
    large_b_tables, locate_maximum, map_tables, periodic_theta, read_csv, ridge, SHAPES,
    Sizes, steady_keys, Table, theta_from_rest, THETA_K, theta_tables, viscous_tables,
    waveform_rows, waveform_tables, write_csv)
from flapper_ros.studies.links_numbers import (
    LINKS, links_data, links_k_grid, LINKS_MEDIA, links_tables, LINKS_TIME_LIMIT,
    peak_points, rigid_chain_thrust)
from flapper_ros.studies.sweep import grid, sweep
from flapper_ros.system.files import make_output_directory
from flapper_ros.system.pool import process_pool, stop_pool

__all__ = ['curve_optimum', 'FIGURES', 'LINKS', 'links_data', 'LINKS_TIME_LIMIT',
           'make_figures', 'peak_points', 'read_csv', 'ridge', 'rigid_chain_thrust', 'SHAPES']

FIGURES = ('paper', 'links')
# Tasks per list of fig. 7's stiffnesses: enough that both workers stay busy to the end.
WAVE_TASKS = 8


def _now(fn: Callable, *args: Any) -> Future:
    """Call ``fn`` here and now; return its result as a done future."""
    future: Future = Future()
    future.set_result(fn(*args))
    return future


class _Publisher:
    """Write each figure's tables, then draw it from them (on the pool, if it is ours)."""

    def __init__(self, out: Path, draw: Callable[..., Future]) -> None:
        self.out = out
        self.draw = draw
        self.keys: list[tuple[str, float, str, str]] = []
        self.common: dict[str, float] = {}
        self.drawings: list[Future] = []

    def publish(self, name: str, tables: dict[str, Table], keys: KeyNumbers) -> None:
        for table, (columns, rows) in tables.items():
            write_csv(self.out / f'{table}.csv', columns, rows)
        self.keys += keys.rows
        self.drawings.append(self.draw(figure_plots.draw, name, self.out,
                                       {**self.common, **keys.values()}))


def _paper_figures(sizes: Sizes, executor: Executor, publish: _Publisher,
                   progress: bool) -> list[dict[str, Any]]:
    """Compute the paper's figures (2 to 7), publishing each when its numbers are in."""
    grids = Grids.of(sizes)
    # The pool runs its tasks in order: first what figs. 2 to 5 need (the located maxima, the
    # time series, then their thrust points), so that those four are drawn while the
    # waveforms and the map compute; the map's tasks last, with the drawings of figs. 6 and
    # 7 filling the pool's last second on both workers.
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
    common = KeyNumbers(echo=False)
    steady_keys(common)  # closed forms, drawn in figs. 5 and 6
    publish.keys += common.rows
    publish.common = common.values()
    points = list(dict.fromkeys(  # figs. 3a, 3b and 5 share some points
        grid('viscous', B_PAPER, sorted(set(grids.k_viscous) | set(grids.k_inset)))
        + grid('granular', (B_PAPER, LARGE_B), grids.k_granular)
        + grid('granular', grids.b_fig3, FIG3B_K)))
    rows = sweep(points, rtol=sizes.rtol, executor=executor, progress=progress)
    ok = [r for r in rows if r['status'] == 'ok']

    def result(name: str) -> Any:
        return jobs[name].result()

    keys = KeyNumbers(echo=False)
    publish.publish('fig2_viscous', viscous_tables(ok, grids, result('max_viscous_1'), keys),
                    keys)
    keys = KeyNumbers(echo=False)
    publish.publish('fig3_granular', granular_tables(
        ok, grids, {k: result(f'inset_{k:g}') for k in INSET_K}, result('max_granular_1'),
        keys), keys)
    keys = KeyNumbers(echo=False)
    publish.publish('fig4_theta', theta_tables(
        {'granular': result('theta_granular'), 'viscous': result('theta_viscous')}, keys),
        keys)
    keys = KeyNumbers(echo=False)
    publish.publish('fig5_large_b', large_b_tables(ok, grids, result('max_granular_10'),
                                                   keys), keys)
    waves = [executor.submit(waveform_rows, grids.k_waves[i::WAVE_TASKS], sizes.wave_rtol)
             for i in range(WAVE_TASKS)]
    # The map is for the eye and the ridge: a looser rtol serves it (see Sizes).
    map_rows = sweep(grid('granular', grids.b_map, grids.k_map), rtol=sizes.map_rtol,
                     executor=executor, progress=progress)
    keys = KeyNumbers(echo=False)
    publish.publish('fig6_map', map_tables([r for r in map_rows if r['status'] == 'ok'],
                                           grids, keys), keys)
    keys = KeyNumbers(echo=False)
    publish.publish('fig7_waveforms', waveform_tables(
        sorted(row for job in waves for row in job.result()), sizes.wave_rtol, keys), keys)
    return rows + map_rows


def _preload(figures: Sequence[str]) -> None:
    """
    Load here, before the pool forks, what every worker would load for itself.

    The one-link kernels from numba's cache (its compiler's set-up, some 0.4 s of CPU
    time, with them) and matplotlib with its fonts: the forked workers inherit them, a
    second or two of CPU time saved on each.  For ``links``, the chain's kernels too: on a
    cold cache, compiling them (half a minute) inside a point would count against that
    point's time limit and leave it a gap.
    """
    mean_thrust('granular', 1.0, 1.3, rtol=1e-2)
    mean_thrust('viscous', 1.0, 1.3, rtol=1e-2)
    if 'links' in figures:
        for medium in LINKS_MEDIA:
            chain_mean_thrust(chain_model(medium, 1.0, 1.0, 2), rtol=1e-2)
    if 'paper' in figures:
        stroke_thrust(1.3, [1.0], rtol=1e-2)
        figure_plots.warm()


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
        raise ConfigurationError(
            f'figures must be some of {", ".join(FIGURES)}, got {list(figures)}')
    sizes = Sizes.of(quick)
    out = make_output_directory(out)  # its parent must exist
    start = time.perf_counter()
    pool = None
    if executor is None:
        _preload(figures)
        pool = executor = process_pool(workers or os.cpu_count() or 1)
    # Drawing takes a second per figure: draw them beside the computations too, if the pool
    # is ours (another executor's workers may not share this file system).
    publish = _Publisher(out, executor.submit if pool is not None else _now)
    rows: list[dict[str, Any]] = []
    links: list[dict[str, Any]] = []
    try:
        if 'paper' in figures:
            rows = _paper_figures(sizes, executor, publish, progress)
        if 'links' in figures:
            links_start = time.perf_counter()
            per_decade = 2 if quick else 4
            links = links_data(links_k_grid(per_decade), chains, rtol=sizes.links_rtol,
                               dense=links_k_grid(3 * per_decade), executor=executor,
                               time_limit=time_limit, progress=progress)
            links_seconds = time.perf_counter() - links_start
            keys = KeyNumbers(echo=False)
            publish.publish('links', links_tables(links, keys), keys)
        for job in publish.drawings:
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
    for row in publish.keys:
        keys.add(*row)
    if 'paper' in figures:
        keys.add('seconds, all figures', time.perf_counter() - start, '', 'goal < 5 s')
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
