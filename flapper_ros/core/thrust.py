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
Time-averaged propulsive force ``F`` at periodic steady state (paper eq. 2.2).

The periodic motion is symmetric: half a period later the flapper is the mirror image of
itself (``theta(t + pi) = -theta(t)``, the force along ``x`` unchanged).  So the periodic orbit
is the fixed point of a half-period map ``x0 -> -x(t0 + pi)``, found by root finding on
``x0 + x(t0 + pi)``, which is strictly increasing in ``x0``: the orbit is unique and its
residual is a convergence test in itself.  Resolution is then refined until two successive
step counts agree to ``rtol`` (the method is of order 3, so halving the step divides the
error by about 8).  :func:`march` reaches the same orbit the long way, period after period, as
an independent check.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

from flapper_ros.core.deadline import Deadline, deadline_of
from flapper_ros.core.dynamics import GranularModel, Model, turn_stroke, ViscousModel
from flapper_ros.core.errors import ConfigurationError, SolverError
from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, Medium, RATIO
from flapper_ros.core.orbit_pass import compiled_pass, crossing_offset
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.rod_integration import integrate, RodTrace, Warm
from flapper_ros.core.waveform import SINE, Waveform
import numpy as np

__all__ = ['config_model', 'graded_steps', 'half_period', 'make_model', 'march', 'mean_thrust',
           'SolverError', 'steady_mean_thrust', 'SteadyState', 'thrust_floor', 'uniform_steps']


@dataclass(frozen=True)
class SteadyState:
    """Periodic steady state of a flapper, dimensionless."""

    medium: Medium
    b: float
    K: float  # noqa: N815 (the paper's name)
    mean_thrust: float
    theta_amplitude: float
    error: float  # estimate of |mean_thrust - exact|
    steps_per_period: int


def make_model(medium: str, b: float, K: float, *, ratio: float = RATIO,  # noqa: N803
               gamma0: float = GAMMA0, drag_ratio: float = DRAG_RATIO,
               waveform: Waveform = SINE) -> Model:
    """
    Build the dimensionless model, validating every argument.

    :param waveform: the driven end's motion (:mod:`flapper_ros.core.waveform`), the sine's
        by default.

    :raises ConfigurationError: (a ``ValueError``) naming the argument out of its domain.
    """
    # Plain floats: numpy scalars would be slower in the kernels and warn on overflow there.
    b, K, ratio, gamma0, drag_ratio = map(float, (b, K, ratio, gamma0, drag_ratio))  # noqa: N806
    kind = Medium.of(medium)
    if not math.isfinite(b):
        raise ConfigurationError(f'b must be finite, got {b!r}')
    if not (math.isfinite(K) and K > 0.0):
        raise ConfigurationError(f'K must be finite and > 0, got {K!r}')
    if kind is Medium.GRANULAR:
        return GranularModel(GranularMedium(ratio, gamma0), b, K, waveform)
    if not (math.isfinite(drag_ratio) and drag_ratio > 0.0):
        raise ConfigurationError(f'drag_ratio must be finite and > 0, got {drag_ratio!r}')
    return ViscousModel(b, K, drag_ratio, waveform)


def config_model(config: FlapperConfig) -> Model:
    """Return the dimensionless model of an SI configuration."""
    return make_model(config.medium, config.b, config.K, ratio=config.C_S / config.C_F,
                      gamma0=config.gamma0, drag_ratio=config.drag_ratio,
                      waveform=config.drive)


def _start(model: Model) -> float:
    # The half period integrated: one stroke of the driven end for granular media, from the
    # turning point at -pi/2 (phi = theta there); any half period for viscous fluids.
    return -math.pi / 2 if model.strokes else 0.0


def half_period(model: Model, x0: float, steps: Sequence[float], forces: bool = True,
                trace: RodTrace | None = None, warm: Warm | None = None
                ) -> tuple[float, float, float, float]:
    """
    Integrate half a period from ``x0`` with the given step sizes.

    ``warm``: see :func:`~flapper_ros.core.rod_integration.integrate`; for repeated passes on
    one grid.

    :return: ``(x_end, F, w_start, w_end)``, where ``F = -(1/pi) int F_x dt`` over that half
        period (0 without ``forces``), which at the periodic orbit is the mean thrust.
    """
    t0 = _start(model)
    w0, _ = model.solve(t0, x0)
    if trace is not None:
        trace.append((t0, x0))
    end = integrate(model, t0, x0, w0, steps, 1.0, forces, trace, warm=warm)
    return end.x, -end.integrals[0] / math.pi, w0, end.w


