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
Mean thrust ``F`` over a grid of flappers, on every core or on a cluster.

:func:`grid` spans the points (medium, ``b``, ``K``, the number of links, the medium's
coefficients, and one drive waveform);
:func:`sweep` computes them with a process pool, or with any
:class:`concurrent.futures.Executor` given to it, such as Dask's
``distributed.Client(...).get_executor()``, so the same call runs beyond one machine.  Rows are
appended to a CSV file (or journalled and written as Parquet) as they arrive, and a sweep
started again on the same file computes only the points it lacks.

Two methods: ``core`` is :func:`flapper_ros.core.thrust.mean_thrust`, one point at a time
(for a chain of ``links > 1``, :func:`flapper_ros.core.chain.chain_mean_thrust`, method
``chain`` in the rows); ``stroke`` is :func:`flapper_ros.core.stroke.stroke_thrust`, all the
``b`` of a granular one-link ``K`` from one tabulated stroke.  A point can be given a limit
of CPU time (:func:`cpu_time_limit`), past which it is recorded as failed.  The command line
is :mod:`flapper_ros.cli.sweep`.
"""

from __future__ import annotations

from concurrent.futures import as_completed, Executor, Future
import contextlib
import csv
from dataclasses import dataclass
import itertools
import math
import operator
import os
from pathlib import Path
import signal
import threading
import time
from types import FrameType
from typing import Any, Callable, Iterable, Iterator, Sequence, TextIO, TypedDict

from flapper_ros.core import chain
from flapper_ros.core.errors import ConfigurationError, FlapperError
from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, Medium, RATIO
from flapper_ros.core.stepper import orbit_violation
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.thrust import make_model, mean_thrust, SteadyState
from flapper_ros.core.waveform import Waveform
from flapper_ros.system.files import check_output, write_output
from flapper_ros.system.pool import process_pool, stop_pool
from tqdm import tqdm

METHODS = ('auto', 'core', 'stroke')
# The columns of a sweep's output; the first nine identify a point.
COLUMNS = ('medium', 'b', 'K', 'links', 'ratio', 'gamma0', 'drag_ratio', 'waveform', 'rtol',
           'mean_thrust', 'theta_amplitude', 'error', 'resolution', 'method', 'status',
           'seconds')
KEY_COLUMNS = COLUMNS[:9]
_INTEGERS = {'links', 'resolution'}
_FLOATS = {'b', 'K', 'ratio', 'gamma0', 'drag_ratio', 'rtol', 'mean_thrust',
           'theta_amplitude', 'error', 'seconds'}
# A granular K with at least this many b values goes to the stroke method under 'auto'.
STROKE_MIN_POINTS = 4


class MediumCoefficients(TypedDict, total=False):
    """The medium's keyword arguments of ``mean_thrust`` that apply to a point."""

    ratio: float
    gamma0: float
    drag_ratio: float


