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
Online search for the maximum of a noisy, unimodal function of one parameter (ask / tell).

:class:`OptimumSearch` knows nothing about what it tunes: it proposes a value (:meth:`ask`),
is told the mean measured there (:meth:`tell`), and says when it has located the maximum.
No rclpy here; the ``optimizer`` node drives it over ROS.

Method: successive local quadratic regression in ``u = log(value)`` (or in the value itself
when the range is not positive), in rounds of three probes ``c - h, c, c + h``.  After each
round a quadratic is fitted by least squares, weighted by the periods averaged, to every probe
within ``1.5 h`` of the centre ``c``:

- concave with its vertex within ``h``: the maximum is bracketed; the vertex becomes the
  new centre and ``h`` halves, but never below the half-width at which the curvature lifts
  the centre above the ends by three times the noise of a probe's mean (pooled from the
  spread of the periods within each probe, as the scatter of a fit would also hold the
  curve's misfit), so noise cannot drown the design.  Where noise holds ``h`` so, the vertex
  is refined by a cubic fitted over ``3 h``, which the earlier rounds' probes determine: a
  curve like ``F(K)`` is skewed, and a parabola's vertex over a fixed ``h`` stays biased
  towards the flatter side, by about ``0.3 h^2`` there;
- otherwise the maximum is outside the design: the centre moves up to ``2 h`` towards it.

Bracketing comes first: one probe at a time uphill, the step growing by the golden ratio
from ``h``, until a probe falls below the best; that brackets a maximum a factor of 10 away
in about five probes.

It has converged when a bracketed vertex moved by less than ``tolerance`` (relative, on the
value) since the previous round and twice its standard error is below ``tolerance`` too.
With noise the second condition may need more probes than a budget allows; the estimate,
the last bracketed vertex, is then still the best there is.

Why not golden-section or Brent: they compare single values, and near a smooth maximum two
values differ by less than the noise (at 1 % noise a golden-section search on a curve like
``F(K)`` wanders over +-10 %); a regression instead takes its information from the slopes on
both sides, where the signal is large, and averages every probe in the window.  Why not
extremum seeking with a dither: it estimates one gradient per dither cycle of several
measurement periods and climbs at a fixed gain, so a start a factor of 10 away takes hundreds
of periods; the expanding rounds here cover it in a handful.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from flapper_ros.core.errors import ConfigurationError
import numpy as np

# Shrink factor of the half-width per bracketed round; growth of the bracketing step.
SHRINK, GROW = 0.5, 1.618
# Probes within this fraction of h of a design point stand for it (no new probe needed).
REUSE = 0.25
# Windows of the quadratic and of the cubic fits around the centre, in half-widths.
WINDOW, CUBIC_WINDOW = 1.5, 3.0
# The end points must lie this many residual scatters below the centre's fitted value.
NOISE_MARGIN = 6.0


@dataclass(frozen=True)
class Probe:
    """One measurement: the parameter value, the mean measured there, over ``periods``."""

    value: float
    mean: float
    periods: int
    spread: float = math.nan  # standard deviation of the single periods, if periods > 1


@dataclass(frozen=True)
class Estimate:
    """The search's best value so far, the mean expected there, and whether it is final."""

    value: float
    mean: float
    converged: bool
    standard_error: float  # of the value, relative (in u); inf until a fit gives one
    message: str