class _Level:
    """
    One grid of steps over half a period, with what repeated passes over it share.

    :meth:`run` is :func:`half_period` with a trace and warm start, by one compiled call
    (:func:`~flapper_ros.core.orbit_pass.compiled_pass`, the same numbers) where it can, by
    :func:`half_period` itself where a step needs the Python path's fallbacks.
    """

    def __init__(self, model: Model, steps: Sequence[float]) -> None:
        self.model = model
        self.steps = list(steps)
        self.array = np.array(self.steps, dtype=float)
        # Per step: a flag and the stage rates of the last pass (rod_integration.Warm as an array).
        self.warm = np.zeros((len(self.steps), 3))
        self.trace = np.zeros((len(self.steps), 2))
        self.t0 = _start(model)
        self.x0 = 0.0
        medium = getattr(model, 'medium', None)
        drag_ratio = getattr(model, 'drag_ratio', 1.0)
        self.constants = (*model.kernel_args, drag_ratio,
                          medium.max_torque if medium is not None else 0.0)

    def run(self, x0: float, forces: bool) -> tuple[float, float, float, float]:
        """Return :func:`half_period`'s ``(x_end, F, w_start, w_end)`` from ``x0``."""
        self.x0 = x0
        kept = self.warm.copy()
        ok, x_end, fx, w0, w1 = compiled_pass(*self.constants, self.t0, x0, self.array,
                                              forces, self.warm, self.trace)
        if ok:
            return x_end, -fx / math.pi, w0, w1
        # The Python path from the warm start this pass had, which it updates as it goes.
        self.warm = kept
        warm: Warm = {k: (float(row[1]), float(row[2]))
                      for k, row in enumerate(kept) if row[0] != 0.0}
        trace: RodTrace = []
        result = half_period(self.model, x0, self.steps, forces, trace, warm)
        for k, (w_1, w_2) in warm.items():
            self.warm[k] = (1.0, w_1, w_2)
        self.trace[:] = trace[1:]
        return result

    def path(self) -> list[tuple[float, float]]:
        """Return the last pass's ``(t, x)``, from its start, as :func:`half_period` traces."""
        return [(self.t0, self.x0)] + [(t, x) for t, x in self.trace.tolist()]


def uniform_steps(n: int) -> list[float]:
    """``n`` equal steps over half a period."""
    return [math.pi / n] * n


def graded_steps(n: int, crossing: float) -> list[float]:
    """
    Return steps over a stroke, about ``pi/n`` apart, graded quadratically at two points.

    - At ``crossing`` (offset from the stroke's start), where ``phi`` passes through 0: the
      granular thrust density behaves like ``|t - t*| log|t - t*|`` there, and equal steps
      would leave an ``O(h^2)`` quadrature error.
    - At the stroke's start, the turning point: a stiff spring swings the rod across within
      ``dy ~ 1/K_g`` of it, i.e. within ``dt ~ (K_g b)^(-1/2)``, a few steps or none.

    Steps shrink like the square root of the distance to those points, which keeps the
    method's order 3 and resolves the swing: smoothstep nodes ``3 eta^2 - 2 eta^3`` on
    ``[0, t*]``, nodes ``eta^2`` on ``[t*, pi]`` from ``t*``.
    """
    h = math.pi / n
    if not 0.0 < crossing < math.pi:
        return uniform_steps(n)
    first = math.ceil(1.5 * crossing / h)
    second = math.ceil(2.0 * (math.pi - crossing) / h)
    nodes = [crossing * (3.0 * e * e - 2.0 * e ** 3) for e in (j / first for j in range(first))]
    nodes += [crossing + (math.pi - crossing) * (j / second) ** 2 for j in range(second + 1)]
    return [b - a for a, b in zip(nodes, nodes[1:])]


def thrust_floor(model: Model) -> float:
    """Thrust below which ``rtol`` is taken as absolute: 1e-3 of the medium's capacity."""
    if isinstance(model, GranularModel):
        return 1e-3 * model.medium.max_torque
    # Viscous forces scale with the speed b and the thrust with b^2 (at most about b^2/8).
    return 1e-3 * model.b * model.b / 8.0


def _orbit_bracket(model: Model) -> tuple[float, float]:
    if not isinstance(model, GranularModel):
        return -math.pi / 2, math.pi / 2
    # Granular: the orbit lies between 0 and the stationary angle of the steady limit.
    from flapper_ros.core.asymptotics import steady_angle

    # At large K_g the orbit is the stationary angle to rounding; widen a little past it,
    # short of the angle the medium can no longer hold, so the bracket's sign change survives.
    medium = model.medium
    theta = steady_angle(model.K, ratio=medium.ratio, gamma0=medium.gamma0)
    return 0.0, min(1.01 * theta, 0.5 * (theta + medium.max_torque / model.K))