@dataclass(frozen=True)
class Point:
    """
    One flapper of a sweep, dimensionless; validated on construction.

    ``links``: the rigid links of the chain (:mod:`flapper_ros.core.chain`, uniform springs;
    1 is the paper's flapper), ``K`` the filament's stiffness as the chain reads it.  The
    coefficients that do not apply to the medium are ``None``: ``drag_ratio`` for a
    granular medium, ``ratio`` (``C_S/C_F``) and ``gamma0`` [rad] for a viscous fluid.
    ``waveform``: the drive, as :meth:`Waveform.parse <flapper_ros.core.waveform.Waveform.parse>`
    reads it (``sine``, ``triangle``, ``tanh:S``), kept in its printed form.
    """

    medium: Medium
    b: float
    K: float  # noqa: N815 (the paper's name)
    ratio: float | None = None
    gamma0: float | None = None
    drag_ratio: float | None = None
    waveform: str = 'sine'
    links: int = 1

    def __post_init__(self) -> None:
        medium = Medium.of(self.medium)
        object.__setattr__(self, 'medium', medium)
        object.__setattr__(self, 'waveform', str(Waveform.parse(str(self.waveform))))
        coefficients: dict[str, float | None]
        if medium is Medium.GRANULAR:
            coefficients = {'ratio': RATIO if self.ratio is None else float(self.ratio),
                            'gamma0': GAMMA0 if self.gamma0 is None else float(self.gamma0),
                            'drag_ratio': None}
        else:
            coefficients = {'ratio': None, 'gamma0': None,
                            'drag_ratio': DRAG_RATIO if self.drag_ratio is None
                            else float(self.drag_ratio)}
        for name, value in coefficients.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, 'b', float(self.b))
        object.__setattr__(self, 'K', float(self.K))
        make_model(medium, self.b, self.K, **self.coefficients)  # raises ConfigurationError
        try:
            object.__setattr__(self, 'links', operator.index(self.links))
        except TypeError:
            raise ConfigurationError(f'links must be an integer, got {self.links!r}') from None
        if self.links != 1:
            self.chain()  # validates links
            if self.waveform != 'sine':
                raise ConfigurationError(
                    f'a chain (links > 1) has the sine drive only, got {self.waveform!r}')

    def chain(self) -> chain.ChainModel:
        """Return the point's chain model (:func:`~flapper_ros.core.chain.chain_model`)."""
        return chain.chain_model(self.medium, self.b, self.K, self.links, **self.coefficients)

    @property
    def drive(self) -> Waveform:
        """Return the point's drive waveform."""
        return Waveform.parse(self.waveform)

    @property
    def coefficients(self) -> MediumCoefficients:
        """Return the keyword arguments of :func:`~flapper_ros.core.thrust.mean_thrust`."""
        # __post_init__ set the coefficients of the point's medium.
        if self.medium is Medium.GRANULAR:
            assert self.ratio is not None and self.gamma0 is not None
            return {'ratio': self.ratio, 'gamma0': self.gamma0}
        assert self.drag_ratio is not None
        return {'drag_ratio': self.drag_ratio}

    def key(self, rtol: float) -> tuple:
        return (self.medium, self.b, self.K, self.links, self.ratio, self.gamma0,
                self.drag_ratio, self.waveform, float(rtol))


def grid(medium: str | Iterable[str] = Medium.GRANULAR, b: float | Iterable[float] = 1.0,
         K: float | Iterable[float] = 1.0, *,  # noqa: N803
         ratio: float | Iterable[float] = RATIO, gamma0: float | Iterable[float] = GAMMA0,
         drag_ratio: float | Iterable[float] = DRAG_RATIO,
         waveform: Waveform | str = 'sine', links: int | Iterable[int] = 1) -> list[Point]:
    """
    Return the Cartesian product of the values given, one :class:`Point` each, no repeats.

    Each argument is one value or an iterable of values.  Coefficients that do not apply to
    a medium are dropped for it, so a granular point appears once however many
    ``drag_ratio`` values are given.

    :raises ValueError: if any point is out of the model's domain.
    """
    def values(x: Any) -> list:
        return [x] if isinstance(x, (str, int, float)) else list(x)

    points: dict[Point, None] = {}
    for m, n, bb, kk, r, g, d in itertools.product(
            values(medium), values(links), values(b), values(K), values(ratio), values(gamma0),
            values(drag_ratio)):
        if Medium.of(m) is Medium.GRANULAR:
            points[Point(m, bb, kk, ratio=r, gamma0=g, waveform=str(waveform), links=n)] = None
        else:
            points[Point(m, bb, kk, drag_ratio=d, waveform=str(waveform), links=n)] = None
    return list(points)


# --- running a sweep -----------------------------------------------------------------------

class TimeLimitError(FlapperError):
    """A point used up its CPU time (:func:`cpu_time_limit`)."""


