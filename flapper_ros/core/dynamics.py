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
The flapper's equation of motion in dimensionless form, and one implicit step of it.

Both media are written as a semi-explicit index-1 DAE in the actuation phase ``t``:

    x' = rate(t) * w,        0 = residual(t, x, w),

- granular (paper eq. 2.7): ``x = phi = sigma theta`` within a stroke of sign ``sigma``,
  ``rate = |b cos t|`` and ``residual = J(phi, w) + K phi``; the granular force does not depend
  on speed, so ``t`` enters only through ``rate`` (the dynamics are rate-independent);
- viscous (paper eq. 3.1): ``x = theta``, ``rate = 1`` and
  ``residual = w / 3 + K theta + (b / 2) cos(theta) cos(t)``.

The granular problem is stiff: near the stationary angle ``dJ/dw`` is ``O(sin^2 theta)``, so for
``K_g >> 1`` the relaxation rate grows like ``K_g^3``.  Explicit Runge-Kutta would need tens of
thousands of steps per period there; the 2-stage Radau IIA method used here is L-stable and
stiffly accurate, of order 3 in ``x`` and ``w`` (Hairer & Wanner, *Solving ODEs II*, VI.1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math
from typing import ClassVar, Iterable, NamedTuple

from flapper_ros.core.errors import SolverError
from flapper_ros.core.granular import forces_kernel, GranularMedium, torque_kernel
from flapper_ros.core.jit import kernel
from flapper_ros.core.medium import DRAG_RATIO, Medium
from flapper_ros.core.quadrature import gauss_legendre
from flapper_ros.core.waveform import drive_velocity, SINE, SINE_CODE, Waveform

__all__ = ['GranularModel', 'integrate', 'Model', 'Pass', 'radau_step', 'RadauStep',
           'rate_slope', 'SolverError', 'stroke_sign', 'turn_stroke', 'ViscousModel']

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


@dataclass(frozen=True)
class GranularModel:
    """Dimensionless granular flapper: amplitude ``b``, stiffness ``K`` (``K_g``)."""

    medium: GranularMedium
    b: float
    K: float  # noqa: N815 (the paper's name)
    waveform: Waveform = SINE

    kind: ClassVar[Medium] = Medium.GRANULAR
    strokes: ClassVar[bool] = Medium.GRANULAR.strokes

    @cached_property
    def kernel_args(self) -> KernelArgs:
        """
        Return the model as the compiled kernels take it.

        Kind, waveform code and shape, b, K, sin^2 g0, weight.
        """
        return (GRANULAR, *self.waveform.kernel_args, self.b, self.K, self.medium.mu2,
                self.medium.weight)

    def rate(self, t: float) -> float:
        _, wave, shape, b, *_ = self.kernel_args
        return _rate(GRANULAR, wave, shape, b, t)

    def residual(self, t: float, phi: float, w: float, derivatives: bool = True
                 ) -> tuple[float, float, float]:
        """Return the torque balance ``J + K phi`` and its derivatives in ``phi`` and ``w``."""
        return _residual(*self.kernel_args, t, phi, w, derivatives)

    def slope(self, t: float, phi: float, w: float) -> float:
        """Return ``dw/dphi`` along the torque balance at a solved ``(phi, w)``."""
        _, r_phi, r_w = self.residual(t, phi, w)
        return rate_slope(r_phi, r_w)

    def admissible(self, phi: float) -> float:
        """
        Return ``phi`` limited to the angles the medium can hold against the spring.

        The granular torque is bounded by ``J_max``; a spring torque beyond it turns the rod
        instantly (friction has no rate) until the two balance, which is this projection.
        """
        limit = self.medium.max_torque / self.K * (1.0 - 1e-12)
        return max(-limit, min(limit, phi))

    def solve(self, t: float, phi: float, w: float = 0.0) -> tuple[float, int]:
        """
        Return the unique ``w`` with ``J(phi, w) = -K phi`` and the iterations used.

        Newton's method from ``w``, keeping the bracket that every evaluation narrows (``J``
        increases with ``w``): a step that leaves it bisects, or, while the bracket is still
        open on one side, doubles the distance towards that side.
        """
        target = -self.K * phi
        if not abs(target) < self.medium.max_torque:
            raise SolverError(
                f'no torque balance: spring torque {abs(target):.6g} exceeds what the medium '
                f'can hold, {self.medium.max_torque:.6g}')
        torque = self.medium.torque
        lo, hi = -math.inf, math.inf
        for iterations in range(1, 400):
            j = torque(phi, w)
            f = j.value - target
            if f == 0.0:
                return w, iterations
            if f > 0.0:
                hi = w
            else:
                lo = w
            new = w - f / j.d_w if j.d_w > 0.0 else math.nan
            # Newton's error after a 1e-12 correction is ~1e-24: done. (Tested before the
            # bracket: at the root the step rounds to nothing and would look like leaving it.)
            if abs(new - w) <= 1e-12 * (1.0 + abs(w)):
                return new, iterations
            # J is flat where the rod turns about a point near its tip or the hinge: a
            # Newton step there can be astronomically long. Go at most a few units at a time.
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
                return new, iterations
            w = new
        raise SolverError(f'torque balance did not converge at phi={phi!r}')

    @cached_property
    def force_args(self) -> ForceArgs:
        """Return the model as :func:`stage_forces` takes it: ``kernel_args``, drag ratio."""
        return (*self.kernel_args, 1.0)

    def forces(self, t: float, phi: float, w: float, sigma: float) -> tuple[float, float, float]:
        """Return the medium's wrench on the rod (:func:`forces_at`); ``theta = sigma phi``."""
        return stage_forces(*self.force_args, t, phi, w, sigma)


@dataclass(frozen=True)
class ViscousModel:
    """Dimensionless viscous flapper: amplitude ``b``, stiffness ``K`` (``K_v``), ratio gamma."""

    b: float
    K: float  # noqa: N815
    drag_ratio: float = DRAG_RATIO
    waveform: Waveform = SINE

    kind: ClassVar[Medium] = Medium.VISCOUS
    strokes: ClassVar[bool] = Medium.VISCOUS.strokes

    @cached_property
    def kernel_args(self) -> KernelArgs:
        return (VISCOUS, *self.waveform.kernel_args, self.b, self.K, 0.0, 0.0)

    def rate(self, t: float) -> float:
        return 1.0

    @cached_property
    def force_args(self) -> ForceArgs:
        return (*self.kernel_args, self.drag_ratio)

    def drive(self, t: float) -> float:
        """Return the driven end's velocity ``b Y'(t)`` (``b cos t`` for the sine)."""
        _, wave, shape, b, *_ = self.kernel_args
        return drive(wave, shape, b, t)

    def residual(self, t: float, theta: float, w: float, derivatives: bool = True
                 ) -> tuple[float, float, float]:
        return _residual(*self.kernel_args, t, theta, w, derivatives)

    def admissible(self, theta: float) -> float:
        return theta

    def solve(self, t: float, theta: float, w: float = 0.0) -> tuple[float, int]:
        return viscous_rate(self.K, self.drive(t), theta), 0

    def forces(self, t: float, theta: float, w: float, sigma: float) -> tuple[float, float, float]:
        """Return the fluid's wrench on the rod (:func:`forces_at`)."""
        return stage_forces(*self.force_args, t, theta, w, sigma)


Model = GranularModel | ViscousModel


class RadauStep(NamedTuple):
    """One Radau IIA step: stage rates and angles (stage 2 is the step's end)."""

    w1: float
    w2: float
    x1: float
    x2: float
    g2: float  # dw/dx along the balance at the step's end
    iterations: int  # Newton iterations used


def radau_step(model: Model, t0: float, x0: float, h: float, w1: float, w2: float
               ) -> RadauStep:
    """
    Advance ``x`` from ``t0`` by ``h`` with one 2-stage Radau IIA step.

    Newton's method on the stage rates ``w1, w2`` first (compiled, :func:`_radau_newton`);
    where that fails (a rate far from its guess where ``J`` is flat, as when the spring nearly
    overcomes the medium), Newton's method on the stage angles, each rate then solved exactly
    by :meth:`GranularModel.solve`.

    :param w1: guess for the rate variable at the first stage (``t0 + h/3``).
    :param w2: guess at the second stage (``t0 + h``).
    :raises SolverError: if neither iteration converges.
    """
    ok, w1, w2, x1, x2, g2, used = _radau_newton(*model.kernel_args, t0, x0, h, w1, w2)
    if ok:
        return RadauStep(w1, w2, x1, x2, g2, used)
    if not isinstance(model, GranularModel):
        raise SolverError(f'implicit step did not converge (t={t0!r}, h={h!r}, x={x0!r})')
    b1, b2 = h * model.rate(t0 + C1 * h), h * model.rate(t0 + C2 * h)
    return _radau_on_angles(model, t0, x0, h, b1, b2, used)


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


def _radau_on_angles(model: GranularModel, t0: float, x0: float, h: float, b1: float,
                     b2: float, used: int) -> RadauStep:
    """Take the Radau step by Newton's method on the stage angles (robust, slower)."""
    x1 = x2 = model.admissible(x0)
    w1 = w2 = 0.0
    tol = 1e-13 * (1.0 + abs(x0))
    for _ in range(60):
        w1, n1 = model.solve(t0, x1, w1)
        w2, n2 = model.solve(t0, x2, w2)
        used += 1 + n1 + n2
        g1, g2 = model.slope(t0, x1, w1), model.slope(t0, x2, w2)
        f1 = x1 - x0 - (A11 * b1 * w1 + A12 * b2 * w2)
        f2 = x2 - x0 - (A21 * b1 * w1 + A22 * b2 * w2)
        m11, m12 = 1.0 - A11 * b1 * g1, -A12 * b2 * g2
        m21, m22 = -A21 * b1 * g1, 1.0 - A22 * b2 * g2
        det = m11 * m22 - m12 * m21
        if not (det != 0.0 and math.isfinite(det)):
            break
        d1 = (f1 * m22 - f2 * m12) / det
        d2 = (f2 * m11 - f1 * m21) / det
        x1, x2 = model.admissible(x1 - d1), model.admissible(x2 - d2)
        if max(abs(d1), abs(d2)) <= tol:
            w1, n1 = model.solve(t0, x1, w1)
            w2, n2 = model.solve(t0, x2, w2)
            return RadauStep(w1, w2, x1, x2, g2, used + n1 + n2)
    raise SolverError(f'implicit step did not converge (t={t0!r}, h={h!r}, x={x0!r})')


def stroke_sign(t: float) -> float:
    """Return the sign of ``cos t``, the driven end's velocity; at a turning point, the next's."""
    return 1.0 if math.cos(t) > 0.0 or (math.cos(t) == 0.0 and math.sin(t) < 0.0) else -1.0


def turn_stroke(model: Model, t: float, x: float, sigma: float
                ) -> tuple[float, float, float, int]:
    """
    Cross a turning point of the driven end at phase ``t``: the next stroke's state.

    The stroke sign flips, and with it ``phi = sigma theta``; the rate jumps (the granular
    force reverses), so it is solved afresh from 0 rather than carried over.  Rounding can
    leave ``K |phi|`` a hair above ``J_max`` where ``J`` saturates (very stiff springs), and
    the balance holds only within it: hence the projection onto the admissible angles.

    :return: ``(sigma, x, w, iterations)`` of the new stroke.
    """
    x = model.admissible(-x)
    w, used = model.solve(t, x, 0.0)
    return -sigma, x, w, used


# Halvings of a step whose Newton iteration fails before giving up.
MAX_HALVINGS = 10
# Gauss-Legendre rule on [0, 1] for the force integral across phi = 0 (see _crossing_forces).
_CROSS = gauss_legendre(10)

# The wrench integrated over time: (int F_x dt, int F_y dt, int torque dt).
Integrals = tuple[float, float, float]


# The (t, x) after each step of a pass, and the stage rates of a pass by step number.
RodTrace = list[tuple[float, float]]
Warm = dict[int, tuple[float, float]]

# What a step leaves for predicting the next: its size, start, stage-1 and end angles,
# dw/dx at its end, and its stage-1 rate.
History = tuple[float, float, float, float, float, float]


def _predict(model: Model, t0: float, x0: float, w: float, h: float,
             history: History | None) -> tuple[float, float]:
    """Predict the stage rates of a step of ``h`` from ``(t0, x0, w)``: :func:`predict`."""
    if history is None:
        return w, w
    hp, xa, xb, xc, g, _ = history
    return predict(*model.kernel_args[:5], t0, x0, w, h, hp, xa, xb, xc, g)


class Pass(NamedTuple):
    """Where a pass of steps ended, what it cost, and what it integrated on the way."""

    x: float
    w: float
    iterations: int  # Newton iterations
    integrals: Integrals  # zeros when forces were not asked for
    history: History | None  # for predicting the next step


def _step(model: Model, t0: float, x0: float, w: float, history: History | None, h: float,
          sigma: float, forces: bool, depth: int = 0, warm: tuple[float, float] | None = None
          ) -> Pass:
    """
    One Radau step, halved on failure; with ``forces``, the integrals of the wrench.

    ``warm``: stage rates to start Newton's method from instead of the prediction.
    """
    try:
        guess1, guess2 = warm or _predict(model, t0, x0, w, h, history)
        w1, w2, x1, x2, g2, used = radau_step(model, t0, x0, h, guess1, guess2)
    except SolverError:
        if depth >= MAX_HALVINGS:
            raise
        first = _step(model, t0, x0, w, None, h / 2, sigma, forces, depth + 1)
        second = _step(model, t0 + h / 2, first.x, first.w, first.history, h / 2, sigma,
                       forces, depth + 1)
        fa, fb = first.integrals, second.integrals
        return second._replace(iterations=first.iterations + second.iterations,
                               integrals=(fa[0] + fb[0], fa[1] + fb[1], fa[2] + fb[2]))
    history = (h, x0, x1, x2, g2, w1)
    if not forces:
        return Pass(x2, w2, used, (0.0, 0.0, 0.0), history)
    if model.strokes and x0 * x2 < 0.0:
        return Pass(x2, w2, used, _crossing_forces(model, t0, h, (x0, x1, x2), w1, sigma),
                    history)
    return Pass(x2, w2, used, step_integrals(*model.force_args, t0, h, x1, w1, x2, w2, sigma),
                history)


def _crossing_forces(model: Model, t0: float, h: float, xs: tuple[float, float, float],
                     w: float, sigma: float) -> Integrals:
    """
    Integrate the wrench over a step in which ``phi`` passes through 0.

    There the tangential granular force behaves like ``phi log|phi|`` (the point of zero
    velocity sweeps a rod parallel to the motion), which would cut the method's quadrature
    to order 2.  Instead: locate the crossing on the step's collocation polynomial (order 3
    accurate), and on each side substitute ``tau = tau* (1 - eta^2)``, which leaves a smooth
    enough integrand for a 10-point Gauss rule.
    """
    x0, x1, x2 = xs

    def u(tau: float) -> float:  # quadratic through (0, x0), (h/3, x1), (h, x2)
        s = tau / h
        return (x0 * (s - C1) * (s - 1.0) / C1 + x1 * s * (s - 1.0) / (C1 * (C1 - 1.0))
                + x2 * s * (s - C1) / (1.0 - C1))

    lo, hi = 0.0, h
    for _ in range(100):  # bisection: u changes sign once on the step
        mid = 0.5 * (lo + hi)
        if (u(mid) > 0.0) == (x0 > 0.0):
            lo = mid
        else:
            hi = mid
    root = 0.5 * (lo + hi)
    total = [0.0, 0.0, 0.0]
    for start, length in ((root, -root), (root, h - root)):
        for eta, weight in _CROSS:
            tau = start + length * eta * eta
            t = t0 + tau
            # Where the rod swings across within one step the quadratic can overshoot.
            x = model.admissible(u(tau))
            w, _ = model.solve(t, x, w)
            scale = weight * 2.0 * abs(length) * eta
            for k, f in enumerate(model.forces(t, x, w, sigma)):
                total[k] += scale * f
    return total[0], total[1], total[2]


def integrate(model: Model, t: float, x: float, w: float, steps: Iterable[float], sigma: float,
              forces: bool = True, trace: RodTrace | None = None, history: History | None = None,
              warm: Warm | None = None) -> Pass:
    """
    Take Radau steps of the given sizes from ``(t, x, w)`` within one stroke.

    :param trace: if given, ``(t, x)`` after each step is appended to it.
    :param history: what the step before left (see ``History``), to predict the first one.
    :param warm: stage rates by step number, from a pass over the same steps from a nearby
        start; used as Newton's starting point and updated (repeated passes converge in
        one or two iterations instead of three or four).
    :return: the end state, the Newton iterations, the wrench's integrals by the method's
        own quadrature (weights 3/4, 1/4 at its stages, order 3) and the history for the
        next call.
    """
    fx = fy = tq = 0.0
    iterations = 0
    for k, h in enumerate(steps):
        x, w, used, (a, b, c), history = _step(model, t, x, w, history, h, sigma, forces,
                                               warm=None if warm is None else warm.get(k))
        if warm is not None and history is not None:
            warm[k] = (history[5], w)
        t += h
        fx, fy, tq = fx + a, fy + b, tq + c
        iterations += used
        if trace is not None:
            trace.append((t, x))
    return Pass(x, w, iterations, (fx, fy, tq), history)
