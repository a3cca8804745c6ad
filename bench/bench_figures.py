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

(a) ``flapper figures`` at full size and with ``--quick``, each a process of its own: wall
    and CPU time (the process and its pool), and as ratios to the same command of the
    baseline commit (``--baseline``, by default :data:`BASELINE`, main before this wave:
    ``git archive`` of it into a temporary folder, run there, numba's cache warmed by a
    first ``--quick`` run); goal: full size in 5 s wall on 2 cores;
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
(f) with ``--links``: ``flapper figures links`` (chains of N = 1, 2, 5, 20 links) as in (a),
    against the baseline; goal 15 s wall, every point with a result.

Timings are wall-clock on a machine that may be shared: read the ratios, taken minutes apart.
"""

from __future__ import annotations

import argparse
from concurrent.futures import Executor
import importlib.util
import json
import os
from pathlib import Path
import resource
import subprocess
import sys
import tempfile
import time

from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.thrust import mean_thrust
from flapper_ros.studies.figure_data import read_csv
from flapper_ros.studies.sweep import grid, sweep
import numpy as np

HERE = Path(__file__).resolve().parent
# main before wave 6 of issue 23 (the figures in 6.3-7.4 s idle, links 23 s): the default
# baseline of (a) and (f); bedb9da2c428df3c2da51c97d8f3cfffe6d5570c is main before wave 5
# (8.4 s), af579dc998598163c4291b8506efc94c3432b07e before wave 4 (14.7 s).
BASELINE = '7756239119c59e3007edc104d8f108f60025cf81'
COMMAND = 'import sys; from flapper_ros.cli.main import main; sys.exit(main(sys.argv[1:]))'
RTOL = 1e-4
B_AXIS = np.geomspace(0.1, 100.0, 100)
K_AXIS = np.geomspace(0.05, 20.0, 100)
FLOOR = 1e-3 * GranularMedium().max_torque  # mean_thrust's, in the default medium


def clock(function):
    start = time.perf_counter()
    result = function()
    return time.perf_counter() - start, result


def goal_met(met: bool) -> str:
    return 'MET' if met else 'NOT MET'


def run_figures(tree: Path, args: list[str], out: Path) -> tuple[float, float]:
    """Run ``flapper figures ARGS`` from the package in ``tree``; return wall and CPU [s]."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    # In tree: ``python -c`` puts the working directory first on its path, before PYTHONPATH
    # (from the repository's root, the baseline ran this tree's package).
    subprocess.run([sys.executable, '-c', COMMAND, 'figures', *args, '--out', str(out),
                    '--no-progress'], env=env, cwd=tree, check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def baseline_tree(folder: Path, commit: str = BASELINE) -> Path | None:
    """Extract ``commit``'s package into ``folder``; ``None`` without git history."""
    try:
        archive = subprocess.run(['git', '-C', str(HERE.parent), 'archive', commit,
                                  'flapper_ros'], check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    folder.mkdir()
    subprocess.run(['tar', '-x', '-C', str(folder)], input=archive, check=True)
    return folder


def compare(label: str, args: list[str], base: Path | None, goal: float | None,
            work: Path, repeat: int = 1) -> Path:
    """Time a ``flapper figures`` command here and at the baseline in turn; print the ratios."""
    out = Path(tempfile.mkdtemp(prefix='bench_figures_', dir=work))
    for _ in range(repeat):
        wall, cpu = run_figures(HERE.parent, args, out / 'new')
        line = f'    {label:<13}: {wall:6.1f} s wall, {cpu:6.1f} s CPU'
        if base is not None:
            old_wall, old_cpu = run_figures(base, args, out / 'old')
            line += (f'; baseline {old_wall:6.1f} s wall, {old_cpu:6.1f} s CPU: ratio '
                     f'{wall / old_wall:.2f} wall, {cpu / old_cpu:.2f} CPU')
        if goal is not None:
            line += f'   goal < {goal:g} s: {goal_met(wall < goal)}'
        print(f'{line} (load {os.getloadavg()[0]:.1f})')
    return out / 'new'


def bench_figures(base: Path | None, work: Path, commit: str, repeat: int = 1) -> None:
    print(f'(a) flapper figures, against {commit[:7]} in the same run (load average '
          f'{os.getloadavg()[0]:.1f})')
    compare('full size', [], base, 5.0, work, repeat)
    compare('--quick', ['--quick'], base, None, work, repeat)


def bench_links(base: Path | None, work: Path, commit: str, repeat: int = 1) -> None:
    print(f'(f) flapper figures links, against {commit[:7]} in the same run')
    out = compare('links', ['links'], base, 15.0, work, repeat)
    keys = {r['name']: r['value'] for r in read_csv(out / 'links_key_numbers.csv')}
    print(f"    {keys['links granular points without a result']:.0f} granular points without "
          'a result')


class _Timed(Executor):
    """A pool whose tasks append ``[pid, name, start, end, CPU]`` to a file as they end."""

    def __init__(self, pool: Executor, log: Path) -> None:
        self.pool, self.log = pool, log

    def submit(self, fn, /, *args, **kwargs):
        return self.pool.submit(_timed_task, self.log, fn, args)

    def shutdown(self, *args, **kwargs):
        return self.pool.shutdown(*args, **kwargs)


def _task_name(fn, args) -> str:
    name = getattr(fn, '__name__', str(fn))
    if name in ('core_task', 'stroke_task'):
        p = args[0][0]
        return f'{name} {p.medium.value} N={p.links} K={p.K:.3g} ({len(args[0])} points)'
    return f'{name} {args[0]}' if name == 'draw' else name


def _timed_task(log: Path, fn, args):
    start, cpu = time.time(), time.process_time()
    result = fn(*args)
    with open(log, 'a') as f:
        f.write(json.dumps([os.getpid(), _task_name(fn, args), start, time.time(),
                            time.process_time() - cpu]) + '\n')
    return result


def timeline(figures: str, work: Path) -> None:
    """Run ``flapper figures`` here, in this process; print each task on its worker."""
    from flapper_ros.studies import figures as driver
    from flapper_ros.system import pool

    log = work / 'timeline.jsonl'
    driver.process_pool = lambda n: _Timed(pool.process_pool(n), log)
    driver.stop_pool = lambda timed: pool.stop_pool(timed.pool)
    start = time.time()
    driver.make_figures(work / 'timeline', figures=(figures,), progress=False, echo=False)
    wall = time.time() - start
    own = resource.getrusage(resource.RUSAGE_SELF)
    workers = resource.getrusage(resource.RUSAGE_CHILDREN)
    rows = sorted((json.loads(line) for line in log.read_text().splitlines()),
                  key=lambda r: r[2])
    pids = sorted({r[0] for r in rows})
    print(f'flapper figures {figures}: {wall:.2f} s wall; CPU: this process '
          f'{own.ru_utime + own.ru_stime:.2f} s, workers '
          f'{workers.ru_utime + workers.ru_stime:.2f} s; first task at {rows[0][2] - start:.2f} s'
          f' (load {os.getloadavg()[0]:.1f})')
    for i, pid in enumerate(pids):
        mine = [r for r in rows if r[0] == pid]
        print(f'  worker {i}: tasks {sum(r[4] for r in mine):.2f} s CPU, last ends at '
              f'{mine[-1][3] - start:.2f} s')
    for pid, name, begin, end, cpu in rows:
        if cpu >= 0.1:
            print(f'  {pids.index(pid)} {begin - start:7.2f} {end - start:7.2f} s, '
                  f'{cpu:5.2f} s CPU  {name}')


def bench_grid() -> float:
    points = grid('granular', B_AXIS, K_AXIS)
    workers = os.cpu_count() or 1
    print(f'(b) {len(points)}-point (b, K_g) grid, rtol {RTOL:g}, stroke method')
    pooled, _ = clock(lambda: sweep(points, rtol=RTOL, method='stroke', progress=False))
    serial, _ = clock(lambda: sweep(points, rtol=RTOL, method='stroke', workers=1,
                                    progress=False))
    print(f'    {workers} workers: {pooled:6.1f} s   goal < 60 s: {goal_met(pooled < 60.0)}')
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
    parser.add_argument('--no-baseline', action='store_true',
                        help='skip (e) and the baseline commit of (a) and (f)')
    parser.add_argument('--links', action='store_true', help='also time (f), minutes')
    parser.add_argument('--baseline', metavar='COMMIT', default=BASELINE,
                        help=f'the baseline commit of (a) and (f) (default {BASELINE[:7]})')
    parser.add_argument('--only-figures', action='store_true', help='only (a), and (f)')
    parser.add_argument('--only-links', action='store_true', help='only (f)')
    parser.add_argument('--timeline', choices=('paper', 'links'),
                        help='only: the tasks of flapper figures [links] on their workers, '
                             'with their CPU times (tasks of 0.1 s or more listed)')
    parser.add_argument('--repeat', type=int, default=1, metavar='N',
                        help='time (a) and (f) N times, this tree and the baseline in turn')
    args = parser.parse_args()
    start = time.perf_counter()
    if args.timeline:
        with tempfile.TemporaryDirectory() as folder:
            timeline(args.timeline, Path(folder))
        return
    with tempfile.TemporaryDirectory() as folder:
        base = None if args.no_baseline else baseline_tree(Path(folder) / 'baseline',
                                                           args.baseline)
        links = args.links or args.only_links
        for tree in (HERE.parent, base):  # a cold numba cache: compile once, untimed
            if tree is not None:
                run_figures(tree, ['--quick'], Path(folder) / 'warm')
                if links:  # the chains' kernels too
                    run_figures(tree, ['links', '--quick'], Path(folder) / 'warm')
        if not args.only_links:
            bench_figures(base, Path(folder), args.baseline, args.repeat)
        if links:
            bench_links(base, Path(folder), args.baseline, args.repeat)
    if args.only_figures or args.only_links:
        print(f'total {time.perf_counter() - start:.0f} s')
        return
    grid_time = bench_grid()
    bench_core(grid_time)
    bench_accuracy()
    if not args.no_baseline:
        bench_baseline(grid_time)
    print(f'total {time.perf_counter() - start:.0f} s')


if __name__ == '__main__':
    main()