def _orbit(model: Model, level: _Level, bracket: tuple[float, float],
           guess: float | None, deadline: Deadline | None = None) -> float:
    """
    Return the fixed point of ``x0 -> -x_end``; ``level`` keeps the last pass's path.

    The residual ``x0 + x_end`` increases with slope between 1 and 2.  Newton's method, kept
    inside ``bracket``: in granular media the slope of the map is known in closed form (the
    stroke is autonomous in the driven end's displacement ``y``, so ``dx_end/dx0 =
    G(x_end)/G(x0)``, the ratio of the rates at the two ends); in viscous fluids it starts
    from the linearised map's ``exp(-3 pi K)`` and continues as the secant.  Brent's method
    is the fallback.  ``deadline`` is checked before every pass.
    """
    lo, hi = bracket

    def residual(x: float) -> float:
        if deadline is not None:
            deadline.check()
        return x + level.run(x, forces=False)[0]

    x = 0.5 * (lo + hi) if guess is None else guess
    slope = 1.0 + math.exp(-3.0 * math.pi * model.K)
    last = None
    for _ in range(30):
        if deadline is not None:
            deadline.check()
        x_end, _, w0, w1 = level.run(x, forces=False)
        f = x + x_end
        if abs(f) <= 1e-13:
            return x
        if f > 0.0:
            hi = x
        else:
            lo = x
        if model.strokes:
            slope = 1.0 + w1 / w0 if w0 != 0.0 else 1.0
        elif last is not None and last[0] != x:
            slope = (f - last[1]) / (x - last[0])
        last = (x, f)
        new = x - f / slope if slope > 0.0 else math.nan
        if model.strokes and abs(f) <= 1e-7 and lo < new < hi:
            # The slope is exact up to the discretisation's O(h^3): from a residual this
            # small one update leaves ~1e-10, below any rtol asked of F; no pass to check it.
            return new
        x = new if lo < new < hi else 0.5 * (lo + hi)
        if hi - lo <= 1e-14:
            break
    if not residual(lo) < 0.0 < residual(hi):
        # Only a grid too coarse for the motion (steps of several rod lengths of travel)
        # breaks the residual's monotonicity.
        raise SolverError(f'no periodic orbit in [{lo:.6g}, {hi:.6g}] at this resolution')
    # Imported here, as in asymptotics: the simulator imports this module, never this path.
    from scipy.optimize import brentq

    x = float(brentq(residual, lo, hi, xtol=1e-14, rtol=1e-15))
    residual(x)
    return x


def mean_thrust(medium: str, b: float, K: float, *, ratio: float = RATIO,  # noqa: N803
                gamma0: float = GAMMA0, drag_ratio: float = DRAG_RATIO,
                rtol: float = 1e-6, max_steps: int = 1 << 14,
                waveform: Waveform = SINE, time_limit: float | None = None,
                deadline: Deadline | None = None) -> SteadyState:
    """
    Return the periodic steady state and its mean propulsive force ``F``.

    By direct time integration of the drive ``waveform`` (the paper's sine by default);
    the turning points are at ``t = +-pi/2`` for every waveform, and the grids end steps
    there, so a triangle's velocity jump never falls inside a step.

    :param rtol: accuracy wanted on ``F``, relative to ``|F|`` but at least to
        ``1e-3 J_max`` in granular media and ``1e-9 b^2`` in viscous fluids, so that a
        thrust near 0 (very stiff springs, no drag anisotropy) needs no absurd resolution.
    :param time_limit: seconds of CPU time allowed (this thread's; None: no limit), checked
        between passes (:mod:`flapper_ros.core.deadline`).
    :param deadline: a :class:`~flapper_ros.core.deadline.Deadline` to keep instead.
    :raises ConfigurationError: (a ``ValueError``) for a non-finite or out-of-domain argument.
    :raises SolverError: if the requested accuracy is not reached within ``max_steps``.
    :raises TimeLimitError: if the time runs out (or the deadline is cancelled) first.
    """
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ConfigurationError(f'rtol must be finite and > 0, got {rtol!r}')
    limit = deadline_of(time_limit, deadline)
    model = make_model(medium, b, K, ratio=ratio, gamma0=gamma0, drag_ratio=drag_ratio,
                       waveform=waveform)
    kind = model.kind
    if b == 0.0:
        return SteadyState(kind, b, K, 0.0, 0.0, 0.0, 0)
    bracket = _orbit_bracket(model)
    floor = thrust_floor(model)
    previous: float | None = None
    change: float | None = None
    x0: float | None = None
    crossing: float | None = None
    # Start with steps of at most about one rod length of the driven end's travel.
    n = 8
    if not 8.0 * abs(b) * waveform.peak_velocity <= max_steps:
        # (A b beyond the floats' range would double n forever.)
        raise SolverError(f'b = {b:g} needs more than {max_steps} steps a half period '
                          "(8 |b| times the peak speed, to resolve the driven end's travel)")
    while n < 8.0 * abs(b) * waveform.peak_velocity:
        n *= 2
    while n <= max_steps:
        if limit is not None:
            limit.check()
        # The orbit and its thrust on one grid, graded where the last level found phi = 0.
        steps = uniform_steps(n) if crossing is None else graded_steps(n, crossing)
        level = _Level(model, steps)
        try:
            x0 = _orbit(model, level, bracket, x0, limit)
        except SolverError:
            if previous is not None:
                raise
            n *= 2  # still too coarse: refine before the first level counts
            continue
        if model.strokes:
            offset = crossing_offset(np.array(level.path()), _start(model))
            crossing = None if math.isnan(offset) else float(offset)
        thrust = level.run(x0, forces=True)[1]
        if previous is not None:
            # Once the error behaves like C h^p the change falls at least fourfold per level
            # and keeps its sign; then Richardson gives the error left, |change| / (2^p - 1),
            # with the observed order p (3 in the asymptotic regime, nearer 2 in stiff
            # swings). Until then (coarse levels can agree by chance, and at large K_g the
            # error oscillates) take the whole change as the error.
            last, change = change, thrust - previous
            order = 0.0
            if last is not None and abs(change) <= abs(last) / 4.0 and change * last >= 0.0:
                order = min(3.0, math.log2(abs(last / change))) if change else 0.0
            error = abs(change) / (2.0 ** order - 1.0) if order else abs(change)
            # And trust no level that crosses the swing from the turning point to phi = 0 in
            # fewer than 16 steps: coarser ones can agree by chance (K_g = 9.7: 6 steps
            # there, two levels agree to 3e-5 and both miss F by 2e-4).
            resolved = crossing is None or 1.5 * crossing * n / math.pi >= 16.0
            if resolved and error <= rtol * max(abs(thrust), floor):
                return SteadyState(kind, b, K, thrust, _amplitude(model, x0, n), error,
                                   2 * len(steps))
        previous = thrust
        n *= 2
    raise SolverError(f'mean thrust did not reach rtol={rtol:g} within {max_steps} steps')


