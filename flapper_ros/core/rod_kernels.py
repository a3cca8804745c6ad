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
The compiled arithmetic of the one-link flapper: forces, drive, predictor, Radau steps, wrench.

The only copy of these formulas (issue 21): :mod:`flapper_ros.core.dynamics`' models and
:mod:`flapper_ros.core.rod_integration` call them, and so do the compiled steppers
(:mod:`flapper_ros.core.stepper`, :mod:`flapper_ros.core.commanded`) and the orbit pass
(:mod:`flapper_ros.core.orbit_pass`), whose loop calls :func:`rod_step` and
:func:`step_wrench` as ``rod_integration`` does.
A model enters as its ``kernel_args`` (see :class:`~flapper_ros.core.dynamics.GranularModel`):
kind, waveform code and shape, ``b``, ``K``, ``sin^2 gamma0``, weight.  The 2-stage Radau IIA
tableau is here, once, for the chain's kernels as well.
"""

from __future__ import annotations

import math

from flapper_ros.core.granular import forces_kernel, torque_kernel
from flapper_ros.core.jit import kernel
from flapper_ros.core.quadrature import gauss_legendre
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


# Outcome of the step kernels besides balance_rate's: the step's own iteration failed.
STEP_FAILED = 3
# Gauss-Legendre rule on [0, 1] for the wrench's integral across phi = 0 (crossing_forces).
_CROSS = gauss_legendre(10)


@kernel
def admissible(K: float, max_torque: float, phi: float) -> float:  # noqa: N803
    """
    Return ``phi`` limited to the angles the granular medium can hold against the spring.

    The granular torque is bounded by ``J_max``; a spring torque beyond it turns the rod
    instantly (friction has no rate) until the two balance, which is this projection.
    """
    limit = max_torque / K * (1.0 - 1e-12)
    return max(-limit, min(limit, phi))


@kernel
def _stage_rates(K: float, mu2: float, weight: float, max_torque: float,  # noqa: N803
                 x1: float, w1: float, x2: float, w2: float
                 ) -> tuple[int, float, float, int, float]:
    """Solve both stages' balances from ``w1, w2``: ``(status, w1, w2, iterations, phi)``."""
    status, w1, n1 = balance_rate(K, mu2, weight, max_torque, x1, w1)
    if status != SOLVED:
        return status, w1, w2, n1, x1
    status, w2, n2 = balance_rate(K, mu2, weight, max_torque, x2, w2)
    return status, w1, w2, n1 + n2, x2


@kernel
def radau_on_angles(K: float, mu2: float, weight: float, max_torque: float,  # noqa: N803
                    x0: float, b1: float, b2: float, used: int
                    ) -> tuple[int, float, float, float, float, float, int, float]:
    """
    Take a granular Radau step by Newton's method on the stage angles (robust, slower).

    ``b1, b2``: ``h |u|`` at the two stages; each stage's rate is solved exactly by
    :func:`balance_rate`.  Return ``(status, w1, w2, x1, x2, g2, used, phi)``: ``used``
    counts on from the argument; ``phi`` is where a balance failed (status
    :data:`NO_BALANCE` or :data:`NOT_CONVERGED`), or :data:`STEP_FAILED`.
    """
    x1 = x2 = admissible(K, max_torque, x0)
    w1 = w2 = 0.0
    tol = 1e-13 * (1.0 + abs(x0))
    for _ in range(60):
        status, w1, w2, n, phi = _stage_rates(K, mu2, weight, max_torque, x1, w1, x2, w2)
        if status != SOLVED:
            return status, w1, w2, x1, x2, 0.0, used, phi
        used += 1 + n
        _, r_x, r_w = residual_at(GRANULAR, K, mu2, weight, 0.0, x1, w1, True)
        g1 = rate_slope(r_x, r_w)
        _, r_x, r_w = residual_at(GRANULAR, K, mu2, weight, 0.0, x2, w2, True)
        g2 = rate_slope(r_x, r_w)
        f1 = x1 - x0 - (A11 * b1 * w1 + A12 * b2 * w2)
        f2 = x2 - x0 - (A21 * b1 * w1 + A22 * b2 * w2)
        m11, m12 = 1.0 - A11 * b1 * g1, -A12 * b2 * g2
        m21, m22 = -A21 * b1 * g1, 1.0 - A22 * b2 * g2
        det = m11 * m22 - m12 * m21
        if not (det != 0.0 and math.isfinite(det)):
            break
        d1 = (f1 * m22 - f2 * m12) / det
        d2 = (f2 * m11 - f1 * m21) / det
        x1, x2 = admissible(K, max_torque, x1 - d1), admissible(K, max_torque, x2 - d2)
        if max(abs(d1), abs(d2)) <= tol:
            status, w1, w2, n, phi = _stage_rates(K, mu2, weight, max_torque, x1, w1, x2, w2)
            if status != SOLVED:
                return status, w1, w2, x1, x2, 0.0, used, phi
            return SOLVED, w1, w2, x1, x2, g2, used + n, 0.0
    return STEP_FAILED, w1, w2, x1, x2, 0.0, used, x0


