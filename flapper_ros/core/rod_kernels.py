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
The compiled arithmetic of the one-link flapper: its forces, drive, predictor and Newton steps.

The only copy of these formulas (issue 21): :mod:`flapper_ros.core.dynamics`' models and
:mod:`flapper_ros.core.rod_integration` call them, and so do the compiled steppers
(:mod:`flapper_ros.core.stepper`, :mod:`flapper_ros.core.commanded`) and the orbit pass.
A model enters as its ``kernel_args`` (see :class:`~flapper_ros.core.dynamics.GranularModel`):
kind, waveform code and shape, ``b``, ``K``, ``sin^2 gamma0``, weight.  The 2-stage Radau IIA
tableau is here, once, for the chain's kernels as well.
"""

from __future__ import annotations

import math

from flapper_ros.core.granular import forces_kernel, torque_kernel
from flapper_ros.core.jit import kernel
from flapper_ros.core.waveform import drive_velocity, SINE_CODE

# Radau IIA, 2 stages: nodes c, matrix A; the weights are A's last row (stiffly accurate).
C1, C2 = 1.0 / 3.0, 1.0
A11, A12, A21, A22 = 5.0 / 12.0, -1.0 / 12.0, 3.0 / 4.0, 1.0 / 4.0
NEWTON_MAX = 20


GRANULAR, VISCOUS = 0, 1
# A model as the compiled kernels take it (see GranularModel.kernel_args).
KernelArgs = tuple[int, int, float, float, float, float, float]
# And as stage_forces takes it: kernel_args and the drag ratio (see GranularModel.force_args).
ForceArgs = tuple[int, int, float, float, float, float, float, float]


@kernel
def drive(wave: int, shape: float, b: float, t: float) -> float:
    """Return the driven end's velocity ``u = b Y'(t)`` (``b cos t`` for the sine)."""
    return b * (math.cos(t) if wave == SINE_CODE else drive_velocity(wave, shape, t))


@kernel
def _rate(kind: int, wave: int, shape: float, b: float, t: float) -> float:
    return abs(drive(wave, shape, b, t)) if kind == GRANULAR else 1.0


@kernel
def rod_rate(kind: int, wave: int, shape: float, b: float, omega: float, sigma: float,
             t: float, w: float) -> float:
    """Return ``dtheta/dt`` [rad/s] of a state ``(t, w)`` of stroke ``sigma`` at ``omega``."""
    return omega * sigma * _rate(kind, wave, shape, b, t) * w


@kernel
def residual_at(kind: int, K: float, mu2: float, weight: float,  # noqa: N803
                u: float, x: float, w: float, derivatives: bool) -> tuple[float, float, float]:
    """
    Return the DAE's algebraic residual and its derivatives in ``x`` and ``w``.

    ``u``: the drive ``b Y'(t)`` (viscous; the granular balance has no ``t`` in it).
    """
    if kind == GRANULAR:
        value, d_phi, d_w = torque_kernel(x, w, mu2, weight, derivatives)
        return value + K * x, d_phi + K, d_w
    half_u = 0.5 * u
    return w / 3.0 + K * x + half_u * math.cos(x), K - half_u * math.sin(x), 1.0 / 3.0


@kernel
def _residual(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
              mu2: float, weight: float, t: float, x: float, w: float, derivatives: bool
              ) -> tuple[float, float, float]:
    """:func:`residual_at` at phase ``t`` of the waveform."""
    u = drive(wave, shape, b, t) if kind != GRANULAR else 0.0
    return residual_at(kind, K, mu2, weight, u, x, w, derivatives)


@kernel
def rate_slope(r_x: float, r_w: float) -> float:
    """
    Return ``dw/dx`` along the balance ``residual(t, x, w) = 0``, from its partial derivatives.

    ``-r_x / r_w`` by the implicit function theorem; 0 where ``r_w`` vanishes (no slope to
    follow: the callers only predict or linearise with it).
    """
    return -r_x / r_w if r_w != 0.0 else 0.0


@kernel
def viscous_rate(K: float, u: float, theta: float) -> float:  # noqa: N803
    """Return the viscous rod's ``w`` at ``theta`` under the drive ``u`` (eq. 3.1, solved)."""
    return -3.0 * (K * theta + 0.5 * u * math.cos(theta))


@kernel
def forces_at(kind: int, K: float, mu2: float, weight: float,  # noqa: N803
              drag_ratio: float, u: float, x: float, w: float, sigma: float
              ) -> tuple[float, float, float]:
    """
    Return the medium's force ``(F_x, F_y)`` on the rod and its torque about the hinge.

    Lab frame, dimensionless; ``u`` the drive ``b Y'(t)`` (viscous only).  Granular (force
    ``C_par L``, torque ``C_par L^2``): ``x = phi``, ``theta = sigma phi``, and the torque
    ``-sigma J`` balances the spring's, so at a solved state it is ``K theta``.  Viscous
    (force ``xi_perp L^2 omega``): from eq. 2.3 with ``u e_y + s w n`` the velocity.
    """
    c, s = math.cos(x), math.sin(x)
    if kind == GRANULAR:
        tangential, normal = forces_kernel(x, w, mu2, weight)
        return (-(tangential * c - normal * s), -sigma * (tangential * s + normal * c),
                sigma * K * x)
    tangential = u * s / drag_ratio  # int xi_par u.t ds / xi_perp
    normal = u * c + 0.5 * w  # int u.n ds
    return (-(tangential * c - normal * s), -(tangential * s + normal * c),
            -(0.5 * u * c + w / 3.0))


