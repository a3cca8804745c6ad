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

:func:`grid` spans the points (medium, ``b``, ``K`` and the medium's coefficients);
:func:`sweep` computes them with a process pool, or with any
:class:`concurrent.futures.Executor` given to it, such as Dask's
``distributed.Client(...).get_executor()``, so the same call runs beyond one machine.  Rows are
appended to a CSV file (or journalled and written as Parquet) as they arrive, and a sweep
started again on the same file computes only the points it lacks.

Two methods.  ``core`` is :func:`flapper_ros.core.thrust.mean_thrust`, one point at a time.
``stroke`` serves a granular sweep over ``b`` at fixed ``K``: the granular force does not depend
on speed, so within a stroke the rod angle ``phi`` obeys ``dphi/ds = W(phi)`` in the distance
``s`` the driven end has travelled, with the same ``W`` for every ``b``.  Every periodic orbit,
whatever ``b``, is a piece of the one trajectory that starts at the stationary angle
``Theta`` (sec. IV B) and falls towards ``-Theta``; tabulated once, it gives the thrust for
all ``b`` at the cost of about one :func:`mean_thrust` call (:func:`stroke_thrust`).
"""

from __future__ import annotations

import argparse
from concurrent.futures import as_completed, Executor, Future, ProcessPoolExecutor
import csv
from dataclasses import dataclass
import itertools
import math
import multiprocessing
import os
from pathlib import Path
import sys
import threading
import time
from typing import Any, Callable, Iterable, Sequence

from flapper_ros.core.asymptotics import GAMMA0, RATIO, steady_angle
from flapper_ros.core.dynamics import GranularModel, SolverError
from flapper_ros.core.stepper import orbit_violation
from flapper_ros.core.thrust import make_model, mean_thrust, SteadyState, thrust_floor
import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline, PPoly
from tqdm import tqdm

DRAG_RATIO = 2.0
METHODS = ('auto', 'core', 'stroke')
# The columns of a sweep's output; the first seven identify a point.
COLUMNS = ('medium', 'b', 'K', 'ratio', 'gamma0', 'drag_ratio', 'rtol', 'mean_thrust',
           'theta_amplitude', 'error', 'resolution', 'method', 'status', 'seconds')
KEY_COLUMNS = COLUMNS[:7]
_FLOATS = {'b', 'K', 'ratio', 'gamma0', 'drag_ratio', 'rtol', 'mean_thrust',
           'theta_amplitude', 'error', 'seconds'}
# A granular K with at least this many b values goes to the stroke method under 'auto'.
STROKE_MIN_POINTS = 4


@dataclass(frozen=True)
class Point:
    """
    One flapper of a sweep, dimensionless; validated on construction.

    The coefficients that do not apply to the medium are ``None``: ``drag_ratio`` for a
    granular medium, ``ratio`` (``C_S/C_F``) and ``gamma0`` [rad] for a viscous fluid.
    """

    medium: str
    b: float
    K: float  # noqa: N815 (the paper's name)
    ratio: float | None = None
    gamma0: float | None = None
    drag_ratio: float | None = None

    def __post_init__(self) -> None:
        if self.medium == 'granular':
            coefficients = {'ratio': RATIO if self.ratio is None else float(self.ratio),
                            'gamma0': GAMMA0 if self.gamma0 is None else float(self.gamma0),
                            'drag_ratio': None}
        elif self.medium == 'viscous':
            coefficients = {'ratio': None, 'gamma0': None,
                            'drag_ratio': DRAG_RATIO if self.drag_ratio is None
                            else float(self.drag_ratio)}
        else:
            raise ValueError(f"medium must be 'granular' or 'viscous', got {self.medium!r}")
        for name, value in coefficients.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, 'b', float(self.b))
        object.__setattr__(self, 'K', float(self.K))
        make_model(self.medium, self.b, self.K, **self.coefficients)  # raises ValueError

    @property
    def coefficients(self) -> dict[str, float]:
        """Return the keyword arguments of :func:`~flapper_ros.core.thrust.mean_thrust`."""
        names = ('ratio', 'gamma0') if self.medium == 'granular' else ('drag_ratio',)
        return {name: getattr(self, name) for name in names}

    def key(self, rtol: float) -> tuple:
        return (self.medium, self.b, self.K, self.ratio, self.gamma0, self.drag_ratio,
                float(rtol))


def grid(medium: str | Iterable[str] = 'granular', b: float | Iterable[float] = 1.0,
         K: float | Iterable[float] = 1.0, *,  # noqa: N803
         ratio: float | Iterable[float] = RATIO, gamma0: float | Iterable[float] = GAMMA0,
         drag_ratio: float | Iterable[float] = DRAG_RATIO) -> list[Point]:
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
    for m, bb, kk, r, g, d in itertools.product(
            values(medium), values(b), values(K), values(ratio), values(gamma0),
            values(drag_ratio)):
        if m == 'granular':
            points[Point(m, bb, kk, ratio=r, gamma0=g)] = None
        else:
            points[Point(m, bb, kk, drag_ratio=d)] = None
    return list(points)


# --- the stroke method -------------------------------------------------------------------

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)


def rotation_rate(model: GranularModel, phi: float, w: float) -> tuple[float, float]:
    """
    Return ``W`` solving the torque balance ``J(phi, W) + K phi = 0``, and ``dW/dphi``.

    :meth:`GranularModel.solve <flapper_ros.core.dynamics.GranularModel.solve>` from the guess
    ``w``; the slope from the balance's partial derivatives there.
    """
    w, _ = model.solve(0.0, phi, w)
    _, r_phi, r_w = model.residual(0.0, phi, w)
    return w, -r_phi / r_w


class _Stroke:
    """
    The trajectory ``phi(s)`` of one stroke from ``phi = Theta``, tabulated at ``4 (n + 1)`` nodes.

    Four pieces, each with nodes equally spaced in its own variable ``x`` in ``[0, 1]``, so
    that the nodes cluster where ``W`` or the force varies fastest: geometrically towards
    ``Theta`` (where the spring nearly overcomes the medium when ``K_g >> 1``, and the rod
    swings fast), quadratically on both sides of ``phi = 0`` (where the tangential force
    behaves like ``phi log|phi|``), and geometrically towards ``-Theta``, approached like
    ``exp(-lambda s)``, down to ``(1 - 1e-10) Theta``.  The distance ``s(phi)`` is the
    integral of ``dphi / W``, by the trapezoidal rule with its end correction (order 4);
    ``phi(s)`` is then a cubic Hermite interpolant with slopes ``W``, and the force ``F_x``
    a cubic spline in ``s`` on each piece.  Past the table's end both stay at their last
    values, within ``1e-10`` of the stationary ones.
    """

    EPS = 1e-10  # how close to -Theta the table goes (relative)
    DELTA = 0.05  # where the last piece starts: phi = -(1 - DELTA) Theta

    def __init__(self, model: GranularModel, n: int, previous: _Stroke | None = None) -> None:
        self.model = model
        self.n = n
        theta = steady_angle(model.K, model.medium.ratio, model.medium.gamma0)
        x = np.linspace(0.0, 1.0, n + 1)
        self.nodes = []  # per piece: W, dW/dphi and F_x at the nodes, kept for refinement
        breaks, phi_c, fx_c = [np.zeros(1)], [], []
        w = 0.0
        for k, fmap in enumerate(self._maps(theta, model.medium.max_torque / model.K)):
            phi, dphi, d2phi = fmap(x)
            if previous is not None:
                # The coarser table's nodes are every other node of this one; start Newton
                # at the new ones from the cubic through their neighbours' W and dW/dphi.
                old = previous.nodes[k]
                step = phi[2::2] - phi[:-2:2]
                guess = (0.5 * (old[0, :-1] + old[0, 1:])
                         + 0.125 * step * (old[1, :-1] - old[1, 1:]))
                data = np.empty((3, n + 1))
                data[:, ::2] = old
                data[:, 1::2] = self._solve(phi[1::2], guess)
            else:
                data = self._solve(phi, None, w)
            self.nodes.append(data)
            w = float(data[0, -1])
            big_w, w_phi, fx = data
            g = dphi / big_w  # ds/dx
            g_x = d2phi / big_w - dphi * dphi * w_phi / (big_w * big_w)
            h = np.diff(x)
            steps = 0.5 * h * (g[:-1] + g[1:]) + h * h / 12.0 * (g_x[:-1] - g_x[1:])
            s = breaks[-1][-1] + np.concatenate(([0.0], np.cumsum(steps)))
            phi_c.append(CubicHermiteSpline(s, phi, big_w).c)
            fx_c.append(CubicSpline(s, fx).c)
            breaks.append(s[1:])
        # One piecewise cubic over the whole table for each, so one call evaluates it.
        self.breaks = np.concatenate(breaks)
        self.phi_of_s = PPoly(np.concatenate(phi_c, axis=1), self.breaks, extrapolate=False)
        self.fx_of_s = PPoly(np.concatenate(fx_c, axis=1), self.breaks, extrapolate=False)
        self.end = float(self.breaks[-1])
        self.s_zero = float(self.breaks[2 * n])  # where phi = 0, the second piece's end

    def _maps(self, theta: float, limit: float) -> list[Callable]:
        """Return each piece's ``phi(x)`` with its first two derivatives."""
        d0, d1 = limit - theta, limit - 0.5 * theta
        top = math.log(d1 / d0)
        half, low = 0.5 * theta, (1.0 - self.DELTA) * theta
        v0, dv = math.log(self.DELTA), math.log(self.EPS / self.DELTA)

        def near_top(x):  # Theta -> Theta/2, geometric towards the medium's limit
            e = d0 * np.exp(top * x)
            return limit - e, -top * e, -top * top * e

        def upper(x):  # Theta/2 -> 0, quadratic at 0
            y = 1.0 - x
            return half * y * y, -2.0 * half * y, np.full_like(x, 2.0 * half)

        def lower(x):  # 0 -> -(1 - DELTA) Theta, quadratic at 0
            return -low * x * x, -2.0 * low * x, np.full_like(x, -2.0 * low)

        def near_pole(x):  # towards -Theta, geometric
            e = theta * np.exp(v0 + dv * x)
            return e - theta, dv * e, dv * dv * e

        return [near_top, upper, lower, near_pole]

    def _solve(self, phis: np.ndarray, guesses: np.ndarray | None, w: float = 0.0
               ) -> np.ndarray:
        """Return ``W``, ``dW/dphi`` and ``F_x`` at each angle, from the torque balance."""
        model = self.model
        out = np.empty((3, len(phis)))
        last, w_phi = None, 0.0
        for i, phi in enumerate(phis):
            phi = float(phi)
            if guesses is not None:
                w = float(guesses[i])
            elif last is not None:
                w += w_phi * (phi - last)  # along the path: extrapolate from the last node
            w, w_phi = rotation_rate(model, phi, w)
            out[0, i], out[1, i] = w, w_phi
            out[2, i] = model.forces(0.0, phi, w, 1.0)[0]
            last = phi
        return out

    def angle(self, s: np.ndarray) -> np.ndarray:
        """Return ``phi`` at distances ``s >= 0`` from the start of the table."""
        return self.phi_of_s(np.minimum(s, self.end))

    def thrust(self, bs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the mean thrust and the amplitude ``phi(s0)`` of the orbit for each ``b > 0``.

        The orbit starts at the distance ``s0`` where ``phi(s0 + 2 b) = -phi(s0)`` (the
        half-period symmetry), found by bisection (the left side falls strictly with
        ``s0``).  Then ``F = -(1/pi) int F_x dt`` over ``t`` in ``[-pi/2, pi/2]`` with ``s = s0
        + b (1 + sin t)``: Gauss rules between breakpoints at every table node the stroke
        passes, so that the integrand is smooth between them.
        """
        lo, hi = np.zeros_like(bs), np.full_like(bs, self.s_zero)
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            right = self.angle(mid) + self.angle(mid + 2.0 * bs) > 0.0
            lo, hi = np.where(right, mid, lo), np.where(right, hi, mid)
        starts = 0.5 * (lo + hi)
        uniform = np.linspace(-0.5 * math.pi, 0.5 * math.pi, 65)
        parts, weights, counts = [], [], []
        for b, s0 in zip(bs, starts):
            passed = self.breaks[(self.breaks > s0) & (self.breaks < s0 + 2.0 * b)]
            t = np.unique(np.concatenate(
                (uniform, np.arcsin(np.clip((passed - s0) / b - 1.0, -1.0, 1.0)))))
            half = 0.5 * np.diff(t)[:, None]
            nodes = (0.5 * (t[1:] + t[:-1]))[:, None] + half * _GAUSS_X
            parts.append((s0 + b * (1.0 + np.sin(nodes))).ravel())
            weights.append((half * _GAUSS_W).ravel())
            counts.append(nodes.size)
        fx = self.fx_of_s(np.minimum(np.concatenate(parts), self.end))
        sums = np.add.reduceat(np.concatenate(weights) * fx,
                               np.concatenate(([0], np.cumsum(counts)[:-1])))
        return -sums / math.pi, self.angle(starts)


def stroke_thrust(K: float, bs: Sequence[float], *, ratio: float = RATIO,  # noqa: N803
                  gamma0: float = GAMMA0, rtol: float = 1e-6, max_nodes: int = 4096
                  ) -> list[SteadyState]:
    """
    Return the granular periodic steady state for every amplitude in ``bs`` at one ``K_g``.

    Same results as :func:`~flapper_ros.core.thrust.mean_thrust` to ``rtol`` (with its floor of
    ``1e-3 J_max``), from one tabulated stroke (see the module's docstring) whose nodes are
    doubled until two successive tables agree to ``rtol``; ``error`` is their difference,
    a conservative estimate: the tables converge about as ``n^-4``, but not yet at their
    coarsest.  ``steps_per_period`` holds the table's node count.  ``F(-b) = F(b)``, and
    ``b = 0`` gives 0.

    :raises ValueError: for a non-finite or out-of-domain argument.
    :raises SolverError: if ``rtol`` is not reached with ``max_nodes`` nodes per piece.
    """
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ValueError(f'rtol must be finite and > 0, got {rtol!r}')
    model = make_model('granular', 1.0, K, ratio=ratio, gamma0=gamma0)
    amplitudes = np.abs(np.array([float(b) for b in bs]))
    if not np.all(np.isfinite(amplitudes)):
        raise ValueError(f'b must be finite, got {list(bs)!r}')
    moving = amplitudes > 0.0
    if not moving.any():
        return [SteadyState('granular', float(b), float(K), 0.0, 0.0, 0.0, 0) for b in bs]
    floor = thrust_floor(model)
    table = _Stroke(model, 32)
    previous, _ = table.thrust(amplitudes[moving])
    while True:
        if 2 * table.n > max_nodes:
            raise SolverError(f'stroke table did not reach rtol={rtol:g} within {max_nodes} '
                              'nodes per piece')
        table = _Stroke(model, 2 * table.n, table)
        thrust, amplitude = table.thrust(amplitudes[moving])
        error = np.abs(thrust - previous)
        if np.all(error <= rtol * np.maximum(np.abs(thrust), floor)):
            break
        previous = thrust
    out_f = np.zeros_like(amplitudes)
    out_a = np.zeros_like(amplitudes)
    out_e = np.zeros_like(amplitudes)
    out_f[moving], out_a[moving], out_e[moving] = thrust, amplitude, error
    return [SteadyState('granular', float(b), float(K), float(f), float(a), float(e),
                        4 * (table.n + 1)) for b, f, a, e in zip(bs, out_f, out_a, out_e)]


# --- running a sweep -----------------------------------------------------------------------

def _row(point: Point, rtol: float, state: SteadyState | None, method: str, seconds: float,
         status: str = 'ok') -> dict[str, Any]:
    row = dict(zip(KEY_COLUMNS, point.key(rtol)))
    if state is None:
        row.update(mean_thrust=math.nan, theta_amplitude=math.nan, error=math.nan,
                   resolution=0)
    else:
        row.update(mean_thrust=state.mean_thrust, theta_amplitude=state.theta_amplitude,
                   error=state.error, resolution=state.steps_per_period)
    row.update(method=method, status=status, seconds=seconds)
    return row


def _checked_row(point: Point, rtol: float, state: SteadyState, method: str,
                 seconds: float) -> dict[str, Any]:
    """Return the row of a solved point, or an error row if it breaks the model's bounds."""
    violation = orbit_violation(point.medium, point.b, point.K, state.mean_thrust,
                                state.theta_amplitude)
    if violation is not None:
        return _row(point, rtol, None, method, seconds, f'failed: UnphysicalState: {violation}')
    return _row(point, rtol, state, method, seconds)


def core_task(points: Sequence[Point], rtol: float) -> list[dict[str, Any]]:
    """Compute each point with :func:`~flapper_ros.core.thrust.mean_thrust`; one row each."""
    rows = []
    for point in points:
        start = time.perf_counter()
        try:
            state = mean_thrust(point.medium, point.b, point.K, rtol=rtol, **point.coefficients)
        except (SolverError, ValueError, ArithmeticError) as err:
            # The point was validated when made, so any of these is the solver failing on
            # it: record it and go on, as one bad point must not cost a long sweep.
            rows.append(_row(point, rtol, None, 'core', time.perf_counter() - start,
                             f'failed: {type(err).__name__}: {err}'))
            continue
        rows.append(_checked_row(point, rtol, state, 'core', time.perf_counter() - start))
    return rows


def stroke_task(points: Sequence[Point], rtol: float) -> list[dict[str, Any]]:
    """Compute granular points that share ``K`` and the medium with :func:`stroke_thrust`."""
    first = points[0]
    start = time.perf_counter()
    try:
        states = stroke_thrust(first.K, [p.b for p in points], ratio=first.ratio,
                               gamma0=first.gamma0, rtol=rtol)
    except (SolverError, ValueError, ArithmeticError) as err:
        seconds = (time.perf_counter() - start) / len(points)
        status = f'failed: {type(err).__name__}: {err}'
        return [_row(p, rtol, None, 'stroke', seconds, status) for p in points]
    seconds = (time.perf_counter() - start) / len(points)
    return [_checked_row(p, rtol, s, 'stroke', seconds) for p, s in zip(points, states)]


def _cost(task: tuple[Callable, tuple[Point, ...]]) -> float:
    """Guess a task's run time [s], only to start the long ones first."""
    fn, points = task
    if fn is stroke_task:
        return 0.05 + 2e-4 * len(points)
    p = points[0]
    if p.medium == 'viscous':
        return 0.01
    # Granular points get dearer away from K_g ~ 1 and b ~ 1 (stiffness, small orbits).
    return 0.04 * (1.0 + abs(math.log10(p.K)) + 0.5 * abs(math.log10(abs(p.b) or 1.0)))


def plan(points: Sequence[Point], method: str = 'auto', chunk: int = 1
         ) -> list[tuple[Callable, tuple[Point, ...]]]:
    """
    Split the points into tasks ``(function, points)``, dearest first.

    ``stroke`` puts each granular ``(K, ratio, gamma0)`` into one task of :func:`stroke_task`;
    ``auto`` does so when it has at least :data:`STROKE_MIN_POINTS` amplitudes, and sends the
    rest to :func:`core_task` in ``chunk``-point tasks.
    """
    if method not in METHODS:
        raise ValueError(f'method must be one of {", ".join(METHODS)}, got {method!r}')
    if not (isinstance(chunk, int) and chunk >= 1):
        raise ValueError(f'chunk must be an integer >= 1, got {chunk!r}')
    groups: dict[tuple, list[Point]] = {}
    singles: list[Point] = []
    for p in points:
        if p.medium == 'granular' and method != 'core':
            groups.setdefault((p.K, p.ratio, p.gamma0), []).append(p)
        elif method == 'stroke':
            raise ValueError(f'method stroke applies to granular media only, got {p.medium!r}')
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
    if name == 'resolution':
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

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in ('.csv', '.parquet'):
            raise ValueError(f'output must end in .csv or .parquet, got {str(path)!r}')
        self.parquet = suffix == '.parquet'
        if self.parquet:
            try:
                import pyarrow  # noqa: F401
            except ImportError as err:
                raise ValueError('Parquet output needs pyarrow: pip install '
                                 "'flapper_ros[parquet]', or write .csv") from err
        self.journal = self.path.with_name(self.path.name + '.partial.csv') if self.parquet \
            else self.path
        self._file = None
        self._writer = None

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
                    raise ValueError(f'output {str(self.journal)!r} has columns {header}, '
                                     f'expected {list(COLUMNS)}')
                for values in reader:
                    if len(values) == len(COLUMNS):  # a line cut short by a kill is dropped
                        rows.append({c: _parse(c, v) for c, v in zip(COLUMNS, values)})
        return rows

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        if self._writer is None:
            self.journal.parent.mkdir(parents=True, exist_ok=True)
            fresh = not self.journal.exists() or self.journal.stat().st_size == 0
            if not fresh:
                self._drop_partial_line()
            self._file = open(self.journal, 'a', newline='')
            self._writer = csv.writer(self._file)
            if fresh:
                self._writer.writerow(COLUMNS)
        for row in rows:
            self._writer.writerow(['' if row[c] is None else row[c] for c in COLUMNS])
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
            self._file = self._writer = None
        if self.parquet and rows is not None:
            import pyarrow as pa
            import pyarrow.parquet as pq

            types = {c: pa.float64() if c in _FLOATS else
                     pa.int64() if c == 'resolution' else pa.string() for c in COLUMNS}
            schema = pa.schema([(c, types[c]) for c in COLUMNS])
            table = pa.Table.from_pylist([{c: r[c] for c in COLUMNS} for r in rows],
                                         schema=schema)
            pq.write_table(table, self.path)
            self.journal.unlink(missing_ok=True)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """Return a process pool of ``workers`` processes, started the safest fast way."""
    # fork is fastest, but forking a process that runs other threads (a progress bar's
    # monitor, a ROS executor) can deadlock a child; then start workers from a clean server.
    method = 'fork' if threading.active_count() == 1 and os.name == 'posix' else None
    if method is None and 'forkserver' in multiprocessing.get_all_start_methods():
        method = 'forkserver'
    context = multiprocessing.get_context(method)
    return ProcessPoolExecutor(max_workers=workers, mp_context=context)


def sweep(points: Sequence[Point], *, rtol: float = 1e-4, method: str = 'auto',
          executor: Executor | None = None, workers: int | None = None,
          output: str | os.PathLike | None = None, progress: bool = True,
          chunk: int = 1) -> list[dict[str, Any]]:
    """
    Compute the mean thrust at every point; return one row (a dict of :data:`COLUMNS`) each.

    :param rtol: accuracy of each ``F``, as for :func:`~flapper_ros.core.thrust.mean_thrust`.
    :param method: ``core``, ``stroke`` or ``auto`` (see :func:`plan`).
    :param executor: where the tasks run: any :class:`concurrent.futures.Executor` (a
        process pool, Dask's ``Client.get_executor()``, ...), left running afterwards.
        Without it, a process pool of ``workers`` processes (default: every core) is
        started and shut down; ``workers=1`` computes in this process.
    :param output: a ``.csv`` or ``.parquet`` file; rows are written as they arrive, and
        rows already in it (same point and ``rtol``) are returned, not computed again.
    :param progress: show a progress bar (on stderr).
    :param chunk: points per task for the core method (more means less overhead per task).
    :return: the rows in the order of ``points``; a point the solver failed on has
        ``mean_thrust`` NaN and its reason in ``status``.
    :raises ValueError: for a bad argument; nothing is computed then.
    """
    if not (isinstance(rtol, float) and math.isfinite(rtol) and rtol > 0.0):
        raise ValueError(f'rtol must be a finite float > 0, got {rtol!r}')
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f'workers must be an integer >= 1, got {workers!r}')
    points = list(points)
    for p in points:
        if not isinstance(p, Point):
            raise ValueError(f'points must be Point objects, got {type(p).__name__}')
    out = _Output(output) if output is not None else None
    done: dict[tuple, dict[str, Any]] = {}
    if out is not None:
        for row in out.existing():
            done[tuple(row[c] for c in KEY_COLUMNS)] = row
    todo = list({p: None for p in points if p.key(rtol) not in done})
    tasks = plan(todo, method, chunk)
    results: dict[tuple, dict[str, Any]] = {}
    pool = None
    if executor is None and tasks and (workers or os.cpu_count() or 1) > 1:
        # Before the progress bar, whose monitor thread would rule out fork.
        pool = executor = process_pool(min(workers or os.cpu_count(), len(tasks)))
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
                collect(fn(chunk_points, rtol))
        else:
            futures: list[Future] = [executor.submit(fn, chunk_points, rtol)
                                     for fn, chunk_points in tasks]
            try:
                for future in as_completed(futures):
                    collect(future.result())
            finally:
                for future in futures:
                    future.cancel()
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


# --- command line --------------------------------------------------------------------------

def values(text: str) -> list[float]:
    """
    Parse one value, or ``START:STOP:COUNT`` (evenly spaced) or ``START:STOP:COUNT:log``.

    :raises ValueError: naming the rule, for anything else.
    """
    parts = text.split(':')
    try:
        if len(parts) == 1:
            return [float(text)]
        if len(parts) in (3, 4) and (len(parts) == 3 or parts[3] in ('lin', 'log')):
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1:
                raise ValueError
            if len(parts) == 4 and parts[3] == 'log':
                if not (start > 0.0 and stop > 0.0):
                    raise ValueError
                return [float(v) for v in np.geomspace(start, stop, count)]
            return [float(v) for v in np.linspace(start, stop, count)]
    except ValueError:
        pass
    raise ValueError(f'a value must be a number or START:STOP:COUNT[:log] (COUNT >= 1, log '
                     f'needs START, STOP > 0), got {text!r}')


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='flapper sweep',
        description='Mean propulsive force F over a grid of (medium, b, K, coefficients). '
                    'Each VALUE is a number or START:STOP:COUNT[:log]; the grid is every '
                    'combination.')
    parser.add_argument('--medium', nargs='+', choices=('granular', 'viscous'),
                        default=['granular'])
    parser.add_argument('-b', nargs='+', required=True, metavar='VALUE',
                        help='dimensionless amplitude b = y0/L')
    parser.add_argument('-K', nargs='+', required=True, metavar='VALUE',
                        help='dimensionless stiffness K_g (granular) or K_v (viscous)')
    parser.add_argument('--ratio', nargs='+', default=[repr(RATIO)], metavar='VALUE',
                        help='granular C_S/C_F (default 1.82)')
    parser.add_argument('--gamma0', nargs='+', default=[repr(GAMMA0)], metavar='VALUE',
                        help='granular gamma0 [rad] (default 13.8 deg)')
    parser.add_argument('--drag-ratio', nargs='+', default=[repr(DRAG_RATIO)],
                        metavar='VALUE', help='viscous xi_perp/xi_par (default 2)')
    parser.add_argument('--rtol', type=float, default=1e-4, help='accuracy of F (default 1e-4)')
    parser.add_argument('--method', choices=METHODS, default='auto',
                        help='core: one mean_thrust per point; stroke: one table per granular '
                             'K for all b; auto (default): stroke where a K has >= '
                             f'{STROKE_MIN_POINTS} b values')
    parser.add_argument('--out', help='output .csv or .parquet; resumes if it exists '
                                      '(default: CSV on stdout)')
    parser.add_argument('--workers', type=int, help='processes (default: every core)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run on a Dask cluster (scheduler address, e.g. tcp://host:8786); '
                             'needs flapper_ros[distributed]')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    return parser


def _executor(address: str) -> tuple[Any, Executor]:
    try:
        from distributed import Client
    except ImportError as err:
        raise ValueError("--scheduler needs Dask: pip install 'flapper_ros[distributed]'"
                         ) from err
    client = Client(address)
    return client, client.get_executor()


def main(argv: list[str] | None = None) -> int:
    """Run ``flapper sweep``; return the exit status."""
    args = _parser().parse_args(argv)
    client = None
    try:
        axes = {name: [v for text in getattr(args, name) for v in values(text)]
                for name in ('b', 'K', 'ratio', 'gamma0', 'drag_ratio')}
        points = grid(args.medium, axes['b'], axes['K'], ratio=axes['ratio'],
                      gamma0=axes['gamma0'], drag_ratio=axes['drag_ratio'])
        executor = None
        if args.scheduler:
            client, executor = _executor(args.scheduler)
        start = time.perf_counter()
        rows = sweep(points, rtol=args.rtol, method=args.method, executor=executor,
                     workers=args.workers, output=args.out, progress=not args.no_progress)
    except (ValueError, SolverError, OSError) as err:
        sys.stderr.write(f'flapper sweep: error: {err}\n')
        return 2
    finally:
        if client is not None:
            client.close()
    seconds = time.perf_counter() - start
    if args.out is None:
        writer = csv.writer(sys.stdout)
        writer.writerow(COLUMNS)
        for row in rows:
            writer.writerow(['' if row[c] is None else row[c] for c in COLUMNS])
    ok = [r for r in rows if r['status'] == 'ok']
    summary = f'{len(rows)} points in {seconds:.2f} s, {len(rows) - len(ok)} failed'
    if ok:
        best = max(ok, key=lambda r: r['mean_thrust'])
        summary += (f"; largest F = {best['mean_thrust']:.6g} at {best['medium']} "
                    f"b = {best['b']:.6g}, K = {best['K']:.6g}")
    if args.out is not None:
        summary += f'; written to {args.out}'
    (sys.stderr if args.out is None else sys.stdout).write(summary + '\n')
    return 0 if len(ok) == len(rows) else 1


if __name__ == '__main__':
    sys.exit(main())
