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
A chain's periodic orbit and its mean thrust, refined until Richardson's estimate meets rtol.

The periodic orbit is the fixed point of the half-period map ``theta0 -> -theta(t0 + pi)``
(the mirror symmetry of the one-link flapper holds link by link), found by Broyden's method
(the map contracts strongly: see :func:`_orbit`); granular strokes of N > 1 links on steps
graded at their start (:func:`~flapper_ros.core.chain.grids.start_steps`), or at the last
level's snap (:func:`~flapper_ros.core.chain.grids.snap_steps`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
import math
import threading
from typing import Sequence

from flapper_ros.core.chain import kernels as ck
from flapper_ros.core.chain.grids import crossing_steps, snap_steps, start_steps
from flapper_ros.core.chain.integration import (_start, ChainTrace, half_period, SNAP_HINT,
                                                SNAP_TOL, Warm)
from flapper_ros.core.chain.model import ChainModel
from flapper_ros.core.deadline import Deadline, deadline_of
from flapper_ros.core.dynamics import SolverError
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.thrust import uniform_steps
import numpy as np

# chain_mean_thrust finds a snap's ends to this times rtol: F's error from the jump's end is
# about 0.15 tol relative (K = 0.3, N = 8; 0.03 tol at K = 0.1, N = 10), a bias that no
# refinement of the steps shows.
SNAP_RTOL = 1e-2
# The orbit's residual |x0 + x_end| is driven below this times rtol (relative to 1 + |x0|),
# granular and viscous: a granular chain relaxes within a stroke, and at 1e-2 rtol (1e-3
# before) its F moved by at most 0.008 rtol (the links figure's 152 granular points at rtol
# 1e-3), while a snapping chain's later levels take a pass or two less (0.5 s each at N =
# 20); viscous F moved by up to 0.12 rtol at 1e-2, and its passes are cheap.
ORBIT_XTOL = (1e-2, 1e-3)


def _orbit(model: ChainModel, steps: Sequence[float], x0: np.ndarray, warm: Warm,
           trace: ChainTrace, jacobian: np.ndarray | None, xtol: float,
           snap_tol: float = SNAP_TOL, deadline: Deadline | None = None
           ) -> tuple[np.ndarray, float, np.ndarray]:
    """
    Return the fixed point of ``x0 -> -x_end``, F there, and the map's Jacobian estimate.

    Broyden's method on ``f = x0 + x_end``, from ``jacobian`` (the last level's, or the
    identity).  The map contracts strongly: the chain relaxes within a stroke, and of the
    half-period map's Jacobian only one or two eigenvalues are not negligible (measured: all
    below 1e-4 at K >= 1, 0.86 for K = 0.1 at N = 4), so rank-one updates of the identity
    capture it in a few passes and no sensitivity of the steps is needed.  A step that would
    raise the residual, or leads to a pass with no balance, is halved back towards the best
    point.
    """
    n = x0.size
    jac = np.eye(n) if jacobian is None else jacobian.copy()
    best: tuple[np.ndarray, np.ndarray, float] | None = None  # (x, residual, size)
    x = x0.copy()
    for _ in range(60):
        try:
            trace.clear()
            x_end, thrust, _ = half_period(model, x, steps, warm=warm, trace=trace,
                                           snap_tol=snap_tol, deadline=deadline)
        except SolverError:
            if best is None:
                # From the first guess: back towards the straight chain.
                x = 0.5 * x
                continue
            x = 0.5 * (x + best[0])
            continue
        f = x + x_end
        size = float(np.max(np.abs(f)))
        if best is not None and size > best[2]:
            x = 0.5 * (x + best[0])
            continue
        if best is not None:
            # Broyden's rank-one update from the last accepted step.
            dx, df = x - best[0], f - best[1]
            dx2 = float(dx @ dx)
            if dx2 > 0.0:
                jac += np.outer(df - jac @ dx, dx) / dx2
        best = (x, f, size)
        if size <= xtol * (1.0 + float(np.max(np.abs(x)))):
            return x, thrust, jac
        ok, lu, pivots = ck.lu_factor(jac)
        if not ok:
            jac = np.eye(n)
            ok, lu, pivots = ck.lu_factor(jac)
        x = x - ck.lu_solve(lu, pivots, f)
    raise SolverError('the periodic orbit of the chain was not found')