class OptimumSearch:
    """
    Locate the maximum of a noisy unimodal function of one parameter, one probe at a time.

    :param initial: the first value probed.
    :param minimum: lower bound of the search (inclusive; ``-inf`` for none).
    :param maximum: upper bound of the search (inclusive; ``inf`` for none).
    :param tolerance: relative tolerance on the value, > 0.
    :param step: first half-width, relative (a factor ``exp(step)`` in log scale); 0 picks
        0.35 (a factor 1.4), or in linear scale a quarter of ``|initial|`` or of the range.
    :raises ValueError: naming the argument that is out of its domain.
    """

    def __init__(self, initial: float, *, minimum: float = -math.inf,
                 maximum: float = math.inf, tolerance: float = 0.01, step: float = 0.0) -> None:
        if math.isnan(minimum) or math.isnan(maximum) or not minimum < maximum:
            raise ConfigurationError(f'minimum must be < maximum, got {minimum!r} and {maximum!r}')
        if not (math.isfinite(initial) and minimum <= initial <= maximum):
            raise ConfigurationError(
                f'initial must be finite and within [{minimum!r}, {maximum!r}], got {initial!r}')
        if not (math.isfinite(tolerance) and tolerance > 0.0):
            raise ConfigurationError(f'tolerance must be finite and > 0, got {tolerance!r}')
        if not (math.isfinite(step) and step >= 0.0):
            raise ConfigurationError(f'step must be finite and >= 0, got {step!r}')
        self.log_scale = minimum >= 0.0 and initial > 0.0
        if self.log_scale:
            self._low = math.log(minimum) if minimum > 0.0 else -math.inf
            self._high = math.log(maximum)
            self._tol = math.log1p(tolerance)
            h = step or 0.35
        else:
            self._low, self._high = minimum, maximum
            self._tol = tolerance * max(abs(initial), 1e-12)
            span = maximum - minimum
            h = step * max(abs(initial), 1e-12) or (
                span / 8.0 if math.isfinite(span) else max(abs(initial), 1.0) / 4.0)
        self.tolerance = tolerance
        self.probes: list[Probe] = []
        self._u: list[float] = []
        self._h = h
        self._step = h
        self._centre = self._clamp(self._to_u(initial))
        u0 = self._centre
        u1 = u0 + h if u0 + h <= self._high else u0 - h
        self._queue: list[float] = [u0, self._clamp(u1)]
        self._bracketing = True
        self._estimate = Estimate(initial, math.nan, False, math.inf, 'not measured yet')
        self._previous_vertex: float | None = None

    # --- coordinates ---------------------------------------------------------------------

    def _to_u(self, value: float) -> float:
        return math.log(value) if self.log_scale else value

    def _to_value(self, u: float) -> float:
        return math.exp(u) if self.log_scale else u

    def _clamp(self, u: float) -> float:
        return min(max(u, self._low), self._high)

    # --- ask / tell ----------------------------------------------------------------------

    @property
    def estimate(self) -> Estimate:
        """Return the best value so far (the fitted vertex once there is one)."""
        return self._estimate

    @property
    def converged(self) -> bool:
        return self._estimate.converged

    def ask(self) -> float:
        """
        Return the next value to probe.

        :raises RuntimeError: once converged.
        """
        if self.converged:
            raise RuntimeError('the search has converged: nothing more to probe')
        return self._to_value(self._queue[0])

    def tell(self, value: float, mean: float, periods: int = 1,
             spread: float = math.nan) -> Estimate:
        """
        Record ``mean``, measured at ``value`` (the last :meth:`ask`) over ``periods``.

        ``spread``, the standard deviation of the single periods' means, measures the noise
        (the scatter of a fit would mistake the curve's departure from a parabola for it).

        :raises ValueError: if ``mean`` is not finite or ``periods`` < 1.
        """
        if not math.isfinite(mean):
            raise ConfigurationError(f'mean must be finite, got {mean!r}')
        if periods < 1:
            raise ConfigurationError(f'periods must be >= 1, got {periods!r}')
        u = self._to_u(value)
        self.probes.append(Probe(value, mean, periods, spread))
        self._u.append(u)
        if self._queue and math.isclose(self._queue[0], u, rel_tol=1e-12, abs_tol=1e-12):
            self._queue.pop(0)
        if not self._estimate.converged and not math.isfinite(self._estimate.mean):
            self._estimate = Estimate(value, mean, False, math.inf, 'first probe')
        if not self._queue:
            if self._bracketing:
                self._bracket()
            else:
                self._end_round()
        return self._estimate

    # --- bracketing: one probe at a time, uphill, doubling the step ----------------------

    def _bracket(self) -> None:
        order = np.argsort(self._u)
        u = np.array(self._u)[order]
        y = np.array([p.mean for p in self.probes])[order]
        i = int(np.argmax(y))
        best = self.probes[int(order[i])]
        self._estimate = Estimate(best.value, best.mean, False, math.inf, 'climbing')
        if 0 < i < len(u) - 1:
            # Lower on both sides: the maximum lies within (u[i - 1], u[i + 1]).
            left, mid, right = u[i - 1], u[i], u[i + 1]
            self._bracketing = False
            fit = _quadratic(u[i - 1:i + 2] - mid, y[i - 1:i + 2], np.ones(3))
            offset = (-fit.slope / (2.0 * fit.curvature)
                      if fit is not None and fit.curvature < 0.0 else 0.0)
            self._centre = min(max(mid + offset, left), right)
            self._h = 0.5 * min(right - mid, mid - left)
            self._plan_round()
            return
        direction = 1.0 if i == len(u) - 1 else -1.0
        if (direction > 0 and u[i] >= self._high) or (direction < 0 and u[i] <= self._low):
            self._estimate = Estimate(best.value, best.mean, True, 0.0, 'at the bound')
            return
        self._step *= GROW
        self._queue = [self._clamp(u[i] + direction * self._step)]

    # --- rounds --------------------------------------------------------------------------

    def _plan_round(self) -> None:
        c, h = self._clamp(self._centre), self._h
        # Keep the design inside the bounds: shift it off a bound rather than fold it.
        if c - h < self._low:
            c = min(self._low + h, self._high)
        if c + h > self._high:
            c = max(self._high - h, self._low)
        self._centre = c
        design = [self._clamp(u) for u in (c, c - h, c + h)]
        # Probe the design points no earlier probe stands for; once all are covered (noise
        # keeps h from shrinking), the least covered one, so the window keeps filling.
        cover = [sum(abs(u - seen) <= REUSE * h for seen in self._u) for u in design]
        least = min(cover)
        self._queue = [u for u, n in zip(design, cover) if n == least]

    def _period_noise(self) -> float | None:
        """Return the noise of one period, pooled from the probes' spreads; None if none."""
        pairs = [(p.periods - 1, p.spread) for p in self.probes
                 if p.periods > 1 and math.isfinite(p.spread)]
        dof = sum(n for n, _ in pairs)
        return math.sqrt(sum(n * s * s for n, s in pairs) / dof) if dof else None

    def _cubic_peak(self, c: float, h: float, offset: float) -> float:
        """Return the offset of the cubic's maximum near ``offset``, or ``offset`` itself."""
        u = np.array(self._u) - c
        y = np.array([p.mean for p in self.probes])
        w = np.array([float(p.periods) for p in self.probes])
        inside = np.abs(u) <= CUBIC_WINDOW * h * (1.0 + 1e-9)
        x, y, w = u[inside], y[inside], w[inside]
        if len(np.unique(np.round(x / h, 3))) < 5:
            return offset
        design = np.stack([np.ones_like(x), x, x * x, x ** 3], axis=1)
        root = np.sqrt(w)
        a = np.linalg.lstsq(design * root[:, None], y * root, rcond=None)[0]
        roots = np.roots([3.0 * a[3], 2.0 * a[2], a[1]])
        peaks = [r.real for r in roots if abs(r.imag) < 1e-12
                 and 2.0 * a[2] + 6.0 * a[3] * r.real < 0.0 and abs(r.real - offset) <= h]
        return min(peaks, key=lambda r: abs(r - offset)) if peaks else offset

    def _window(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u = np.array(self._u)
        y = np.array([p.mean for p in self.probes])
        w = np.array([float(p.periods) for p in self.probes])
        inside = np.abs(u - self._centre) <= WINDOW * self._h * (1.0 + 1e-9)
        return u[inside], y[inside], w[inside]

    def _end_round(self) -> None:
        c, h = self._centre, self._h
        u, y, w = self._window()
        fit = _quadratic(u - c, y, w)
        best_u = float(u[np.argmax(y)])
        # The fit, where it is concave: only then has it a vertex to move to.
        concave = fit if fit is not None and fit.curvature < 0.0 else None
        offset = (-concave.slope / (2.0 * concave.curvature) if concave is not None
                  else best_u - c)
        if concave is not None and abs(offset) <= h:
            pooled = self._period_noise()
            # The scatter of the residuals also holds the curve's misfit: the larger of the
            # two judges convergence, the noise alone how far h may shrink.
            error = concave.vertex_error(offset, concave.scatter if pooled is None
                                         else max(pooled, concave.scatter))
            noise = concave.scatter if pooled is None else pooled
            periods = sum(p.periods for p in self.probes) / len(self.probes)
            floor = math.sqrt(NOISE_MARGIN * noise / math.sqrt(periods) / -concave.curvature)
            if floor > h * SHRINK:
                # Noise holds h: a parabola's bias (a skewed curve) would stay; a cubic over
                # a wider window, which earlier rounds' probes determine, removes most of it.
                offset = self._cubic_peak(c, h, offset)
            vertex = self._clamp(c + offset)
            moved = (abs(vertex - self._previous_vertex) if self._previous_vertex is not None
                     else math.inf)
            self._previous_vertex = vertex
            done = 2.0 * error <= self._tol and moved <= self._tol
            self._estimate = Estimate(
                self._to_value(vertex), concave.value(offset), done, error,
                'converged' if done else f'bracketed, moved {moved:.3g}, error {error:.3g}')
            self._centre, self._h = vertex, max(h * SHRINK, min(floor, h), self._tol)
        else:
            # The maximum is outside the design (or noise hides the curvature): move towards
            # it by at most 2 h, keeping h.
            target = self._clamp(c + max(-2.0 * h, min(2.0 * h, offset)))
            self._previous_vertex = None
            at_bound = target == c and c in (self._low, self._high)
            message = 'at the bound' if at_bound else 'the maximum is outside the design'
            previous = self._estimate
            if at_bound or not math.isfinite(previous.standard_error):
                # Nothing bracketed yet: the best so far is the best measured.
                best = max(self.probes, key=lambda p: p.mean)
                previous = Estimate(best.value, best.mean, False, math.inf, message)
            self._estimate = Estimate(previous.value, previous.mean, at_bound,
                                      previous.standard_error, message)
            self._centre = target
        if not self._estimate.converged:
            self._plan_round()


@dataclass(frozen=True)
class _Fit:
    """Weighted least-squares quadratic ``y = a + b x + c x^2`` and its parameter covariance."""

    coefficients: np.ndarray
    normal_inverse: np.ndarray  # (X^T W X)^-1; inf when the fit interpolates
    scatter: float  # residual standard deviation per unit weight (0 when it interpolates)

    @property
    def slope(self) -> float:
        return float(self.coefficients[1])

    @property
    def curvature(self) -> float:
        return float(self.coefficients[2])

    def value(self, x: float) -> float:
        a, b, c = self.coefficients
        return float(a + b * x + c * x * x)

    def vertex_error(self, x: float, noise: float) -> float:
        """Return the standard error of the vertex ``-b / (2 c)``, to first order."""
        b, c = self.coefficients[1], self.coefficients[2]
        if not np.all(np.isfinite(self.normal_inverse)):
            return math.inf
        gradient = np.array([0.0, -1.0 / (2.0 * c), b / (2.0 * c * c)])
        variance = noise * noise * (gradient @ self.normal_inverse @ gradient)
        return float(math.sqrt(max(variance, 0.0)))


def _quadratic(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> _Fit | None:
    """Fit a quadratic; None with fewer than three distinct abscissae."""
    if len(np.unique(np.round(x, 12))) < 3:
        return None
    design = np.stack([np.ones_like(x), x, x * x], axis=1)
    root = np.sqrt(w)
    coefficients, *_ = np.linalg.lstsq(design * root[:, None], y * root, rcond=None)
    dof = len(x) - 3
    if dof > 0:
        residual = (y - design @ coefficients) * root
        scatter = float(math.sqrt(residual @ residual / dof))
        normal_inverse = np.linalg.inv(design.T @ (design * w[:, None]))
    else:
        # Exact interpolation: nothing measures the noise or the misfit yet.
        scatter, normal_inverse = 0.0, np.full((3, 3), np.inf)
    return _Fit(coefficients, normal_inverse, scatter)