@kernel
def stage_forces(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                 mu2: float, weight: float, drag_ratio: float, t: float, x: float, w: float,
                 sigma: float) -> tuple[float, float, float]:
    """:func:`forces_at` at phase ``t`` of the waveform."""
    u = drive(wave, shape, b, t) if kind != GRANULAR else 0.0
    return forces_at(kind, K, mu2, weight, drag_ratio, u, x, w, sigma)


@kernel
def step_integrals_at(kind: int, K: float, mu2: float, weight: float,  # noqa: N803
                      drag_ratio: float, h: float, u1: float, x1: float, w1: float, u2: float,
                      x2: float, w2: float, sigma: float) -> tuple[float, float, float]:
    """
    Integrate the wrench over a Radau step of ``h`` by the method's own quadrature.

    Weights 3/4, 1/4 at its stages (order 3), ``(u, x, w)`` at each; in units of the phase.
    """
    a0, a1, a2 = forces_at(kind, K, mu2, weight, drag_ratio, u1, x1, w1, sigma)
    e0, e1, e2 = forces_at(kind, K, mu2, weight, drag_ratio, u2, x2, w2, sigma)
    return h * (A21 * a0 + A22 * e0), h * (A21 * a1 + A22 * e1), h * (A21 * a2 + A22 * e2)


@kernel
def step_integrals(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                   mu2: float, weight: float, drag_ratio: float, t0: float, h: float,
                   x1: float, w1: float, x2: float, w2: float, sigma: float
                   ) -> tuple[float, float, float]:
    """:func:`step_integrals_at` over the step of ``h`` from phase ``t0`` of the waveform."""
    granular = kind == GRANULAR
    u1 = 0.0 if granular else drive(wave, shape, b, t0 + C1 * h)
    u2 = 0.0 if granular else drive(wave, shape, b, t0 + h)
    return step_integrals_at(kind, K, mu2, weight, drag_ratio, h, u1, x1, w1, u2, x2, w2,
                             sigma)


@kernel
def _stage_guess(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                 t0: float, x0: float, w: float, s: float, hp: float, xa: float, xb: float,
                 xc: float, g: float) -> float:
    x = (3.0 * s * (s + 2.0 * hp / 3.0) * xa - 4.5 * s * (s + hp) * xb
         + 1.5 * (s + hp) * (s + 2.0 * hp / 3.0) * xc) / (hp * hp)
    if kind == GRANULAR:
        return w + g * (x - x0)
    return viscous_rate(K, drive(wave, shape, b, t0 + s), x)


@kernel
def predict(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
            t0: float, x0: float, w: float, h: float, hp: float, xa: float, xb: float,
            xc: float, g: float) -> tuple[float, float]:
    """
    Predict the stage rates of a step of ``h`` from ``(t0, x0, w)``, after a step of ``hp``.

    ``xa, xb, xc``: that step's start, stage-1 and end angles (its nodes lie at ``-hp``,
    ``-2hp/3`` and 0 before this one's start), ``g`` the slope ``dw/dx`` at its end.  Its
    collocation quadratic, extrapolated, gives the stage angles to O(h^3); the rates follow
    from the torque balance linearised at the start (granular: ``w`` is a function of the
    angle alone) or exactly (viscous: explicit).  A rate-only extrapolation would miss by
    ``h^2 w''``, large where the balance is stiff.
    """
    return (_stage_guess(kind, wave, shape, b, K, t0, x0, w, C1 * h, hp, xa, xb, xc, g),
            _stage_guess(kind, wave, shape, b, K, t0, x0, w, C2 * h, hp, xa, xb, xc, g))


