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
Granular resistive force theory on a rigid rod: the s-integrals in closed form.

Dimensionless variables of the paper (length ``L``, time ``1/omega``, force ``C_par L``).
Within one stroke of the driven end (sign ``sigma`` of its velocity ``beta = b cos t``), work
with the reflected angle ``phi = sigma theta`` and the speed-free rotation rate
``w = dtheta/dt / beta``.  The velocity of the rod at arclength ``s`` is then ``beta`` times
``(sin phi, cos phi + s w)`` in the rod's (tangent, normal) basis, so the direction of motion,
and with it the whole granular force, does not depend on how fast the end moves: the torque
balance (paper eq. 2.7) becomes ``J(phi, w) + K phi = 0`` with no ``t`` in it.

With ``c = cos phi + s w``, ``q = |sin phi|`` and ``mu = sin gamma0``, the normal component of
``f_g`` (eqs. 2.5-2.6) is, exactly,

    g(s) = c / sqrt(c^2 + q^2) + (C_S / C_F) cos(gamma0) c / sqrt(c^2 + mu^2 q^2),

so every integral over the rod is one of ``int s^k c^j (c^2 + m^2)^(-n/2) ds``, all elementary
(square roots and ``asinh``).  For small ``|w|`` those closed forms cancel catastrophically;
there the integrands are analytic far beyond ``[0, 1]`` and a 3-point Gauss-Legendre rule is
exact to rounding.

``J`` increases strictly with ``w`` (``dg/dc > 0``), from ``-J_max`` to ``J_max`` with
``J_max = (1 + (C_S/C_F) cos gamma0) / 2``: the root of the torque balance is unique and
exists iff ``|K phi| < J_max``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import NamedTuple

from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.jit import kernel
from flapper_ros.core.medium import GAMMA0, RATIO
from flapper_ros.core.quadrature import gauss_legendre

# Gauss-Legendre rule on [0, 1], 3 points: enough below _SMALL_W (see _moments).
_GL = gauss_legendre(3)
# Below |w| < _SMALL_W * sqrt(p^2 + m^2) the closed forms lose digits (their terms are O(w)
# and their sum O(w^2)).  There the integrands' poles, at c = +-i m, lie at least 49 rod
# lengths from [0, 1] in s, so a 3-point Gauss rule is exact to about 1e-14; above it the
# closed forms' rounding error, about 1e-16 / |w|, is below 1e-13 since sqrt(p^2 + m^2) is at
# least sin(gamma0).
_SMALL_W2 = 0.02 ** 2
# Stands in for m = 0 (phi = 0): every expression has a finite limit as m -> 0, and m^2
# stays a normal float.
_TINY_M2 = 1e-300


class Torque(NamedTuple):
    """Torque integral ``J`` and its partial derivatives."""

    value: float
    d_phi: float
    d_w: float


class Forces(NamedTuple):
    """Integrated tangential and normal force factors, ``int u.t ds`` and ``int g ds``."""

    tangential: float
    normal: float


@kernel
def _moments(p: float, m2: float, w: float, derivatives: bool
             ) -> tuple[float, float, float, float]:
    """
    Return four s-integrals of one term, with ``c = p + s w`` and ``R = sqrt(c^2 + m^2)``.

    ``(int s c/R, int s^2 m^2/R^3, int s m^2/R^3, int s c/R^3)`` over ``s`` in [0, 1]: the
    torque, its ``w``-derivative, and the two pieces of its ``phi``-derivative (zeros
    without ``derivatives``).
    """
    if w * w < _SMALL_W2 * (p * p + m2):
        a0 = a1 = a2 = a3 = 0.0
        for s, weight in _GL:
            c = p + s * w
            r2 = c * c + m2
            r = math.sqrt(r2)
            ws = weight * s
            a0 += ws * c / r
            if derivatives:
                r3 = ws / (r2 * r)
                a1 += s * m2 * r3
                a2 += m2 * r3
                a3 += c * r3
        return a0, a1, a2, a3
    c0, c1 = p, p + w
    r0, r1 = math.sqrt(c0 * c0 + m2), math.sqrt(c1 * c1 + m2)
    dr = w * (c0 + c1) / (r0 + r1)  # R1 - R0 without cancellation
    if c0 * c1 > 0.0:  # asinh(c1/m) - asinh(c0/m) without cancellation
        das = math.asinh(w * (c0 + c1) / (c1 * r0 + c0 * r1))
    else:
        m = math.sqrt(m2)
        das = math.asinh(c1 / m) - math.asinh(c0 / m)
    w2 = w * w
    # int_c0^c1 (c - p) c / R dc = [c R / 2 - m^2 asinh(c/m) / 2 - p R]
    a0 = (w * r1 - c0 * dr - m2 * das) / (2.0 * w2)
    if not derivatives:
        return a0, 0.0, 0.0, 0.0
    dh = c1 / r1 - c0 / r0
    # int (c - p)^2 m^2 / R^3 dc = [m^2 asinh - m^2 c/R + 2 p m^2/R + p^2 c/R]
    a1 = (m2 * das - m2 * dh - 2.0 * p * m2 * dr / (r0 * r1) + p * p * dh) / (w2 * w)
    # int (c - p) m^2 / R^3 dc = -[(m^2 + p c) / R]
    a2 = -((m2 + p * c1) / r1 - (m2 + p * c0) / r0) / w2
    # int (c - p) c / R^3 dc = [asinh(c/m) - (c - p) / R]
    a3 = (das - w / r1) / w2
    return a0, a1, a2, a3


