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
The stroke method: the granular mean thrust ``F`` for all amplitudes ``b`` at one ``K_g``.

The granular force does not depend on speed, so within a stroke the rod angle ``phi`` obeys
``dphi/ds = W(phi)`` in the distance ``s`` the driven end has travelled, with the same ``W``
for every ``b``.  Every periodic orbit, whatever ``b``, is a piece of the one trajectory that
starts at the stationary angle ``Theta`` (sec. IV B) and falls towards ``-Theta``; tabulated
once, it gives the thrust for all ``b`` at the cost of about one
:func:`~flapper_ros.core.thrust.mean_thrust` call (:func:`stroke_thrust`).

The same holds for every drive waveform (:mod:`flapper_ros.core.waveform`): the orbit, a
piece of the path ``phi(s)``, is the same for all of them, and a waveform changes ``F`` only
through the time the stroke spends at each point of it, ``F = -(1/pi) int F_x(s(t)) dt``
with ``s = s0 + b (1 + Y(t))``.  For the triangle that is the plain average of ``-F_x`` over
the stroke's travel, times ``2/pi``.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from flapper_ros.core.asymptotics import steady_angle
from flapper_ros.core.dynamics import GranularModel
from flapper_ros.core.errors import ConfigurationError, SolverError
from flapper_ros.core.jit import kernel
from flapper_ros.core.medium import GAMMA0, Medium, RATIO
from flapper_ros.core.orbit_pass import stroke_nodes
from flapper_ros.core.quadrature import gauss_legendre
from flapper_ros.core.thrust import make_model, SteadyState, thrust_floor
from flapper_ros.core.waveform import SINE, SINE_CODE, TANH_CODE, TRIANGLE_CODE, Waveform
import numpy as np

# A piece's map: phi(x) and its first two derivatives, at the nodes x.
_Map = tuple[np.ndarray, np.ndarray, np.ndarray]