@contextlib.contextmanager
def cpu_time_limit(seconds: float | None) -> Iterator[None]:
    """
    Raise :class:`TimeLimitError` in the block once this process has spent ``seconds`` of CPU.

    CPU time (``ITIMER_VIRTUAL``), not wall time: on a loaded machine a point gets the same
    computation.  The core catches only ``SolverError``, so the error ends the point's
    computation, wherever it is.  Only in the main thread (signals are delivered there; a
    Dask worker's threads run without a limit); ``None``: no limit.
    """
    if seconds is None or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum: int, frame: FrameType | None) -> None:
        # Compiled kernels call back into Python (numba's unpickling of constants); an
        # error raised there comes out as a SystemError.  Try again just after.
        while frame is not None:
            if f'{os.sep}numba{os.sep}' in frame.f_code.co_filename:
                signal.setitimer(signal.ITIMER_VIRTUAL, 1e-3)
                return
            frame = frame.f_back
        raise TimeLimitError(f'no result within {seconds:g} s of CPU time')

    previous = signal.signal(signal.SIGVTALRM, expire)
    signal.setitimer(signal.ITIMER_VIRTUAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_VIRTUAL, 0.0)
        signal.signal(signal.SIGVTALRM, previous)


def _row(point: Point, rtol: float, state: SteadyState | chain.ChainSteadyState | None,
         method: str, seconds: float, status: str = 'ok') -> dict[str, Any]:
    row = dict(zip(KEY_COLUMNS, point.key(rtol)))
    if state is None:
        row.update(mean_thrust=math.nan, theta_amplitude=math.nan, error=math.nan,
                   resolution=0)
    else:
        # A chain has an angle per link: the one-link column has no value for it.
        amplitude = getattr(state, 'theta_amplitude', math.nan)
        row.update(mean_thrust=state.mean_thrust, theta_amplitude=amplitude,
                   error=state.error, resolution=state.steps_per_period)
    row.update(method=method, status=status, seconds=seconds)
    return row


def _checked_row(point: Point, rtol: float, state: SteadyState, method: str,
                 seconds: float) -> dict[str, Any]:
    """Return the row of a solved point, or an error row if it breaks the model's bounds."""
    violation = orbit_violation(point.medium, point.b, point.K, state.mean_thrust,
                                state.theta_amplitude, point.drive.peak_velocity)
    if violation is not None:
        return _row(point, rtol, None, method, seconds, f'failed: UnphysicalState: {violation}')
    return _row(point, rtol, state, method, seconds)


def core_task(points: Sequence[Point], rtol: float, time_limit: float | None = None
              ) -> list[dict[str, Any]]:
    """
    Compute each point with :func:`~flapper_ros.core.thrust.mean_thrust`; one row each.

    A chain (``links > 1``) with :func:`flapper_ros.core.chain.chain_mean_thrust`, method
    ``chain``.  ``time_limit``: CPU seconds per point (:func:`cpu_time_limit`).
    """
    rows = []
    for point in points:
        method = 'core' if point.links == 1 else 'chain'
        start = time.perf_counter()
        try:
            with cpu_time_limit(time_limit):
                if point.links == 1:
                    state = mean_thrust(point.medium, point.b, point.K, rtol=rtol,
                                        waveform=point.drive, **point.coefficients)
                else:
                    links = chain.chain_mean_thrust(point.chain(), rtol=rtol)
        except (FlapperError, ValueError, ArithmeticError) as err:
            # The point was validated when made, so any of these is the solver failing on
            # it (scipy's root finders raise ValueError, numpy ArithmeticError) or its time
            # running out: record it and go on, as one bad point must not cost a long sweep.
            rows.append(_row(point, rtol, None, method, time.perf_counter() - start,
                             f'failed: {type(err).__name__}: {err}'))
            continue
        seconds = time.perf_counter() - start
        # The one-link bounds of orbit_violation have no chain counterpart to check.
        rows.append(_checked_row(point, rtol, state, method, seconds) if point.links == 1
                    else _row(point, rtol, links, method, seconds))
    return rows


