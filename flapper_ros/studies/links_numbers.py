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
The numbers of the links figure: chains of N links against one spring, and the filament.

Mean thrust against the filament stiffness ``K`` for chains of ``N`` links
(:mod:`flapper_ros.core.chain`) in both media at ``b = 1``, with the rigid-chain limit and,
in viscous fluid, the continuous filament's linear theory (:mod:`flapper_ros.core.filament`);
computed by :func:`links_data`, tabulated with the located optima by :func:`links_tables`,
drawn by :func:`flapper_ros.studies.figure_plots.draw_links`.
"""

from __future__ import annotations

from concurrent.futures import Executor, Future, ThreadPoolExecutor
import math
import threading
from typing import Any, Callable, Sequence

from flapper_ros.core import asymptotics, chain, filament
from flapper_ros.studies.figure_data import B_PAPER, curve_optimum, KeyNumbers, log_grid, Table
from flapper_ros.studies.sweep import grid, KEY_COLUMNS, plan, Point, sweep
import numpy as np
from scipy.optimize import minimize_scalar

LINKS = (1, 2, 5, 20)
LINKS_MEDIA = ('granular', 'viscous')
# CPU seconds a chain's point may take: the granular orbit search can take minutes to fail.
LINKS_TIME_LIMIT = 10.0
# The viscous amplitude at which the chain is compared with the (linear) filament theory.
LINKS_SMALL_B = 0.1
# Points added between each curve's best point and each neighbour (:func:`peak_points`).
PEAK_POINTS = 2
# Granular chains of more links than this cost about a second per soft point (the orbit
# search; N = 20: 17 s of CPU for the denser grid below K = 0.6, which would take the figure
# past 15 s); the others (N = 5: 0.1-0.3 s), and every viscous chain, take the denser grid of
# :func:`links_data` too.
DENSE_MAX_LINKS = 5
LINKS_COLUMNS = ('medium', 'links', 'b', 'K', 'F', 'F_rigid', 'F_filament', 'status', 'rtol',
                 'error')


def links_k_grid(per_decade: int) -> list[float]:
    """Return the stiffnesses of the links figure: ``10^(k / per_decade)`` in ``[0.03, 100]``."""
    return log_grid(0.03, 100.0, per_decade)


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
               dense: Sequence[float] = (), progress: bool = False
               ) -> list[dict[str, Any]]:
    """
    Return the numbers of the links figure: one row per medium, ``N`` and ``K``.

    Each row: ``medium, links, b, K, F`` (NaN where the point failed), ``F_rigid``
    (:func:`rigid_chain_thrust`), ``F_filament`` (viscous: the continuous filament of
    :func:`flapper_ros.core.filament.linear_thrust`, clamped at the driven end, the uniform
    chain's limit as ``N`` grows since its first spring is ``N K``; granular: NaN), the
    sweep's ``status``, ``rtol`` and ``error`` (its estimate); viscous rows at ``small_b``
    too, where the linear theory holds.  ``dense``: more stiffnesses for the curves that
    are cheap to compute (viscous, and granular up to :data:`DENSE_MAX_LINKS` links).
    Computed by :func:`~flapper_ros.studies.sweep.sweep`, then the points of
    :func:`peak_points`; on an ``executor``, each dear curve (granular, more than
    :data:`DENSE_MAX_LINKS` links) and its peak's points as soon as its own are in.
    """
    cheap = [n for n in links if n <= DENSE_MAX_LINKS]
    both = sorted(set(k_grid) | set(dense))
    points = []
    for medium in media:
        if medium == 'viscous':
            amplitudes = [b] + ([small_b] if small_b is not None else [])
            points += grid(medium, amplitudes, both, links=links)
        else:
            points += grid(medium, b, k_grid, links=links)
            if cheap and dense:
                points += grid(medium, b, dense, links=cheap)
    points = list(dict.fromkeys(points))

    def curve_rows(group: list[Point], first: Executor | None = executor,
                   sent: threading.Event | None = None) -> list[dict[str, Any]]:
        # A group's points (sent to ``first``), then those that resolve its curves' maxima;
        # ``sent`` is set once those are sent too (or none are to be).
        try:
            found = sweep(group, rtol=rtol, executor=first, workers=workers,
                          progress=progress, time_limit=time_limit)
            refined = [point for medium, amplitude, k, n in peak_points(found)
                       for point in grid(medium, amplitude, [k], links=(n,))]
            if not refined:
                return found
            then = executor if sent is None or executor is None else _Counted(
                executor, len(plan(list(dict.fromkeys(refined)))), sent)
            return found + sweep(refined, rtol=rtol, executor=then, workers=workers,
                                 progress=progress, time_limit=time_limit)
        finally:
            if sent is not None:
                sent.set()

    groups = _groups(points)
    if executor is None or len(groups) == 1:
        found = [row for group in groups for row in curve_rows(group)]
    else:
        # Each dear curve (the first groups) alone, its maxima refined as soon as its own
        # points are in; the rest once those are sent. The pool runs its tasks in the order
        # sent: the dear points first, the cheap ones last, where they fill both workers.
        # One sweep after another left a worker idle at each end.
        dear = [threading.Event() for _ in groups[:-1]]
        # A process pool forks its workers at its first task: here, not in a thread.
        executor.submit(int).result()
        threads = ThreadPoolExecutor(len(groups))
        try:
            jobs: list[Future] = []
            for i, group in enumerate(groups):
                if i == len(groups) - 1:
                    jobs.append(threads.submit(_when_set, dear, curve_rows, group))
                    break
                counted = _Counted(executor, len(plan(list(dict.fromkeys(group)))))
                jobs.append(threads.submit(curve_rows, group, counted, dear[i]))
                while not counted.all_sent.wait(0.05) and not jobs[-1].done():
                    pass
            found = [row for job in jobs for row in job.result()]
        finally:
            # Interrupted: not waiting here, so that the caller can stop the pool, which
            # ends the threads' sweeps too.
            threads.shutdown(wait=False, cancel_futures=True)
    by_key = {tuple(r[c] for c in KEY_COLUMNS): r for r in found}
    rows = [by_key[p.key(rtol)] for p in points]
    # In the order of one sweep and its refinement (the tables do not depend on it).
    rows += [by_key[point.key(rtol)] for medium, amplitude, k, n in peak_points(rows)
             for point in grid(medium, amplitude, [k], links=(n,))]
    return [{'medium': str(r['medium']), 'links': r['links'], 'b': r['b'], 'K': r['K'],
             'F': r['mean_thrust'],
             'F_rigid': rigid_chain_thrust(r['medium'], r['links'], r['b'], r['K']),
             'F_filament': filament.linear_thrust(r['b'], r['K']) if r['medium'] == 'viscous'
             else math.nan, 'status': r['status'], 'rtol': r['rtol'], 'error': r['error']}
            for r in rows]


def _groups(points: list[Point]) -> list[list[Point]]:
    """Split the points: each dear curve alone (granular, many links), dearest first; the rest."""
    dear: dict[int, list[Point]] = {}
    rest = []
    for p in points:
        if p.medium == 'granular' and p.links > DENSE_MAX_LINKS:
            dear.setdefault(p.links, []).append(p)
        else:
            rest.append(p)
    return [dear[n] for n in sorted(dear, reverse=True)] + ([rest] if rest else [])


def _when_set(events: list[threading.Event], fn: Callable[..., Any], *args: Any) -> Any:
    """Return ``fn(*args)`` once every one of ``events`` is set."""
    for event in events:
        event.wait()
    return fn(*args)


class _Counted(Executor):
    """An executor's ``submit``, with an event set once the first ``tasks`` have been sent."""

    def __init__(self, executor: Executor, tasks: int,
                 all_sent: threading.Event | None = None) -> None:
        self.executor = executor
        self.tasks = tasks
        self.all_sent = threading.Event() if all_sent is None else all_sent

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future = self.executor.submit(fn, *args, **kwargs)
        self.tasks -= 1
        if self.tasks <= 0:
            self.all_sent.set()
        return future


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
    result = minimize_scalar(lambda x: -filament.linear_thrust(b, math.exp(x)),
                             bounds=(math.log(1e-3), math.log(10.0)), method='bounded',
                             options={'xatol': 1e-8})
    return math.exp(result.x), -result.fun


def link_curves(table: list[dict[str, Any]], medium: str, b: float
                ) -> dict[int, list[np.ndarray]]:
    """Return ``{N: [K, F, F_rigid, F_filament]}`` of one panel, sorted by ``K``."""
    rows = [r for r in table if r['medium'] == medium and r['b'] == b]
    curves = {}
    for n in sorted({int(r['links']) for r in rows}):
        curve = sorted((r for r in rows if r['links'] == n), key=lambda r: r['K'])
        curves[n] = [np.array([r[c] for r in curve], dtype=float) for c in
                     ('K', 'F', 'F_rigid', 'F_filament')]
    return curves


def links_tables(table: list[dict[str, Any]], keys: KeyNumbers) -> dict[str, Table]:
    """
    Return the links figure's tables: the points, the located optima, the filament's theory.

    ``links_optima``: per medium and ``N`` at ``b = 1``, the maximum of the sampled curve
    (:func:`~flapper_ros.studies.figure_data.curve_optimum`), ``located`` 0 where a gap or
    the grid's end is beside the best point (then it is that point, drawn without a star);
    the filament's maximum as ``N = 0``.  ``links_filament``: the theory as drawn.
    """
    b = B_PAPER
    small_b = min(r['b'] for r in table)
    optima: dict[tuple[str, int], tuple[float, float, bool]] = {}
    incomplete: dict[tuple[str, int], str] = {}
    for medium in LINKS_MEDIA:
        for n, (k, f, _, _) in link_curves(table, medium, b).items():
            optima[medium, n] = curve_optimum(k, f)
            failed = int(np.count_nonzero(~np.isfinite(f)))
            if failed:
                incomplete[medium, n] = f'{failed} of {len(f)} points without a result'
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
    amplitudes = sorted({b, small_b})
    if small_b != b:
        n = max(n for m, n in optima if m == 'viscous')
        k, f, _, theory = link_curves(table, 'viscous', small_b)[n]
        keys.add(f'links viscous b={small_b:g} N={n} max |F/F_filament - 1|',
                 float(np.nanmax(np.abs(f / theory - 1.0))), '', 'O(1/N)')
    k_all = [r['K'] for r in table]
    fine = np.geomspace(min(k_all), max(k_all), 300)
    optimum_rows = [(m, n, *optimum[:2], int(optimum[2])) for (m, n), optimum in optima.items()]
    optimum_rows.append(('viscous', 0, k_f, f_f, 1))
    return {
        'links': (LINKS_COLUMNS, [[r[c] for c in LINKS_COLUMNS] for r in table]),
        'links_optima': (('medium', 'links', 'K_optimum', 'F_optimum', 'located'),
                         optimum_rows),
        'links_filament': (('b', 'K', 'F_filament'), [
            (amplitude, x, filament.linear_thrust(amplitude, x))
            for amplitude in amplitudes for x in fine]),
    }
