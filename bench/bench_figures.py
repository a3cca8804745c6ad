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
How fast ``flapper figures`` and a 100 x 100 ``(b, K_g)`` sweep run, against baselines.

Run ``python bench/bench_figures.py`` (a few minutes; ``--no-baseline`` skips the slowest
part).  In one run, on this machine, it prints:

(a) ``flapper figures`` at full size and with ``--quick``: wall time (goal: < 30 s);
(b) the 100 x 100 grid ``b in geomspace(0.1, 100)``, ``K_g in geomspace(0.05, 20)`` at
    ``rtol = 1e-4`` by :func:`flapper_ros.studies.sweep.sweep` (stroke method, a process pool over
    every core): wall time (goal: < 60 s), and serial, for the pool's speed-up;
(c) the core method (one :func:`mean_thrust` per point) on a 20 x 20 sub-grid, serial and
    pooled: its pool speed-up, and its time for all 10 000 points extrapolated, as a ratio to
    (b);
(d) the accuracy of (b): stroke against the core at ``rtol = 1e-8`` on a few grid points;
(e) the baseline of the physics issue (``bench/bench_physics.py``: fixed-step RK4,
    ``brentq`` and ``quad``, from the paper alone) on one grid point at 1e-4, its step count
    refined until it meets that, and its time for the grid extrapolated as a ratio to (b);
(f) with ``--links``: ``flapper figures links`` (chains of N = 1, 2, 5, 20 links), wall time
    and the granular points without a result (the time limit is CPU time per point).

Timings are wall-clock on a machine that may be shared: read the ratios, taken minutes apart.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
from pathlib import Path
import tempfile
import time

from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.thrust import mean_thrust
from flapper_ros.studies.figures import make_figures
from flapper_ros.studies.sweep import grid, sweep
import numpy as np

HERE = Path(__file__).resolve().parent
RTOL = 1e-4
B_AXIS = np.geomspace(0.1, 100.0, 100)
K_AXIS = np.geomspace(0.05, 20.0, 100)
FLOOR = 1e-3 * GranularMedium().max_torque  # mean_thrust's, in the default medium


def clock(function):
    start = time.perf_counter()
    result = function()
    return time.perf_counter() - start, result


def goal(met: bool) -> str:
    return 'MET' if met else 'NOT MET'


def bench_figures() -> None:
    print('(a) flapper figures')
    for quick in (False, True):
        with tempfile.TemporaryDirectory() as out:
            seconds, _ = clock(lambda: make_figures(out, quick=quick, progress=False,
                                                    echo=False))
        label = '--quick' if quick else 'full size'
        extra = f'   goal < 30 s: {goal(seconds < 30.0)}' if not quick else ''
        print(f'    {label:<9}: {seconds:6.1f} s{extra}')


def bench_links() -> None:
    print('(f) flapper figures links')
    with tempfile.TemporaryDirectory() as out:
        seconds, keys = clock(lambda: make_figures(out, figures=('links',), progress=False,
                                                   echo=False))
    print(f'    {seconds:6.1f} s wall; '
          f"{keys['links granular points without a result']:.0f} granular points without "
          'a result')


def bench_grid() -> float:
    points = grid('granular', B_AXIS, K_AXIS)
    workers = os.cpu_count() or 1
    print(f'(b) {len(points)}-point (b, K_g) grid, rtol {RTOL:g}, stroke method')
    pooled, _ = clock(lambda: sweep(points, rtol=RTOL, method='stroke', progress=False))
    serial, _ = clock(lambda: sweep(points, rtol=RTOL, method='stroke', workers=1,
                                    progress=False))
    print(f'    {workers} workers: {pooled:6.1f} s   goal < 60 s: {goal(pooled < 60.0)}')
    print(f'    serial   : {serial:6.1f} s   pool speed-up {serial / pooled:.2f}x '
          f'on {workers} cores')
    return pooled


def bench_core(grid_time: float) -> None:
    sub = grid('granular', B_AXIS[::5], K_AXIS[::5])
    print(f'(c) core method (mean_thrust per point) on a {len(sub)}-point sub-grid')
    pooled, _ = clock(lambda: sweep(sub, rtol=RTOL, method='core', progress=False))
    serial, _ = clock(lambda: sweep(sub, rtol=RTOL, method='core', workers=1,
                                    progress=False))
    full = pooled * len(B_AXIS) * len(K_AXIS) / len(sub)
    print(f'    pooled {pooled:6.2f} s, serial {serial:6.2f} s: pool speed-up '
          f'{serial / pooled:.2f}x; {1e3 * serial / len(sub):.1f} ms per point serial')
    print(f'    the 10 000-point grid by the core: ~{full:.0f} s pooled, '
          f'{full / grid_time:.1f}x the stroke method')


def bench_accuracy() -> None:
    print('(d) stroke method against the core at rtol 1e-8 (error relative to '
          'max(|F|, 1e-3 J_max))')
    worst, compared, failures = 0.0, 0, []
    for k in (K_AXIS[0], K_AXIS[40], K_AXIS[99]):
        bs = [B_AXIS[0], B_AXIS[50], B_AXIS[99]]
        for b, state in zip(bs, stroke_thrust(k, bs, rtol=RTOL)):
            try:
                ref = mean_thrust('granular', b, k, rtol=1e-8, max_steps=1 << 18).mean_thrust
            except (ValueError, RuntimeError) as err:  # the reference itself failed
                failures.append(f'b={b:g} K={k:g}: {type(err).__name__}: {err}')
                continue
            compared += 1
            worst = max(worst, abs(state.mean_thrust - ref) / max(abs(ref), FLOOR))
    print(f'    largest error on {compared} points: {worst:.1e} (asked {RTOL:g})')
    for failure in failures:
        print(f'    core reference failed at {failure}')


def bench_baseline(grid_time: float) -> None:
    spec = importlib.util.spec_from_file_location('bench_physics', HERE / 'bench_physics.py')
    physics = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(physics)
    b, k = 1.0, 1.3
    print(f'(e) baseline (RK4 + brentq + quad) at b = {b:g}, K_g = {k:g}, to {RTOL:g}')
    exact = mean_thrust('granular', b, k, rtol=1e-9).mean_thrust
    for n in physics.step_ladder():
        try:
            seconds, (value, periods) = clock(lambda: physics.Baseline(b, k).mean_thrust(n))
        except physics.BaselineError:
            continue
        if abs(value - exact) <= RTOL * abs(exact):
            break
    print(f'    {n} steps/period x {periods} periods: {seconds:.2f} s per point')
    full = seconds * len(B_AXIS) * len(K_AXIS) / (os.cpu_count() or 1)
    print(f'    the grid by the baseline, on every core: ~{full / 3600:.1f} h '
          f'(a lower bound: b = 1, K_g = 1.3 is among its easy points), '
          f'{full / grid_time:.0f}x the stroke method')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--no-baseline', action='store_true', help='skip (e)')
    parser.add_argument('--links', action='store_true', help='also time (f), minutes')
    args = parser.parse_args()
    start = time.perf_counter()
    bench_figures()
    grid_time = bench_grid()
    bench_core(grid_time)
    bench_accuracy()
    if not args.no_baseline:
        bench_baseline(grid_time)
    if args.links:
        bench_links()
    print(f'total {time.perf_counter() - start:.0f} s')


if __name__ == '__main__':
    main()