def stroke_task(points: Sequence[Point], rtol: float, time_limit: float | None = None
                ) -> list[dict[str, Any]]:
    """
    Compute granular points that share ``K`` and the medium with :func:`stroke_thrust`.

    ``time_limit``: CPU seconds for the task, one stroke table (:func:`cpu_time_limit`).
    """
    first = points[0]
    assert first.ratio is not None and first.gamma0 is not None  # granular: set by Point
    start = time.perf_counter()
    try:
        with cpu_time_limit(time_limit):
            states = stroke_thrust(first.K, [p.b for p in points], ratio=first.ratio,
                                   gamma0=first.gamma0, rtol=rtol, waveform=first.drive)
    except (FlapperError, ValueError, ArithmeticError) as err:  # as in core_task
        seconds = (time.perf_counter() - start) / len(points)
        status = f'failed: {type(err).__name__}: {err}'
        return [_row(p, rtol, None, 'stroke', seconds, status) for p in points]
    seconds = (time.perf_counter() - start) / len(points)
    return [_checked_row(p, rtol, s, 'stroke', seconds) for p, s in zip(points, states)]


# Estimated serial work [s] below which a sweep runs in this process: each worker of a pool
# imports the package and loads the compiled kernels first, some 0.7 s of CPU time.
POOL_MIN_SECONDS = 1.0


def _cost(task: tuple[Callable, tuple[Point, ...]]) -> float:
    """Guess a task's run time [s] at rtol 1e-4: to start the long ones first, or no pool."""
    fn, points = task
    if fn is stroke_task:
        # One table for all the b (10 ms), then each b's orbit and integral.
        return 0.01 + 5e-4 * len(points)
    p = points[0]
    if p.links == 1:
        # One compiled pass per Newton step (core/orbit_pass.py): about 1 ms at b = 1 in
        # granular media (half that in viscous fluids, no balance to solve), more away from
        # K ~ 1 (stiff swings, slow orbits) and with |b| (more steps).
        base = 1e-3 if p.medium == 'granular' else 5e-4
        return base * (1.0 + abs(math.log10(p.K))) * max(1.0, abs(p.b))
    if p.medium == 'viscous':
        return 0.01 * p.links
    # Granular chains get dearer away from K_g ~ 1 and b ~ 1 (stiffness, small orbits), and
    # by more than their links (Newton on N rates, more steps).
    return 0.04 * p.links ** 1.5 * (1.0 + abs(math.log10(p.K))
                                    + 0.5 * abs(math.log10(abs(p.b) or 1.0)))


def plan(points: Sequence[Point], method: str = 'auto', chunk: int = 1
         ) -> list[tuple[Callable, tuple[Point, ...]]]:
    """
    Split the points into tasks ``(function, points)``, dearest first.

    ``stroke`` puts each granular one-link ``(K, ratio, gamma0, waveform)`` into one task of
    :func:`stroke_task`;
    ``auto`` does so when it has at least :data:`STROKE_MIN_POINTS` amplitudes, and sends the
    rest, and every chain, to :func:`core_task` in ``chunk``-point tasks.
    """
    if method not in METHODS:
        raise ConfigurationError(f'method must be one of {", ".join(METHODS)}, got {method!r}')
    if not (isinstance(chunk, int) and chunk >= 1):
        raise ConfigurationError(f'chunk must be an integer >= 1, got {chunk!r}')
    groups: dict[tuple, list[Point]] = {}
    singles: list[Point] = []
    for p in points:
        if p.medium == 'granular' and p.links == 1 and method != 'core':
            groups.setdefault((p.K, p.ratio, p.gamma0, p.waveform), []).append(p)
        elif method == 'stroke':
            raise ConfigurationError(
                'method stroke applies to granular media and one link only, got '
                f'a {p.links}-link {Medium.of(p.medium).value} point')
        else:
            singles.append(p)
    tasks: list[tuple[Callable, tuple[Point, ...]]] = []
    for members in groups.values():
        if method == 'stroke' or len(members) >= STROKE_MIN_POINTS:
            tasks.append((stroke_task, tuple(members)))
        else:
            singles.extend(members)
    singles.sort(key=lambda p: _cost((core_task, (p,))), reverse=True)
    tasks += [(core_task, tuple(singles[i:i + chunk])) for i in range(0, len(singles), chunk)]
    tasks.sort(key=lambda t: _cost(t) * len(t[1]) if t[0] is core_task else _cost(t),
               reverse=True)
    return tasks


def _parse(name: str, text: str) -> Any:
    if name in _INTEGERS:
        return int(text)
    if name in _FLOATS:
        return None if text == '' else float(text)
    return text


