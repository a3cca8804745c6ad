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
``flapper sweep``: the mean thrust ``F`` over a grid of flappers, as CSV or Parquet.

The command line of :func:`flapper_ros.studies.sweep.sweep`.  Each model option takes any
number of values or ``START:STOP:COUNT[:log]`` ranges (``--links``: integers, chains of N links
with uniform springs), and the grid is every combination.
Rows go to a ``--out`` file as they arrive (a sweep started again on that file computes only
what it lacks); to a stream (``--out -`` for stdout, or a FIFO) as CSV when all are done,
as they do without ``--out``.  Status 0 when every point was computed, 1 when some failed
(their reason in the ``status`` column), 2 for bad options.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import stat
import sys
import time
from typing import Any

from flapper_ros.cli import options
from flapper_ros.cli.exits import FAILURE, run_command, SUCCESS
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.studies.sweep import COLUMNS, grid, METHODS, STROKE_MIN_POINTS, sweep
from flapper_ros.system.files import check_output, STDOUT, write_output

PROG = 'flapper sweep'


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description='Mean propulsive force F over a grid of (medium, b, K, links, '
                    'coefficients). '
                    'Each VALUE is a number or START:STOP:COUNT[:log]; the grid is every '
                    'combination.')
    options.add_model_options(p, grid=True)
    p.add_argument('--method', choices=METHODS, default='auto',
                   help='core: one mean_thrust per point (a chain: the chain core); stroke: '
                        'one table per granular one-link K for all b; auto (default): stroke '
                        f'where such a K has >= {STROKE_MIN_POINTS} b values')
    p.add_argument('--time-limit', type=float, metavar='SECONDS',
                   help='CPU time a point may take; beyond it the point is recorded as '
                        'failed (default: no limit; not applied on a Dask cluster)')
    p.add_argument('--out', help='output .csv or .parquet file, resumed if it exists; or a '
                                 'stream (-, a FIFO) for CSV (default: CSV on stdout)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='run on a Dask cluster (scheduler address, e.g. tcp://host:8786); '
                        'needs flapper_ros[distributed]')
    options.add_pool_options(p)
    return p


def _client(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError as err:
        raise ConfigurationError(
            "--scheduler needs Dask: pip install 'flapper_ros[distributed]'") from err
    return Client(address)


def _csv(rows: list[dict[str, Any]]) -> bytes:
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow(['' if row[c] is None else row[c] for c in COLUMNS])
    return text.getvalue().encode()


def _is_stream(out: str | None) -> bool:
    """Whether ``--out`` names a stream, written once, rather than a resumable file."""
    if out is None or out == STDOUT:
        return True
    try:
        return not stat.S_ISREG(os.stat(out).st_mode)
    except FileNotFoundError:
        return False


def _run(args: argparse.Namespace) -> int:
    options.check_pool_options(args)
    stream = STDOUT if args.out is None else args.out if _is_stream(args.out) else None
    if stream is None:
        check_output(args.out)  # a missing directory is an error now, not after the work
    axes = options.model_values(args)
    points = grid(axes['medium'], axes['b'], axes['K'], ratio=axes['ratio'],
                  gamma0=axes['gamma0'], drag_ratio=axes['drag_ratio'],
                  waveform=args.waveform, links=axes['links'])
    client = executor = None
    start = time.perf_counter()
    try:
        if args.scheduler:
            client = _client(args.scheduler)
            executor = client.get_executor()
        rows = sweep(points, rtol=args.rtol, method=args.method, executor=executor,
                     workers=args.workers, output=None if stream else args.out,
                     progress=not args.no_progress, time_limit=args.time_limit)
    finally:
        if client is not None:
            client.close()
    seconds = time.perf_counter() - start
    if stream is not None:
        write_output(stream, _csv(rows))
    ok = [r for r in rows if r['status'] == 'ok']
    summary = (f'{len(rows)} point{"" if len(rows) == 1 else "s"} in {seconds:.2f} s, '
               f'{len(rows) - len(ok)} failed')
    if ok:
        best = max(ok, key=lambda r: r['mean_thrust'])
        chain = f", {best['links']} links" if best['links'] != 1 else ''
        summary += (f"; largest F = {best['mean_thrust']:.6g} at {best['medium']} "
                    f"b = {best['b']:.6g}, K = {best['K']:.6g}{chain}")
    if args.out is not None:
        summary += f'; written to {args.out}'
    (sys.stderr if stream == STDOUT else sys.stdout).write(summary + '\n')
    return SUCCESS if len(ok) == len(rows) else FAILURE


def main(argv: list[str] | None = None) -> int:
    """Run ``flapper sweep``; return the exit status."""
    args = parser().parse_args(argv)
    return run_command(PROG, lambda: _run(args))


if __name__ == '__main__':
    sys.exit(main())