@kernel
def _angle_terms(phi: float, mu2: float) -> tuple[float, float, float, float]:
    """Return ``cos phi``, ``sin phi`` and the two terms' ``m^2``, kept off exact 0."""
    p, sin_phi = math.cos(phi), math.sin(phi)
    q2 = max(sin_phi * sin_phi, _TINY_M2)
    return p, sin_phi, q2, max(mu2 * q2, _TINY_M2)


@kernel
def torque_kernel(phi: float, w: float, mu2: float, weight: float, derivatives: bool
                  ) -> tuple[float, float, float]:
    """``(J, dJ/dphi, dJ/dw)`` for ``mu2 = sin^2 gamma0``, ``weight = (C_S/C_F) cos gamma0``."""
    p, sin_phi, q2, m2 = _angle_terms(phi, mu2)
    b0, b1, b2, b3 = _moments(p, q2, w, derivatives)
    c0, c1, c2, c3 = _moments(p, m2, w, derivatives)
    # d/dphi through p = cos phi and m^2 = scale^2 sin^2 phi.
    d_phi = -sin_phi * (b2 + p * b3 + weight * (c2 + mu2 * p * c3))
    return b0 + weight * c0, d_phi, b1 + weight * c1


@kernel
def forces_kernel(phi: float, w: float, mu2: float, weight: float) -> tuple[float, float]:
    """``(int u_hat.t ds, sigma int g ds)``: closed forms with no cancellation."""
    p, sin_phi, q2, m2 = _angle_terms(phi, mu2)
    c0, c1 = p, p + w
    r0, r1 = math.sqrt(c0 * c0 + q2), math.sqrt(c1 * c1 + q2)
    s0, s1 = math.sqrt(c0 * c0 + m2), math.sqrt(c1 * c1 + m2)
    # int c/R ds = (R1 - R0)/w = (c0 + c1)/(R0 + R1)
    normal = (c0 + c1) / (r0 + r1) + weight * (c0 + c1) / (s0 + s1)
    # int ds / R: asinh differences, rewritten without cancellation when c0, c1 agree in sign.
    if c0 * c1 > 0.0:
        x_over_w = (c0 + c1) / (c1 * r0 + c0 * r1)
        x = w * x_over_w
        inv_r = x_over_w * (math.asinh(x) / x if x != 0.0 else 1.0)
    elif w != 0.0:
        q = math.sqrt(q2)
        inv_r = (math.asinh(c1 / q) - math.asinh(c0 / q)) / w
    else:
        inv_r = 1.0 / r0
    return sin_phi * inv_r, normal


@dataclass(frozen=True)
class GranularMedium:
    """
    A granular medium in the dimensionless form of the paper.

    :param ratio: ``C_S / C_F`` (default: loosely packed, Maladen et al. 2009).
    :param gamma0: ``gamma0`` [rad], in (0, pi/2).
    """

    ratio: float = RATIO
    gamma0: float = GAMMA0
    # Derived in __post_init__, once: the kernels take them millions of times. mu2 =
    # sin^2 gamma0; weight = (C_S/C_F) cos gamma0, that of the orientation-dependent term.
    mu2: float = field(init=False, repr=False, compare=False)
    weight: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ratio) and self.ratio >= 0.0):
            raise ConfigurationError(f'ratio C_S/C_F must be finite and >= 0, got {self.ratio!r}')
        if not (math.isfinite(self.gamma0) and 0.0 < self.gamma0 < math.pi / 2):
            raise ConfigurationError(f'gamma0 must be in (0, pi/2) rad, got {self.gamma0!r}')
        object.__setattr__(self, 'mu2', math.sin(self.gamma0) ** 2)
        object.__setattr__(self, 'weight', self.ratio * math.cos(self.gamma0))

    @property
    def max_torque(self) -> float:
        """``J_max``: the largest torque the medium can exert on the rod about the hinge."""
        return 0.5 * (1.0 + self.weight)

    def torque(self, phi: float, w: float, derivatives: bool = True) -> Torque:
        """
        Return ``J(phi, w) = int_0^1 s g(s) ds`` and its partial derivatives.

        The medium's torque about the hinge is ``-sigma J``.  Without ``derivatives`` (about
        half the work) those come back as 0.
        """
        return Torque(*torque_kernel(phi, w, self.mu2, self.weight, derivatives))

    def forces(self, phi: float, w: float) -> Forces:
        """Return ``(int u_hat.t ds, sigma int g ds)`` over the rod, in the stroke frame."""
        return Forces(*forces_kernel(phi, w, self.mu2, self.weight))

    def steady_torque(self, phi: float) -> float:
        """``J(phi, 0)``: the torque when the rod translates without turning (sec. IV B)."""
        c = math.cos(phi)
        m2 = self.mu2 * math.sin(phi) ** 2
        return 0.5 * (c + self.weight * c / math.sqrt(c * c + m2))