@dataclass(frozen=True)
class ChainSteadyState:
    """Periodic steady state of a chain, dimensionless."""

    medium: str
    b: float
    K: float  # noqa: N815
    links: int
    mean_thrust: float
    error: float  # estimate of |mean_thrust - exact|
    steps_per_period: int
    orbit_start: tuple[float, ...]  # link angles at the half period's start
    # (steps per period, F) of each level refined, the last the answer's.
    levels: tuple[tuple[int, float], ...] = ()


def _floor(model: ChainModel) -> float:
    if model.strokes:
        return 1e-3 * 0.5 * (1.0 + model.ratio * math.cos(model.gamma0))
    return 1e-3 * model.b * model.b / 8.0


def _crossing(trace: ChainTrace, t0: float) -> float | None:
    """Offset from ``t0`` where link 0's angle turns negative (linear interpolation)."""
    for (ta, xa), (tb, xb) in zip(trace, trace[1:]):
        if xa[0] > 0.0 >= xb[0]:
            return float(ta + (tb - ta) * xa[0] / (xa[0] - xb[0]) - t0)
    return None


def _first_guess(model: ChainModel) -> np.ndarray:
    """
    Start of the orbit search: granular, half the weakly flexible chain's shape.

    At the turning point the chain holds the shape of the stroke before: each sub-chain
    translating normal to itself carries the torque ``J_max (1 - x_j)^2`` about its joint
    (see :func:`large_stiffness_thrust`), against spring ``j``.  Half of it stays clear of
    the angles the medium cannot hold, and of 0 (a link normal to its motion and not
    turning is where the granular torque is flat in ``w``: Newton has no slope there).
    """
    if not model.strokes:
        return np.zeros(model.links)
    capacity = 0.5 * (1.0 + model.ratio * math.cos(model.gamma0))
    n = model.links
    bends = [0.5 * capacity * (1.0 - j / n) ** 2 / k for j, k in enumerate(model.springs)]
    return np.asarray(np.minimum(np.cumsum(bends), 1.2), dtype=float)


