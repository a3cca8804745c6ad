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

"""The closed-form granular s-integrals against adaptive quadrature, and their properties."""

import math

from flapper_ros.core.granular import GranularMedium
import numpy as np
import pytest
from scipy.integrate import quad

MEDIUM = GranularMedium()


def _g(phi: float, w: float, s: float) -> float:
    """Return the normal force density of eqs. 2.5-2.6 the paper's way, from u_hat . n."""
    a, c = math.sin(phi), math.cos(phi) + s * w
    norm = math.hypot(a, c)
    if norm == 0.0:
        return 0.0
    nu = c / norm
    return nu * (1.0 + MEDIUM.ratio / math.sqrt(math.tan(MEDIUM.gamma0) ** 2 + nu * nu))


def _quad(f, phi: float, w: float) -> float:
    # Break at the point of zero normal velocity, where the integrand is steep.
    points = None
    if w != 0.0 and 0.0 < -math.cos(phi) / w < 1.0:
        points = [-math.cos(phi) / w]
    return quad(f, 0.0, 1.0, points=points, epsabs=1e-14, epsrel=1e-13, limit=500)[0]


# Angles and rates covering both branches of the kernel (|w| below and above 0.02), rods
# nearly along the actuation normal (phi -> 0, where the tangential term is singular but
# integrable), points of zero velocity inside the rod and at its tip.
CASES = [(phi, w) for phi in (-2.9, -1.2, -0.4, 1e-3, 0.3, 0.9, math.pi / 2, 2.5)
         for w in (-5.0, -1.4, -0.5, -0.021, -0.019, -1e-4, 0.0, 1e-7, 0.01, 0.3, 2.0, 11.0)]


@pytest.mark.parametrize('phi,w', CASES)
def test_torque_matches_quadrature(phi, w):
    # Both are accurate to ~1e-14; the closed forms' rounding is below 1e-16/|w| <= 1e-13.
    exact = _quad(lambda s: s * _g(phi, w, s), phi, w)
    assert MEDIUM.torque(phi, w).value == pytest.approx(exact, abs=1e-12)


@pytest.mark.parametrize('phi,w', CASES)
def test_forces_match_quadrature(phi, w):
    normal = _quad(lambda s: _g(phi, w, s), phi, w)

    def tangential(s):
        a, c = math.sin(phi), math.cos(phi) + s * w
        return a / math.hypot(a, c)

    forces = MEDIUM.forces(phi, w)
    assert forces.normal == pytest.approx(normal, abs=1e-12)
    assert forces.tangential == pytest.approx(_quad(tangential, phi, w), abs=1e-12)


@pytest.mark.parametrize('phi,w', [c for c in CASES if abs(c[0]) > 0.01])
def test_partial_derivatives_match_finite_differences(phi, w):
    # Central differences with h = 1e-5 are accurate to ~1e-9 here (h^2 J''' + eps/h).
    h = 1e-5
    t = MEDIUM.torque(phi, w)
    d_w = (MEDIUM.torque(phi, w + h).value - MEDIUM.torque(phi, w - h).value) / (2 * h)
    d_phi = (MEDIUM.torque(phi + h, w).value - MEDIUM.torque(phi - h, w).value) / (2 * h)
    assert t.d_w == pytest.approx(d_w, abs=1e-7)
    assert t.d_phi == pytest.approx(d_phi, abs=1e-7)


def test_torque_increases_strictly_with_rate_so_the_root_is_unique():
    # dg/dc > 0 wherever sin(phi) != 0; at phi = 0 exactly J is flat (= J_max) for w >= -1.
    for phi in np.linspace(-3.0, 3.0, 24):
        values = [MEDIUM.torque(phi, w).value for w in np.linspace(-30, 30, 601)]
        assert np.all(np.diff(values) > 0.0)
    values = np.array([MEDIUM.torque(0.0, w).value for w in np.linspace(-30, 30, 601)])
    assert np.all(np.diff(values) > -1e-15)


def test_torque_tends_to_the_medium_capacity():
    # J -> +-J_max = +-(1 + (C_S/C_F) cos gamma0)/2 as the rod spins about the hinge.
    for phi in (0.2, 1.0, 2.0):
        assert MEDIUM.torque(phi, 1e7).value == pytest.approx(MEDIUM.max_torque, abs=1e-5)
        assert MEDIUM.torque(phi, -1e7).value == pytest.approx(-MEDIUM.max_torque, abs=1e-5)


def test_rod_along_the_normal_pivots_about_one_over_root_two():
    # phi = 0: u.n = b cos t (1 + s w) changes sign at s* = -1/w and the torque is
    # (1 + weight)(s*^2 - 1/2), zero at s* = 1/sqrt(2), i.e. w = -sqrt(2).
    j = MEDIUM.torque(0.0, -math.sqrt(2.0))
    assert j.value == pytest.approx(0.0, abs=1e-14)
    for s_star in (0.3, 0.6, 0.9):
        expected = (1.0 + MEDIUM.weight) * (s_star ** 2 - 0.5)
        assert MEDIUM.torque(0.0, -1.0 / s_star).value == pytest.approx(expected, abs=1e-13)


def test_steady_torque_is_the_torque_at_zero_rate():
    for phi in np.linspace(-1.5, 1.5, 13):
        assert MEDIUM.steady_torque(phi) == pytest.approx(MEDIUM.torque(phi, 0.0).value,
                                                          abs=1e-15)


@pytest.mark.parametrize('ratio,gamma0', [(math.nan, 0.2), (-1.0, 0.2), (1.0, 0.0),
                                          (1.0, math.pi / 2), (1.0, math.inf)])
def test_bad_medium_is_rejected_with_the_rule(ratio, gamma0):
    with pytest.raises(ValueError, match='ratio|gamma0'):
        GranularMedium(ratio, gamma0)
