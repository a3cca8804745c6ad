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
from typing import ClassVar, NamedTuple

from flapper_ros.core.errors import SolverError
from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.medium import DRAG_RATIO, Medium
from flapper_ros.core.rod_kernels import (_rate, _residual, admissible, balance_rate, drive,
                                          ForceArgs, GRANULAR, KernelArgs, NO_BALANCE,
                                          radau_on_angles, rate_slope, rod_step, SOLVED,
                                          stage_forces, STEP_FAILED, VISCOUS, viscous_rate)
from flapper_ros.core.waveform import SINE, Waveform

__all__ = ['GranularModel', 'Model', 'radau_step', 'RadauStep', 'SolverError', 'stroke_sign',
           'turn_stroke', 'ViscousModel']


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
        """Return ``phi`` limited to the angles the medium can hold (:func:`admissible`)."""
        return admissible(self.K, self.medium.max_torque, phi)

    def solve(self, t: float, phi: float, w: float = 0.0) -> tuple[float, int]:
        """
        Return the unique ``w`` with ``J(phi, w) = -K phi`` and the iterations used.

        Newton's method from ``w`` (:func:`balance_rate`).

        :raises SolverError: where the medium cannot hold the spring, or it does not converge.
        """
        medium = self.medium
        status, w, iterations = balance_rate(self.K, medium.mu2, medium.weight,
                                             medium.max_torque, phi, w)
        if status == SOLVED:
            return w, iterations
        raise self.balance_error(status, phi)

    def balance_error(self, status: int, phi: float) -> SolverError:
        """Return the error of :func:`balance_rate`'s failure ``status`` at ``phi``."""
        if status == NO_BALANCE:
            return SolverError(
                f'no torque balance: spring torque {abs(self.K * phi):.6g} exceeds what the '
                f'medium can hold, {self.medium.max_torque:.6g}')
        return SolverError(f'torque balance did not converge at phi={phi!r}')

    @cached_property
    def max_torque(self) -> float:
        """Return the medium's ``J_max``, as the step kernels take it."""
        return self.medium.max_torque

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

    max_torque: ClassVar[float] = 0.0  # the step kernels' argument, unused by this medium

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
    Advance ``x`` from ``t0`` by ``h`` with one 2-stage Radau IIA step (:func:`rod_step`).

    Newton's method on the stage rates first; where that fails (a rate far from its guess
    where ``J`` is flat, as when the spring nearly overcomes the medium), Newton's method on
    the stage angles, each rate then solved exactly as :meth:`GranularModel.solve` does.

    :param w1: guess for the rate variable at the first stage (``t0 + h/3``).
    :param w2: guess at the second stage (``t0 + h``).
    :raises SolverError: if neither iteration converges.
    """
    status, w1, w2, x1, x2, g2, used, phi = rod_step(*model.kernel_args, model.max_torque, t0,
                                                     x0, h, w1, w2)
    if status != SOLVED:
        raise step_error(model, status, phi, t0, h, x0)
    return RadauStep(w1, w2, x1, x2, g2, used)


def step_error(model: Model, status: int, phi: float, t0: float, h: float, x0: float
               ) -> SolverError:
    """Return the error of a step kernel's failure ``status`` (``phi``: where, if a balance)."""
    if status == STEP_FAILED or not isinstance(model, GranularModel):
        return SolverError(f'implicit step did not converge (t={t0!r}, h={h!r}, x={x0!r})')
    return model.balance_error(status, phi)


def _radau_on_angles(model: GranularModel, t0: float, x0: float, h: float, b1: float,
                     b2: float, used: int) -> RadauStep:
    """Take the Radau step by Newton's method on the stage angles (:func:`radau_on_angles`)."""
    medium = model.medium
    status, w1, w2, x1, x2, g2, used, phi = radau_on_angles(
        model.K, medium.mu2, medium.weight, medium.max_torque, x0, b1, b2, used)
    if status != SOLVED:
        raise step_error(model, status, phi, t0, h, x0)
    return RadauStep(w1, w2, x1, x2, g2, used)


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
