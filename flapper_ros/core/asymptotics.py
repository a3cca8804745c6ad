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
Every asymptotic result of the paper, as functions of time ``t`` (phase) and parameters.

Viscous (sec. III A, resistance ratio ``gamma``): large ``K_v`` (eqs. 3.3-3.4), small ``K_v``
(eqs. 3.5-3.8) and the small-``b`` optimum ``K_v = 1/3``.  Granular (sec. IV, ``ratio =
C_S/C_F``): large ``K_g`` (eqs. 4.1-4.2) and the steady / large-``b`` limit with its optimum
(eqs. 4.3-4.8).  All dimensionless: force per ``C_par L`` (granular) or ``xi_perp L^2 omega``
(viscous).
"""

from __future__ import annotations

import math
from typing import cast

from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.medium import DRAG_RATIO, GAMMA0, RATIO
import numpy as np
from numpy.typing import ArrayLike

# scipy.integrate and scipy.optimize are imported where used: the simulator imports this
# module through the chain's but never calls them, and importing them took half its start-up.

# Small-b viscous optimum of the spring constant, to leading order (Peng et al. 2016).
VISCOUS_SMALL_B_OPTIMUM = 1.0 / 3.0


def _array(value: object) -> np.ndarray:
    # numpy's ufuncs are typed as returning Any; what they return from arrays is an array
    # (or a numpy scalar, which behaves as one), handed on unchanged.
    return cast(np.ndarray, value)


def _sgn(t: ArrayLike) -> np.ndarray:
    return np.sign(np.cos(t))


# --- viscous, K_v >> 1 -----------------------------------------------------------------

def viscous_large_k_theta(t: ArrayLike, b: float, K: float) -> np.ndarray:  # noqa: N803
    """``theta = theta1/K + theta2/K^2``: ``theta1 = -(b/2) cos t``, ``theta2 = -(b/6) sin t``."""
    t = np.asarray(t, dtype=float)
    return _array(-0.5 * b * np.cos(t) / K - b * np.sin(t) / (6.0 * K * K))


def viscous_large_k_thrust(b: float, K: float,  # noqa: N803
                           drag_ratio: float = DRAG_RATIO) -> float:
    """``F = (gamma - 1) b^2 / (4 gamma K_v)``, error ``O(K_v^-3)``."""
    return (drag_ratio - 1.0) * b * b / (4.0 * drag_ratio * K)


# --- viscous, K_v << 1 -----------------------------------------------------------------

def viscous_small_k_theta0(t: ArrayLike, b: float) -> np.ndarray:
    """``theta0 = -2 arctan(tanh(3 b sin(t) / 4))``: the hinge is free, the rod trails."""
    return _array(-2.0 * np.arctan(np.tanh(0.75 * b * np.sin(np.asarray(t, dtype=float)))))


def _h(t: float, b: float) -> float:
    u = 0.75 * b * math.sin(t)
    return 6.0 * math.atan(math.tanh(u)) * math.cosh(2.0 * u)


def viscous_small_k_theta1(t: ArrayLike, b: float) -> np.ndarray:
    """
    First correction ``theta1 = sech(3 b sin(t)/2) (int_0^t h dt' + C)``.

    The paper leaves out the constant ``C``; the symmetric periodic orbit
    (``theta(t + pi) = -theta(t)``) has ``C = -(1/2) int_0^pi h dt``.  It changes no thrust:
    ``<sech(.) cos t cos 2 theta0>`` is the mean of a derivative of a function of ``sin t``.
    """
    from scipy.integrate import quad

    t = np.atleast_1d(np.asarray(t, dtype=float))
    constant = -0.5 * quad(_h, 0.0, math.pi, args=(b,), epsabs=1e-13)[0]
    # h is 2 pi-periodic with zero mean, so reduce t to [0, 2 pi) before integrating.
    reduced = np.mod(t, 2.0 * math.pi)
    integral = np.array([quad(_h, 0.0, x, args=(b,), epsabs=1e-13)[0] for x in reduced.ravel()])
    return _array((integral.reshape(t.shape) + constant) / np.cosh(1.5 * b * np.sin(t)))


def viscous_small_k_thrust(b: float, K: float,  # noqa: N803
                           drag_ratio: float = DRAG_RATIO) -> float:
    """``F = -b (gamma - 1)/gamma <theta1 cos t cos 2 theta0> K_v``, error ``O(K_v^2)``."""
    from scipy.integrate import quad

    def integrand(t: float) -> float:
        theta0 = float(viscous_small_k_theta0(t, b))
        return float(viscous_small_k_theta1(t, b)[0]) * math.cos(t) * math.cos(2.0 * theta0)

    mean = float(quad(integrand, 0.0, 2.0 * math.pi, epsabs=1e-12, limit=200)[0]) / (2.0 * math.pi)
    return -b * (drag_ratio - 1.0) / drag_ratio * mean * K


# --- granular, K_g >> 1 ----------------------------------------------------------------

def granular_large_k_theta1(t: ArrayLike, ratio: float = RATIO,
                            gamma0: float = GAMMA0) -> np.ndarray:
    """``theta1 = -(1/2) sgn(cos t) (1 + (C_S/C_F) cos gamma0)``: a square wave."""
    return -0.5 * _sgn(t) * (1.0 + ratio * math.cos(gamma0))


def granular_large_k_theta3(t: ArrayLike, ratio: float = RATIO,
                            gamma0: float = GAMMA0) -> np.ndarray:
    """``theta3 = (1/4) sgn(cos t) (1 + (C_S/C_F) sin^2 gamma0 cos gamma0) theta1^2``."""
    theta1 = granular_large_k_theta1(t, ratio, gamma0)
    return _array(0.25 * _sgn(t) * (1.0 + ratio * math.sin(gamma0) ** 2 * math.cos(gamma0))
                  * theta1 ** 2)


def granular_large_k_theta(t: ArrayLike, K: float, ratio: float = RATIO,  # noqa: N803
                           gamma0: float = GAMMA0) -> np.ndarray:
    """``theta = theta1/K + theta3/K^3`` (``theta2 = 0``), error ``O(K_g^-4)``."""
    return (granular_large_k_theta1(t, ratio, gamma0) / K
            + granular_large_k_theta3(t, ratio, gamma0) / K ** 3)


def granular_large_k_f1(ratio: float = RATIO, gamma0: float = GAMMA0) -> float:
    """``F1 = (1/2) (C_S/C_F) cos gamma0 (1 + (C_S/C_F) cos gamma0)``, with ``F ~ F1/K_g``."""
    weight = ratio * math.cos(gamma0)
    return 0.5 * weight * (1.0 + weight)


# --- granular, steady / large-b limit --------------------------------------------------

def steady_torque_balance(theta: float, K: float, ratio: float = RATIO,  # noqa: N803
                          gamma0: float = GAMMA0) -> float:
    """Left side of eq. 4.4: ``K Theta - cos(Theta) (1 + ratio/sqrt(cos^2 + tan^2 g0)) / 2``."""
    c = math.cos(theta)
    return K * theta - 0.5 * c * (1.0 + ratio / math.sqrt(c * c + math.tan(gamma0) ** 2))


def steady_angle(K: float, ratio: float = RATIO, gamma0: float = GAMMA0) -> float:  # noqa: N803
    """Return the stationary angle ``Theta`` of eq. 4.4, unique in ``(0, pi/2)``."""
    if not (math.isfinite(K) and K > 0.0):
        raise ConfigurationError(f'K must be finite and > 0, got {K!r}')
    if steady_torque_balance(math.pi / 2, K, ratio, gamma0) <= 0.0:
        # K so small (below about 1e-16) that the root is pi/2 to rounding: cos(pi/2)
        # rounds to 6e-17, and the sides have one sign on the floats of [0, pi/2].
        return math.pi / 2
    # Bisection to adjacent floats (the side increases strictly): as exact as brentq's
    # 1e-15, in some 60 halvings, and without importing scipy, which costs a one-point
    # `flapper thrust` more than the point itself.
    lo, hi = 0.0, math.pi / 2
    while True:
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            return mid
        if steady_torque_balance(mid, K, ratio, gamma0) > 0.0:
            hi = mid
        else:
            lo = mid


def steady_thrust(K: float, ratio: float = RATIO, gamma0: float = GAMMA0) -> float:  # noqa: N803
    """``F = sin(Theta) (2 K Theta - cos Theta)`` (eq. 4.5): the upper limit at this ``K``."""
    theta = steady_angle(K, ratio, gamma0)
    return math.sin(theta) * (2.0 * K * theta - math.cos(theta))


def steady_optimum_angle(gamma0: float = GAMMA0) -> float:
    """``Theta_opt = arccos(sqrt(sin g0) / (sin(g0/2) + cos(g0/2)))`` (eq. 4.6)."""
    return math.acos(math.sqrt(math.sin(gamma0))
                     / (math.sin(gamma0 / 2) + math.cos(gamma0 / 2)))


def steady_max_thrust(ratio: float = RATIO, gamma0: float = GAMMA0) -> float:
    """``F_max`` of eq. 4.7, the largest mean thrust the mechanism can give."""
    return (ratio * math.sqrt(math.sin(gamma0))
            / ((math.sin(gamma0 / 2) + math.cos(gamma0 / 2))
               * math.sqrt(math.tan(gamma0) / math.cos(gamma0) * (1.0 + math.sin(gamma0)))))


def steady_optimum_stiffness(ratio: float = RATIO, gamma0: float = GAMMA0) -> float:
    """``K_opt``: the ``K`` whose stationary angle is ``Theta_opt`` (from eq. 4.4)."""
    theta = steady_optimum_angle(gamma0)
    c = math.cos(theta)
    return 0.5 * c * (1.0 + ratio / math.sqrt(c * c + math.tan(gamma0) ** 2)) / theta