class _Output:
    """
    A sweep's output file: rows appended and flushed as they arrive, read back to resume.

    A ``.csv`` file is written in place.  A ``.parquet`` file cannot be appended to, so rows
    go to a journal ``FILE.partial.csv`` beside it, which :meth:`close` merges into the
    Parquet file (written whole) and removes.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in ('.csv', '.parquet'):
            raise ConfigurationError(f'output must end in .csv or .parquet, got {str(path)!r}')
        self.parquet = suffix == '.parquet'
        if self.parquet:
            try:
                import pyarrow  # noqa: F401
            except ImportError as err:
                raise ConfigurationError('Parquet output needs pyarrow: pip install '
                                         "'flapper_ros[parquet]', or write .csv") from err
        self.journal = self.path.with_name(self.path.name + '.partial.csv') if self.parquet \
            else self.path
        self._file: TextIO | None = None

    def existing(self) -> list[dict[str, Any]]:
        """Return the rows already written (Parquet file and journal)."""
        rows = []
        if self.parquet and self.path.exists():
            import pyarrow.parquet as pq

            rows += pq.read_table(self.path).to_pylist()
        if self.journal.exists() and self.journal.stat().st_size > 0:
            with open(self.journal, newline='') as f:
                reader = csv.reader(f)
                header = next(reader, None)
                if header is not None and tuple(header) != COLUMNS:
                    raise ConfigurationError(f'output {str(self.journal)!r} has columns {header}, '
                                             f'expected {list(COLUMNS)}')
                for values in reader:
                    if len(values) == len(COLUMNS):  # a line cut short by a kill is dropped
                        rows.append({c: _parse(c, v) for c, v in zip(COLUMNS, values)})
        return rows

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        if self._file is None:
            check_output(self.journal)  # no directory is made on the way
            fresh = not self.journal.exists() or self.journal.stat().st_size == 0
            if not fresh:
                self._drop_partial_line()
            self._file = open(self.journal, 'a', newline='')
            if fresh:
                csv.writer(self._file).writerow(COLUMNS)
        writer = csv.writer(self._file)
        for row in rows:
            writer.writerow(['' if row[c] is None else row[c] for c in COLUMNS])
        self._file.flush()

    def _drop_partial_line(self) -> None:
        """Cut a last line left unfinished (a killed sweep): rows are written whole."""
        with open(self.journal, 'rb+') as f:
            data = f.read()
            if not data.endswith(b'\n'):
                f.truncate(data.rfind(b'\n') + 1)

    def close(self, rows: list[dict[str, Any]] | None = None) -> None:
        """Close the journal; for Parquet, write ``rows`` (all of them) and drop it."""
        if self._file is not None:
            self._file.close()
            self._file = None
        if self.parquet and rows is not None:
            import pyarrow as pa
            import pyarrow.parquet as pq

            types = {c: pa.float64() if c in _FLOATS else
                     pa.int64() if c in _INTEGERS else pa.string() for c in COLUMNS}
            schema = pa.schema([(c, types[c]) for c in COLUMNS])
            table = pa.Table.from_pylist([{c: r[c] for c in COLUMNS} for r in rows],
                                         schema=schema)
            data = pa.BufferOutputStream()
            pq.write_table(table, data)
            write_output(self.path, data.getvalue().to_pybytes())
            self.journal.unlink(missing_ok=True)


def _load_kernels(tasks: Sequence[tuple[Callable, tuple[Point, ...]]]) -> None:
    """
    Load the one-link compiled kernels the tasks use here, once, before a pool forks.

    Forked workers inherit them instead of each loading them from numba's cache (some
    0.4 s of CPU time apiece before its first point); a worker started by a forkserver
    loads its own, as before.  A coarse point of each method is enough to load them.
    """
    if any(fn is stroke_task for fn, _ in tasks):
        stroke_thrust(1.3, [1.0], rtol=1e-2)
    if any(fn is core_task and points[0].links == 1 for fn, points in tasks):
        mean_thrust(Medium.GRANULAR, 1.0, 1.3, rtol=1e-2)


def sweep(points: Sequence[Point], *, rtol: float = 1e-4, method: str = 'auto',
          executor: Executor | None = None, workers: int | None = None,
          output: str | os.PathLike | None = None, progress: bool = True,
          chunk: int = 1, time_limit: float | None = None) -> list[dict[str, Any]]:
    """
    Compute the mean thrust at every point; return one row (a dict of :data:`COLUMNS`) each.

    :param rtol: accuracy of each ``F``, as for :func:`~flapper_ros.core.thrust.mean_thrust`.
    :param method: ``core``, ``stroke`` or ``auto`` (see :func:`plan`).
    :param executor: where the tasks run: any :class:`concurrent.futures.Executor` (a
        process pool, Dask's ``Client.get_executor()``, ...), left running afterwards.
        Without it, a process pool of ``workers`` processes (default: every core, unless
        the estimated work is below :data:`POOL_MIN_SECONDS`) is started and shut down;
        ``workers=1`` computes in this process.
    :param output: a ``.csv`` or ``.parquet`` file; rows are written as they arrive, and
        rows already in it (same point and ``rtol``) are returned, not computed again.
    :param progress: show a progress bar (on stderr).
    :param chunk: points per task for the core method (more means less overhead per task).
    :param time_limit: CPU seconds a point may take (a stroke task: its table) before it is
        recorded as failed (:func:`cpu_time_limit`); default none.
    :return: the rows in the order of ``points``; a point the solver failed on has
        ``mean_thrust`` NaN and its reason in ``status``.
    :raises ValueError: for a bad argument; nothing is computed then.
    """
    if not (isinstance(rtol, float) and math.isfinite(rtol) and rtol > 0.0):
        raise ConfigurationError(f'rtol must be a finite float > 0, got {rtol!r}')
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ConfigurationError(f'workers must be an integer >= 1, got {workers!r}')
    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0.0):
        raise ConfigurationError(f'time_limit must be finite and > 0, got {time_limit!r}')
    points = list(points)
    for p in points:
        if not isinstance(p, Point):
            raise ConfigurationError(f'points must be Point objects, got {type(p).__name__}')
    out = _Output(output) if output is not None else None
    done: dict[tuple, dict[str, Any]] = {}
    if out is not None:
        for row in out.existing():
            done[tuple(row[c] for c in KEY_COLUMNS)] = row
    todo = list({p: None for p in points if p.key(rtol) not in done})
    tasks = plan(todo, method, chunk)
    results: dict[tuple, dict[str, Any]] = {}
    pool = None
    if workers is None and sum(_cost(t) * (len(t[1]) if t[0] is core_task else 1)
                               for t in tasks) < POOL_MIN_SECONDS:
        workers = 1  # less work than starting a pool's workers costs
    if executor is None and tasks and (workers or os.cpu_count() or 1) > 1:
        _load_kernels(tasks)
        # Before the progress bar, whose monitor thread would rule out fork.
        pool = executor = process_pool(min(workers or os.cpu_count() or 1, len(tasks)))
    bar = tqdm(total=len(todo), unit='pt', desc='sweep', disable=not progress, leave=False,
               dynamic_ncols=True)

    def collect(rows: list[dict[str, Any]]) -> None:
        if out is not None:
            out.append(rows)
        for row in rows:
            results[tuple(row[c] for c in KEY_COLUMNS)] = row
        bar.update(len(rows))

    try:
        if executor is None:
            for fn, chunk_points in tasks:
                collect(fn(chunk_points, rtol, time_limit))
        else:
            futures: list[Future] = [executor.submit(fn, chunk_points, rtol, time_limit)
                                     for fn, chunk_points in tasks]
            try:
                for future in as_completed(futures):
                    collect(future.result())
            finally:
                for future in futures:
                    future.cancel()
    except BaseException:
        # Interrupted or failed: our workers' running tasks are of no use any more.
        if pool is not None:
            stop_pool(pool)
            pool = None
        raise
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if out is not None:
            out.close(None)
    done.update(results)
    if out is not None and out.parquet:
        out.close(list(done.values()))
    return [done[p.key(rtol)] for p in points]