@kernel
def radau_newton(kind: int, K: float, mu2: float, weight: float,  # noqa: N803
                 x0: float, h: float, u1: float, u2: float, w1: float, w2: float,
                 simplified: bool) -> tuple[bool, float, float, float, float, float, int]:
    """
    Newton's method for the Radau stage rates; ``(converged, w1, w2, x1, x2, g2, n)``.

    ``u1, u2``: the drive ``b Y'`` at the two stages (a waveform's, or commanded values).
    ``simplified``: evaluate the Jacobian at the first iterate only, as Hairer's RADAU5
    does (from predicted rates the later corrections are tiny, and skipping the derivatives
    halves the work of every further iteration), refreshing it after a damped step or from
    the third iteration on; otherwise at every iterate.
    """
    granular = kind == GRANULAR
    b1 = h * abs(u1) if granular else h
    b2 = h * abs(u2) if granular else h
    # Newton converges fast: after a correction of 1e-10 the error left is far below it.
    tol = 1e-10 * (1.0 + abs(x0))
    m11 = m12 = m21 = m22 = det = g2 = 0.0
    fresh = True
    for iteration in range(1, NEWTON_MAX + 1):
        x1 = x0 + A11 * b1 * w1 + A12 * b2 * w2
        x2 = x0 + A21 * b1 * w1 + A22 * b2 * w2
        r1, r1x, r1w = residual_at(kind, K, mu2, weight, u1, x1, w1, fresh)
        r2, r2x, r2w = residual_at(kind, K, mu2, weight, u2, x2, w2, fresh)
        if fresh:
            m11, m12 = r1x * A11 * b1 + r1w, r1x * A12 * b2
            m21, m22 = r2x * A21 * b1, r2x * A22 * b2 + r2w
            det = m11 * m22 - m12 * m21
            g2 = rate_slope(r2x, r2w)
        if not (det != 0.0 and math.isfinite(det)):
            break
        d1 = (r1 * m22 - r2 * m12) / det
        d2 = (r2 * m11 - r1 * m21) / det
        # Where J is flat in w (the rod turning about a point near an end) a Newton step
        # can overshoot by orders of magnitude: damp it, and refresh the Jacobian.
        limit = 4.0 * (1.0 + abs(w1) + abs(w2))
        scale = limit / max(abs(d1), abs(d2), limit)
        fresh = not simplified or scale < 1.0 or iteration >= 3
        w1 -= scale * d1
        w2 -= scale * d2
        dx = max(abs(b1 * d1), abs(b2 * d2))
        if not math.isfinite(dx):
            break
        if dx <= tol and max(abs(d1), abs(d2)) <= 1e-7 * (1.0 + abs(w1) + abs(w2)):
            return (True, w1, w2, x0 + A11 * b1 * w1 + A12 * b2 * w2,
                    x0 + A21 * b1 * w1 + A22 * b2 * w2, g2, iteration)
    return False, w1, w2, x0, x0, 0.0, NEWTON_MAX


@kernel
def _radau_newton(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                  mu2: float, weight: float, t0: float, x0: float, h: float, w1: float,
                  w2: float) -> tuple[bool, float, float, float, float, float, int]:
    """:func:`radau_newton`, simplified, for the step of ``h`` from phase ``t0``."""
    u1 = drive(wave, shape, b, t0 + C1 * h)
    u2 = drive(wave, shape, b, t0 + C2 * h)
    return radau_newton(kind, K, mu2, weight, x0, h, u1, u2, w1, w2, True)


# balance_rate's outcomes.
SOLVED, NO_BALANCE, NOT_CONVERGED = 0, 1, 2


@kernel
def balance_rate(K: float, mu2: float, weight: float, max_torque: float,  # noqa: N803
                 phi: float, w: float) -> tuple[int, float, int]:
    """
    Return ``(status, w, iterations)``: the unique ``w`` with ``J(phi, w) = -K phi``.

    :meth:`GranularModel.solve <flapper_ros.core.dynamics.GranularModel.solve>`, which the
    orbit pass calls too.  Newton's method from ``w``, keeping the bracket that every
    evaluation narrows (``J`` increases with ``w``): a step that leaves it bisects, or,
    while the bracket is still open on one side, doubles the distance towards that side.
    ``status``: :data:`SOLVED`, :data:`NO_BALANCE` (the spring's torque is beyond what the
    medium can hold) or :data:`NOT_CONVERGED`.
    """
    target = -K * phi
    if not abs(target) < max_torque:
        return NO_BALANCE, w, 0
    lo, hi = -math.inf, math.inf
    for iterations in range(1, 400):
        value, _, d_w = torque_kernel(phi, w, mu2, weight, True)
        f = value - target
        if f == 0.0:
            return SOLVED, w, iterations
        if f > 0.0:
            hi = w
        else:
            lo = w
        new = w - f / d_w if d_w > 0.0 else math.nan
        # Newton's error after a 1e-12 correction is ~1e-24: done. (Tested before the
        # bracket: at the root the step rounds to nothing and would look like leaving it.)
        if abs(new - w) <= 1e-12 * (1.0 + abs(w)):
            return SOLVED, new, iterations
        # J is flat where the rod turns about a point near its tip or the hinge: a Newton
        # step there can be astronomically long. Go at most a few units at a time.
        limit = 4.0 * (1.0 + abs(w))
        if not abs(new - w) <= limit:
            new = w - math.copysign(limit, f)
        if not lo < new < hi:
            if math.isinf(lo):
                new = hi - 2.0 * (1.0 + abs(hi))
            elif math.isinf(hi):
                new = lo + 2.0 * (1.0 + abs(lo))
            else:
                new = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * (1.0 + abs(w)):
            return SOLVED, new, iterations
        w = new
    return NOT_CONVERGED, w, 399