def rotation_rate(model: GranularModel, phi: float, w: float) -> tuple[float, float]:
    """
    Return ``W`` solving the torque balance ``J(phi, W) + K phi = 0``, and ``dW/dphi``.

    :meth:`GranularModel.solve <flapper_ros.core.dynamics.GranularModel.solve>` from the guess
    ``w``; the slope from the balance's partial derivatives there.
    """
    w, _ = model.solve(0.0, phi, w)
    return w, model.slope(0.0, phi, w)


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
        # Imported here: a sweep without stroke tables need not pay for scipy.interpolate.
        from scipy.interpolate import CubicHermiteSpline, CubicSpline

        self.model = model
        self.n = n
        theta = steady_angle(model.K, model.medium.ratio, model.medium.gamma0)
        x = np.linspace(0.0, 1.0, n + 1)
        # Per piece: W, dW/dphi and F_x at the nodes, kept for refinement.
        self.nodes: list[np.ndarray] = []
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
        # One piecewise cubic over the whole table for each (scipy's PPoly layout: its
        # coefficients by descending power, one column per piece), for the kernels below.
        self.breaks = np.concatenate(breaks)
        self.phi_c = np.ascontiguousarray(np.concatenate(phi_c, axis=1))
        self.fx_c = np.ascontiguousarray(np.concatenate(fx_c, axis=1))
        self.end = float(self.breaks[-1])
        self.s_zero = float(self.breaks[2 * n])  # where phi = 0, the second piece's end

    def _maps(self, theta: float, limit: float) -> list[Callable[[np.ndarray], _Map]]:
        """Return each piece's ``phi(x)`` with its first two derivatives."""
        d0, d1 = limit - theta, limit - 0.5 * theta
        top = math.log(d1 / d0)
        half, low = 0.5 * theta, (1.0 - self.DELTA) * theta
        v0, dv = math.log(self.DELTA), math.log(self.EPS / self.DELTA)

        # Theta -> Theta/2, geometric towards the medium's limit
        def near_top(x: np.ndarray) -> _Map:
            e = d0 * np.exp(top * x)
            return limit - e, -top * e, -top * top * e

        def upper(x: np.ndarray) -> _Map:  # Theta/2 -> 0, quadratic at 0
            y = 1.0 - x
            return half * y * y, -2.0 * half * y, np.full_like(x, 2.0 * half)

        def lower(x: np.ndarray) -> _Map:  # 0 -> -(1 - DELTA) Theta, quadratic at 0
            return -low * x * x, -2.0 * low * x, np.full_like(x, -2.0 * low)

        def near_pole(x: np.ndarray) -> _Map:  # towards -Theta, geometric
            e = theta * np.exp(v0 + dv * x)
            return e - theta, dv * e, dv * dv * e

        return [near_top, upper, lower, near_pole]

    def _solve(self, phis: np.ndarray, guesses: np.ndarray | None, w: float = 0.0
               ) -> np.ndarray:
        """Return ``W``, ``dW/dphi`` and ``F_x`` at each angle, from the torque balance."""
        model = self.model
        medium = model.medium
        ok, nodes, phi, w = stroke_nodes(
            model.K, medium.mu2, medium.weight, medium.max_torque,
            np.ascontiguousarray(phis, dtype=float),
            np.zeros(len(phis)) if guesses is None
            else np.ascontiguousarray(guesses, dtype=float),
            guesses is not None, float(w))
        if not ok:
            phi, w = float(phi), float(w)
            rotation_rate(model, phi, w)  # the same balance, which raises saying why
            raise SolverError(f'the torque balance has no solution at phi={phi!r}')
        return nodes

    def angle(self, s: np.ndarray) -> np.ndarray:
        """Return ``phi`` at distances ``s >= 0`` from the start of the table."""
        return cubic_values(self.phi_c, self.breaks, np.ascontiguousarray(s, dtype=float))

    def starts(self, bs: np.ndarray) -> np.ndarray:
        """
        Return the distance ``s0`` where each orbit starts, for each ``b > 0``.

        Where ``phi(s0 + 2 b) = -phi(s0)`` (the half-period symmetry), found by bisection
        (the left side falls strictly with ``s0``); it depends on the path alone, not on
        the waveform, so several waveforms share it (:func:`waveform_thrusts`).
        """
        return orbit_starts(self.phi_c, self.breaks, self.s_zero,
                            np.ascontiguousarray(bs, dtype=float))

    def thrust(self, bs: np.ndarray, waveform: Waveform = SINE,
               starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the mean thrust and the amplitude ``phi(s0)`` of the orbit for each ``b > 0``.

        The orbit starts at ``s0`` (:meth:`starts`, or ``starts`` when given).  Then ``F =
        -(1/pi) int F_x dt`` over ``t`` in ``[-pi/2, pi/2]`` with ``s = s0 + b (1 + Y(t))``
        (``Y = sin`` for the sine): Gauss rules between breakpoints at every table node the
        stroke passes, so that the integrand is smooth between them (:func:`stroke_sums`).
        """
        if starts is None:
            starts = self.starts(bs)
        sums = stroke_sums(self.fx_c, self.breaks, np.ascontiguousarray(bs, dtype=float),
                           np.ascontiguousarray(starts, dtype=float), *waveform.kernel_args)
        return -sums / math.pi, self.angle(starts)


@kernel
def _position(wave: int, shape: float, t: float) -> float:
    """``Waveform.position`` of one phase."""
    if wave == SINE_CODE or (wave == TANH_CODE and shape == 0.0):
        return math.sin(t)
    if wave == TRIANGLE_CODE:
        return 2.0 / math.pi * math.asin(max(-1.0, min(1.0, math.sin(t))))
    return math.tanh(shape * math.sin(t)) / math.tanh(shape)


@kernel
def _phase(wave: int, shape: float, u: float) -> float:
    """``Waveform.phase_of`` one position."""
    u = max(-1.0, min(1.0, u))
    if wave == SINE_CODE or (wave == TANH_CODE and shape == 0.0):
        return math.asin(u)
    if wave == TRIANGLE_CODE:
        return 0.5 * math.pi * u
    v = u * math.tanh(shape)
    # u = +-1 at a shape where tanh rounds to 1: arctanh is infinite, the phase +-pi/2.
    inner = math.copysign(math.inf, v) if abs(v) >= 1.0 else math.atanh(v) / shape
    return math.asin(max(-1.0, min(1.0, inner)))


@kernel
def _piece(breaks: np.ndarray, s: float, k: int) -> int:
    """
    Return the piece ``i`` of a piecewise cubic with ``breaks[i] <= s < breaks[i + 1]``.

    From the guess ``k`` forward (the callers mostly ask in increasing ``s``), else by
    bisection; the last piece for ``s`` at or past the end (as ``scipy``'s ``PPoly``).
    """
    last = breaks.shape[0] - 2
    if k < 0 or k > last or s < breaks[k]:
        lo, hi = 0, last + 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if breaks[mid] <= s:
                lo = mid
            else:
                hi = mid
        return lo
    while k < last and breaks[k + 1] <= s:
        k += 1
    return k


@kernel
def _cubic(c: np.ndarray, breaks: np.ndarray, k: int, s: float) -> float:
    """Evaluate piece ``k`` of the piecewise cubic ``(c, breaks)`` (``PPoly`` layout) at ``s``."""
    d: float = s - breaks[k]
    value: float = ((c[0, k] * d + c[1, k]) * d + c[2, k]) * d + c[3, k]
    return value


@kernel
def cubic_values(c: np.ndarray, breaks: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Evaluate the piecewise cubic ``(c, breaks)`` at each ``s >= 0``, constant past its end."""
    end = breaks[-1]
    out = np.empty(s.shape[0])
    for j in range(s.shape[0]):
        x = min(s[j], end)
        out[j] = _cubic(c, breaks, _piece(breaks, x, -1), x)
    return out


@kernel
def orbit_starts(phi_c: np.ndarray, breaks: np.ndarray, s_zero: float,
                 bs: np.ndarray) -> np.ndarray:
    """
    Return each orbit's start ``s0`` in ``[0, s_zero]``: ``phi(s0) + phi(s0 + 2 b) = 0``.

    64 bisections of the table's ``phi(s)`` (``phi_c`` on ``breaks``, constant past its end).
    """
    end = breaks[-1]
    out = np.empty(bs.shape[0])
    for j in range(bs.shape[0]):
        lo, hi = 0.0, s_zero
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            a = min(mid, end)
            z = min(mid + 2.0 * bs[j], end)
            total = (_cubic(phi_c, breaks, _piece(breaks, a, -1), a)
                     + _cubic(phi_c, breaks, _piece(breaks, z, -1), z))
            if total > 0.0:
                lo = mid
            else:
                hi = mid
        out[j] = 0.5 * (lo + hi)
    return out


# The rule on [0, 1] between the breakpoints of a stroke's thrust integral (stroke_sums).
_GAUSS = gauss_legendre(4)
# The phases every stroke's integral has breakpoints at, beside those of the table's nodes.
_UNIFORM = np.linspace(-0.5 * math.pi, 0.5 * math.pi, 65)


@kernel
def stroke_sums(fx_c: np.ndarray, breaks: np.ndarray, bs: np.ndarray, starts: np.ndarray,
                wave: int, shape: float) -> np.ndarray:
    """
    Return ``int F_x(s0 + b (1 + Y(t))) dt`` over the rising stroke, for each ``(b, s0)``.

    ``F_x(s)``: the piecewise cubic ``(fx_c, breaks)``, constant past its end.  The phases
    of 65 equal steps and of every table node the stroke passes (those in ``(s0, s0 + 2b)``)
    split the stroke; a 4-point Gauss rule integrates between them.
    """
    end = breaks[-1]
    out = np.empty(bs.shape[0])
    for j in range(bs.shape[0]):
        b, s0 = bs[j], starts[j]
        node = np.searchsorted(breaks, s0, side='right')  # the first node past s0
        stop = np.searchsorted(breaks, s0 + 2.0 * b, side='left')
        u = 0
        k = -1
        total = 0.0
        ta = -math.inf
        while u < _UNIFORM.shape[0] or node < stop:
            # The next phase in increasing order, of the uniform ones or the nodes'.
            tn = _phase(wave, shape, (breaks[node] - s0) / b - 1.0) if node < stop else math.inf
            if u < _UNIFORM.shape[0] and _UNIFORM[u] <= tn:
                tb = _UNIFORM[u]
                u += 1
                if tb == tn:
                    node += 1
            else:
                tb = tn
                node += 1
            if tb <= ta:
                continue  # equal phases: no interval
            if ta > -math.inf:
                width = tb - ta
                for eta, weight in _GAUSS:
                    s = min(s0 + b * (1.0 + _position(wave, shape, ta + width * eta)), end)
                    k = _piece(breaks, s, k)
                    total += width * weight * _cubic(fx_c, breaks, k, s)
            ta = tb
        out[j] = total
    return out


def stroke_thrust(K: float, bs: Sequence[float], *, ratio: float = RATIO,  # noqa: N803
                  gamma0: float = GAMMA0, rtol: float = 1e-6, max_nodes: int = 4096,
                  waveform: Waveform = SINE) -> list[SteadyState]:
    """
    Return the granular periodic steady state for every amplitude in ``bs`` at one ``K_g``.

    ``waveform``: the drive (the sine by default); see the module's docstring.

    Same results as :func:`~flapper_ros.core.thrust.mean_thrust` to ``rtol`` (with its floor of
    ``1e-3 J_max``), from one tabulated stroke (see the module's docstring) whose nodes are
    doubled until two successive tables agree to ``rtol``; ``error`` is their difference,
    a conservative estimate: the tables converge about as ``n^-4``, but not yet at their
    coarsest.  ``steps_per_period`` holds the table's node count.  ``F(-b) = F(b)``, and
    ``b = 0`` gives 0.

    :raises ConfigurationError: (a ``ValueError``) for a non-finite or out-of-domain argument.
    :raises SolverError: if ``rtol`` is not reached with ``max_nodes`` nodes per piece.
    """
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ConfigurationError(f'rtol must be finite and > 0, got {rtol!r}')
    model = make_model(Medium.GRANULAR, 1.0, K, ratio=ratio, gamma0=gamma0)
    assert isinstance(model, GranularModel)
    amplitudes = np.abs(np.array([float(b) for b in bs]))
    if not np.all(np.isfinite(amplitudes)):
        raise ConfigurationError(f'b must be finite, got {list(bs)!r}')
    moving = amplitudes > 0.0
    if not moving.any():
        return [SteadyState(Medium.GRANULAR, float(b), float(K), 0.0, 0.0, 0.0, 0) for b in bs]
    floor = thrust_floor(model)
    table = _Stroke(model, 32)
    previous, _ = table.thrust(amplitudes[moving], waveform)
    while True:
        if 2 * table.n > max_nodes:
            raise SolverError(f'stroke table did not reach rtol={rtol:g} within {max_nodes} '
                              'nodes per piece')
        table = _Stroke(model, 2 * table.n, table)
        thrust, amplitude = table.thrust(amplitudes[moving], waveform)
        error = np.abs(thrust - previous)
        if np.all(error <= rtol * np.maximum(np.abs(thrust), floor)):
            break
        previous = thrust
    out_f = np.zeros_like(amplitudes)
    out_a = np.zeros_like(amplitudes)
    out_e = np.zeros_like(amplitudes)
    out_f[moving], out_a[moving], out_e[moving] = thrust, amplitude, error
    return [SteadyState(Medium.GRANULAR, float(b), float(K), float(f), float(a), float(e),
                        4 * (table.n + 1)) for b, f, a, e in zip(bs, out_f, out_a, out_e)]


def waveform_thrusts(K: float, b: float, waveforms: Sequence[Waveform], *,  # noqa: N803
                     ratio: float = RATIO, gamma0: float = GAMMA0, rtol: float = 1e-6,
                     max_nodes: int = 4096) -> list[float]:
    """
    Return the granular mean thrust at one ``b > 0`` and ``K_g`` for each drive waveform.

    One tabulated stroke serves them all (the orbit is the path's; a waveform only weights
    it by time), refined as in :func:`stroke_thrust` until every waveform's thrust agrees
    between two successive tables to ``rtol``.

    :raises SolverError: if ``rtol`` is not reached with ``max_nodes`` nodes per piece.
    """
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ConfigurationError(f'rtol must be finite and > 0, got {rtol!r}')
    if not (math.isfinite(b) and b > 0.0):
        raise ConfigurationError(f'b must be finite and > 0, got {b!r}')
    model = make_model(Medium.GRANULAR, 1.0, K, ratio=ratio, gamma0=gamma0)
    assert isinstance(model, GranularModel)
    floor = thrust_floor(model)
    bs = np.array([float(b)])

    def thrusts(table: _Stroke) -> np.ndarray:
        starts = table.starts(bs)  # the orbit is the path's: one for all the waveforms
        return np.array([table.thrust(bs, w, starts)[0][0] for w in waveforms])

    table = _Stroke(model, 32)
    previous = thrusts(table)
    while True:
        if 2 * table.n > max_nodes:
            raise SolverError(f'stroke table did not reach rtol={rtol:g} within {max_nodes} '
                              'nodes per piece')
        table = _Stroke(model, 2 * table.n, table)
        thrust = thrusts(table)
        if np.all(np.abs(thrust - previous) <= rtol * np.maximum(np.abs(thrust), floor)):
            return [float(f) for f in thrust]
        previous = thrust