def _amplitude(model: Model, x0: float, n: int) -> float:
    if model.strokes:
        return abs(x0)  # phi falls monotonically from phi_s to -phi_s over the stroke
    level = _Level(model, uniform_steps(n))
    level.run(x0, forces=False)
    return max(abs(x0), *(abs(x) for _, x in level.path()))


def march(model: Model, steps_per_period: int = 256, rtol: float = 1e-9,
          max_periods: int = 10_000) -> tuple[float, int]:
    """
    Reach the periodic steady state the long way: period after period from ``theta = 0``.

    Stops when two successive periods' mean thrust agree to ``rtol`` (relative, with the
    floor of :func:`mean_thrust`); works for either sign of ``b``.  An independent check of
    the fixed-point shortcut.

    :return: ``(F, periods)``, the last period's mean thrust and the periods it took.
    :raises SolverError: if it has not settled after ``max_periods``.
    """
    if steps_per_period % 4:
        raise ConfigurationError(
            f'steps_per_period must be a multiple of 4, got {steps_per_period}')
    quarter = [math.pi / 2 / (steps_per_period // 4)] * (steps_per_period // 4)
    floor = thrust_floor(model)
    sign_b = 1.0 if model.b >= 0.0 else -1.0
    t, sigma = 0.0, sign_b if model.strokes else 1.0
    x, previous = 0.0, None
    w, _ = model.solve(t, x)
    for period in range(1, max_periods + 1):
        fx = 0.0
        for k in range(4):
            end = integrate(model, t, x, w, quarter, sigma)
            x, w = end.x, end.w
            fx += end.integrals[0]
            t = (period - 1) * 2.0 * math.pi + (k + 1) * math.pi / 2
            if model.strokes and k in (0, 2):  # t = pi/2 or 3 pi/2: the driven end turns
                sigma, x, w, _ = turn_stroke(model, t, x, sigma)
        thrust = -fx / (2.0 * math.pi)
        if previous is not None and abs(thrust - previous) <= rtol * max(abs(thrust), floor):
            return thrust, period
        previous = thrust
    raise SolverError(f'no periodic steady state after {max_periods} periods')


def steady_mean_thrust(config: FlapperConfig, rtol: float = 1e-8) -> float:
    """Return the paper's ``F`` for an SI configuration, in newtons (positive: propulsive)."""
    state = mean_thrust(config.medium, config.b, config.K, ratio=config.C_S / config.C_F,
                        gamma0=config.gamma0, drag_ratio=config.drag_ratio, rtol=rtol,
                        waveform=config.drive)
    return state.mean_thrust * config.force_scale