def chain_mean_thrust(model: ChainModel, rtol: float = 1e-6, max_steps: int = 1 << 13, *,
                      time_limit: float | None = None, deadline: Deadline | None = None
                      ) -> ChainSteadyState:
    """
    Return the chain's periodic steady state and its mean propulsive force ``F``.

    Levels of ``n`` steps per half period, doubled until the Richardson estimate of the
    error (observed order, at most 3) is below ``rtol`` relative (absolute below a floor of
    ``1e-3`` of the medium's capacity, granular, or ``1e-3 b^2 / 8``, viscous).  Granular
    steps are graded at the stroke's start (:func:`start_steps`), for one link where it
    crosses ``theta = 0`` (:func:`crossing_steps`).

    Soft granular chains (measured at ``K <= 0.3``, N >= 4) snap soon after the turning
    point (:func:`snap`, found on the continuous travel to ``SNAP_RTOL * rtol`` in phase);
    their later levels are graded at the last level's fold and jump (:func:`snap_steps`)
    and converge at a measured order of 2 to 3, often alternating in sign, which the error
    estimate assumes; it takes two changes at least.  Measured against rtol = 1e-6 at K =
    0.1 and 0.3, N = 4 to 16: at rtol = 1e-3 and 1e-4 every error within the estimate, the
    largest 0.74 of it.  Some 10-100 times slower than ``K >= 1``.

    :param time_limit: seconds of CPU time allowed (this thread's; None: no limit), checked
        between the steps (:mod:`flapper_ros.core.deadline`).
    :param deadline: a :class:`~flapper_ros.core.deadline.Deadline` to keep instead (one a
        caller can cancel, or shares between computations).
    :raises SolverError: if ``rtol`` is not reached within ``max_steps``, or no orbit found.
    :raises TimeLimitError: if the time runs out (or the deadline is cancelled) first.
    """
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ConfigurationError(f'rtol must be finite and > 0, got {rtol!r}')
    limit = deadline_of(time_limit, deadline)
    n_links = model.links
    if model.b == 0.0:
        return ChainSteadyState(model.medium, model.b, model.K, n_links, 0.0, 0.0, 0,
                                (0.0,) * n_links)
    floor = _floor(model)
    xtol = ORBIT_XTOL[0] if model.strokes else ORBIT_XTOL[1]
    x0 = _first_guess(model)
    previous: float | None = None
    change: float | None = None
    crossing: float | None = None
    jacobian: np.ndarray | None = None
    trace: ChainTrace = []
    warm: Warm = {}
    levels: list[tuple[int, float]] = []
    n = 8
    if not 8.0 * abs(model.b) <= max_steps:
        # (A b beyond the floats' range would double n forever.)
        raise SolverError(f'b = {model.b:g} needs more than {max_steps} steps a half period '
                          "(8 |b| to resolve the driven end's travel)")
    while n < 8.0 * abs(model.b):
        n *= 2
    while n <= max_steps:
        if limit is not None:
            limit.check()
        if model.strokes and n_links > 1:
            # Graded at the fold and the jump's end of the last level's snap, if it had one.
            hint = warm.get(SNAP_HINT)
            steps = (start_steps(n) if hint is None else
                     snap_steps(n, float(hint[0][0]) - _start(model), float(hint[0][1])))
        else:
            steps = uniform_steps(n) if crossing is None else crossing_steps(n, crossing)
        # The stage rates do not carry over to another grid; the last snap's hint does.
        warm = {k: v for k, v in warm.items() if k == SNAP_HINT}
        try:
            x0, thrust, jacobian = _orbit(model, steps, x0, warm, trace, jacobian,
                                          xtol * rtol, max(SNAP_RTOL * rtol, 1e-12), limit)
        except SolverError:
            jacobian = None
            if previous is not None:
                raise
            n *= 2
            x0 = _first_guess(model)
            continue
        if model.strokes and n_links == 1:
            crossing = _crossing(trace, _start(model))
        levels.append((2 * len(steps), thrust))
        if previous is not None:
            last, change = change, thrust - previous
            # A snapping chain's levels converge at a measured order of 2 to 3 (the steps
            # into its fold), the others' at up to 3.
            snapping = SNAP_HINT in warm
            top = 2.0 if snapping else 3.0
            if last is None:
                # One change: a snapping chain's first levels can agree by accident
                # (measured at K = 0.1, N = 10: 1.7e-4 apart, 6.8e-4 from the answer).
                error = math.inf if snapping else abs(change)
            elif change and abs(change) <= abs(last) / 4.0 and change * last >= 0.0:
                # Settled: Richardson's estimate at the observed order, and no faster than
                # that order from the last change (a change small by accident is not taken
                # for the error).
                order = min(top, math.log2(abs(last / change)))
                error = max(abs(change) / (2.0 ** order - 1.0), abs(last) / 4.0 ** top)
            elif abs(change) <= abs(last) / 2.0 and change * last < 0.0:
                # Falling and alternating in sign: F lies between the last two levels.
                error = abs(change)
            else:
                # Not settled: the levels may still swing as far as they last did.
                error = max(abs(change), abs(last))
            resolved = crossing is None or 1.5 * crossing * n / math.pi >= 16.0
            if resolved and error <= rtol * max(abs(thrust), floor):
                return ChainSteadyState(model.medium, model.b, model.K, n_links, thrust,
                                        error, 2 * len(steps), tuple(float(v) for v in x0),
                                        tuple(levels))
        previous = thrust
        n *= 2
    raise SolverError(f'mean thrust did not reach rtol={rtol:g} within {max_steps} steps')


# ---------------------------------------------------------------------------------------
# SI stepper
# ---------------------------------------------------------------------------------------

# The orbits start_orbit found last, by chain, and the lock of that cache (nodes search
# orbits in worker threads).
ORBITS_KEPT = 16
_orbits: OrderedDict[ChainModel, ChainSteadyState] = OrderedDict()
_orbits_lock = threading.Lock()


def start_orbit(model: ChainModel, *, deadline: Deadline | None = None) -> ChainSteadyState:
    """
    Return ``chain_mean_thrust(model, rtol=1e-3)``: the orbit a granular chain's stepper starts on.

    Kept for the :data:`ORBITS_KEPT` chains last asked for: a soft chain takes seconds (2.4 s
    at ``K = 0.1``, N = 10), and a node resets the same chain again and again (see
    :meth:`ChainStepper.reset`).  So a node finds it first, within ``deadline`` and outside
    its executor's thread; building the stepper then finds it kept.

    :raises TimeLimitError: if ``deadline`` passes (or is cancelled) first; nothing is kept.
    """
    with _orbits_lock:
        if model in _orbits:
            _orbits.move_to_end(model)
            return _orbits[model]
    found = chain_mean_thrust(model, rtol=1e-3, deadline=deadline)
    with _orbits_lock:
        _orbits[model] = found
        while len(_orbits) > ORBITS_KEPT:
            _orbits.popitem(last=False)
    return found


def kept_orbit(model: ChainModel) -> bool:
    """Whether :func:`start_orbit` has the orbit of ``model`` kept (returns at once)."""
    with _orbits_lock:
        return model in _orbits
