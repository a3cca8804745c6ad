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
Linear elastohydrodynamics of a filament driven at one end: the viscous chain's limit.

Wiggins & Goldstein, PRL 80, 3879 (1998); used by tests and figures only.

Small deflections ``y(x, t)`` of a filament of length ``L``, bending stiffness ``A``, in viscous
RFT: ``xi_perp y_t = -A y_xxxx``.  Dimensionless (length ``L``, time ``1/omega``): ``y_t =
-K y_xxxx`` with ``K = A / (xi_perp omega L^4) = Sp^-4``.  Boundary conditions:

- driven end ``x = 0``: ``y = b sin t``, and a torsional spring ``kappa_h`` against the
  slope, ``A y_xx = kappa_h y_x`` (from the variation of ``(1/2) int A y_xx^2 + (1/2)
  kappa_h y_x^2``), i.e. ``y_xx = H y_x`` with ``H = kappa_h L / A = K_h / K``; ``H = 0`` is
  the hinged end, ``H -> inf`` the clamped one (``y_x = 0``);
- free end ``x = 1``: no moment and no shear, ``y_xx = y_xxx = 0``.

With ``y = Re(Y(x) e^(i t))``, ``Y'''' = -(i/K) Y``: ``Y`` is a sum of four exponentials
``exp(lambda_m x)``, ``lambda_m = Sp exp(i pi (m/2 - 1/8))``, whose amplitudes solve a 4 x 4
linear system; the exponentials that grow along ``x`` are written from the far end,
``exp(lambda (x - 1))``, so the system stays well conditioned at any ``Sp``.

Mean propulsive force.  To second order the axial RFT force density is ``f_x = -xi_par u_x
+ (xi_perp - xi_par) y_t y_x``, and ``u_x`` is a time derivative (the inextensible filament's
axial motion), so ``F = -<int f_x dx> = -(1 - 1/gamma) int <y_t y_x> dx``.  With the equation
of motion and the free end's conditions that integral is a boundary term at the driven end,

    F = -(1 - 1/gamma) (K / 2) [Re(Y'''(0) conj(Y'(0))) - |Y''(0)|^2 / 2],

the closed form used here (:func:`linear_thrust`); :func:`linear_thrust_by_quadrature` integrates
``<y_t y_x>`` along the filament instead, as a check.  Scale: ``xi_perp L^2 omega``, the viscous
one-link core's; ``F`` is of order ``b^2``.
"""

from __future__ import annotations

import cmath
import math

from flapper_ros.core.errors import ConfigurationError
import numpy as np
from scipy.integrate import quad

CLAMPED = math.inf
HINGED = 0.0


def roots(K: float) -> np.ndarray:  # noqa: N803
    """Return the four ``lambda`` with ``lambda^4 = -i / K``."""
    sp = K ** -0.25
    return np.array([sp * cmath.exp(1j * math.pi * (m / 2.0 - 0.125)) for m in range(4)])


def _basis(K: float, x: float, order: int) -> np.ndarray:  # noqa: N803
    """``d^order/dx^order`` of the four basis functions at ``x``."""
    lam = roots(K)
    shift = np.where(lam.real > 0.0, 1.0, 0.0)  # growing ones written from the far end
    return lam ** order * np.exp(lam * (x - shift))


def amplitudes(b: float, K: float, H: float = CLAMPED) -> np.ndarray:  # noqa: N803
    """Solve the boundary conditions for the four amplitudes of ``Y``."""
    if not (math.isfinite(K) and K > 0.0):
        raise ConfigurationError(f'K must be finite and > 0, got {K!r}')
    if not H >= 0.0:
        raise ConfigurationError(f'H must be >= 0 (inf: clamped), got {H!r}')
    rows = [_basis(K, 0.0, 0)]
    if math.isinf(H):
        rows.append(_basis(K, 0.0, 1))
    else:
        # y_xx = H y_x, scaled so that large H tends to the clamped row smoothly.
        rows.append((_basis(K, 0.0, 2) - H * _basis(K, 0.0, 1)) / (1.0 + H))
    rows += [_basis(K, 1.0, 2), _basis(K, 1.0, 3)]
    rhs = np.array([-1j * b, 0.0, 0.0, 0.0])
    return np.linalg.solve(np.array(rows), rhs)


def shape(x: np.ndarray, b: float, K: float, H: float = CLAMPED,  # noqa: N803
          order: int = 0) -> np.ndarray:
    """Complex amplitude ``d^order Y / dx^order`` at the points ``x``."""
    c = amplitudes(b, K, H)
    return np.array([_basis(K, float(xi), order) @ c for xi in np.atleast_1d(x)])


def linear_thrust(b: float, K: float, H: float = CLAMPED,  # noqa: N803
                  drag_ratio: float = 2.0) -> float:
    """Return the filament's mean propulsive force, in closed form (module docstring)."""
    c = amplitudes(b, K, H)
    y1, y2, y3 = (_basis(K, 0.0, k) @ c for k in (1, 2, 3))
    bracket = (y3 * y1.conjugate()).real - 0.5 * abs(y2) ** 2
    return float(-(1.0 - 1.0 / drag_ratio) * 0.5 * K * bracket)


def linear_thrust_by_quadrature(b: float, K: float, H: float = CLAMPED,  # noqa: N803
                                drag_ratio: float = 2.0) -> float:
    """``-(1 - 1/gamma) int_0^1 <y_t y_x> dx`` by adaptive quadrature: a check."""
    c = amplitudes(b, K, H)

    def density(x: float) -> float:
        y, y1 = _basis(K, x, 0) @ c, _basis(K, x, 1) @ c
        return float(0.5 * (1j * y * y1.conjugate()).real)  # <Re(iY e^it) Re(Y' e^it)>

    integral = float(quad(density, 0.0, 1.0, epsabs=1e-14, limit=200)[0])
    return -(1.0 - 1.0 / drag_ratio) * integral


def sperm_number(K: float) -> float:  # noqa: N803
    """``Sp = L (xi_perp omega / A)^(1/4) = K^(-1/4)``."""
    return float(K ** -0.25)


def rigid_hinged_thrust(b: float, K_h: float, drag_ratio: float = 2.0) -> float:  # noqa: N803
    """
    Return the thrust of the rigid rod on a spring, linearised (``K -> inf``, fixed ``K_h``).

    ``theta' / 3 + K_h theta + (b/2) cos t = 0`` gives ``F = (1 - 1/gamma) (b^2/4) K_h /
    (K_h^2 + 1/9)``, largest at ``K_h = 1/3``, the paper's small-``b`` optimum.
    """
    return (1.0 - 1.0 / drag_ratio) * 0.25 * b * b * K_h / (K_h * K_h + 1.0 / 9.0)