@kernel
def rod_step(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
             mu2: float, weight: float, max_torque: float, t0: float, x0: float, h: float,
             w1: float, w2: float) -> tuple[int, float, float, float, float, float, int, float]:
    """
    One 2-stage Radau IIA step of ``h`` from ``(t0, x0)``, Newton's method from ``w1, w2``.

    On the stage rates first (:func:`_radau_newton`); where that fails (a rate far from its
    guess where ``J`` is flat), granular, on the stage angles (:func:`radau_on_angles`).
    Return :func:`radau_on_angles`' ``(status, w1, w2, x1, x2, g2, used, phi)``.
    """
    ok, w1, w2, x1, x2, g2, used = _radau_newton(kind, wave, shape, b, K, mu2, weight, t0, x0,
                                                 h, w1, w2)
    if ok:
        return SOLVED, w1, w2, x1, x2, g2, used, 0.0
    if kind != GRANULAR:
        return STEP_FAILED, w1, w2, x1, x2, g2, used, x0
    b1 = h * _rate(kind, wave, shape, b, t0 + C1 * h)
    b2 = h * _rate(kind, wave, shape, b, t0 + C2 * h)
    return radau_on_angles(K, mu2, weight, max_torque, x0, b1, b2, used)


@kernel
def collocation(x0: float, x1: float, x2: float, h: float, tau: float) -> float:
    """Evaluate a step's quadratic through ``(0, x0), (h/3, x1), (h, x2)`` at ``tau``."""
    s = tau / h
    return (x0 * (s - C1) * (s - 1.0) / C1 + x1 * s * (s - 1.0) / (C1 * (C1 - 1.0))
            + x2 * s * (s - C1) / (1.0 - C1))


@kernel
def crossing_forces(K: float, mu2: float, weight: float, max_torque: float,  # noqa: N803
                    h: float, x0: float, x1: float, x2: float, w: float, sigma: float
                    ) -> tuple[int, float, float, float, float]:
    """
    Integrate the granular wrench over a step in which ``phi`` passes through 0.

    There the tangential force behaves like ``phi log|phi|`` (the point of zero velocity
    sweeps a rod parallel to the motion), which would cut the method's quadrature to order
    2.  Instead: locate the crossing on the step's collocation polynomial (order 3
    accurate), and on each side substitute ``tau = tau* (1 - eta^2)``, which leaves a smooth
    enough integrand for a 10-point Gauss rule.  Return ``(status, int F_x, int F_y,
    int torque, phi)``, ``phi`` where a balance failed (see :func:`radau_on_angles`).
    """
    lo, hi = 0.0, h
    for _ in range(100):  # bisection: the quadratic changes sign once on the step
        mid = 0.5 * (lo + hi)
        if (collocation(x0, x1, x2, h, mid) > 0.0) == (x0 > 0.0):
            lo = mid
        else:
            hi = mid
    root = 0.5 * (lo + hi)
    f_x = f_y = torque = 0.0
    for side in range(2):
        start, length = (root, -root) if side == 0 else (root, h - root)
        for eta, rule_weight in _CROSS:
            tau = start + length * eta * eta
            # Where the rod swings across within one step the quadratic can overshoot.
            x = admissible(K, max_torque, collocation(x0, x1, x2, h, tau))
            status, w, _ = balance_rate(K, mu2, weight, max_torque, x, w)
            if status != SOLVED:
                return status, f_x, f_y, torque, x
            scale = rule_weight * 2.0 * abs(length) * eta
            a, b, c = forces_at(GRANULAR, K, mu2, weight, 1.0, 0.0, x, w, sigma)
            f_x += scale * a
            f_y += scale * b
            torque += scale * c
    return SOLVED, f_x, f_y, torque, 0.0


@kernel
def step_wrench(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                mu2: float, weight: float, drag_ratio: float, max_torque: float, t0: float,
                h: float, x0: float, x1: float, w1: float, x2: float, w2: float, sigma: float
                ) -> tuple[int, float, float, float, float]:
    """
    Integrate the wrench over a solved step: :func:`crossing_forces` or :func:`step_integrals`.

    Return :func:`crossing_forces`' ``(status, int F_x, int F_y, int torque, phi)``.
    """
    if kind == GRANULAR and x0 * x2 < 0.0:
        return crossing_forces(K, mu2, weight, max_torque, h, x0, x1, x2, w1, sigma)
    f_x, f_y, torque = step_integrals(kind, wave, shape, b, K, mu2, weight, drag_ratio, t0, h,
                                      x1, w1, x2, w2, sigma)
    return SOLVED, f_x, f_y, torque, 0.0
