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

"""The paper's asymptotic theta(t) against the numerical periodic orbit."""

import math

from flapper_ros.core import asymptotics
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper
import numpy as np
import pytest


def orbit(config: FlapperConfig, periods: int = 12, n: int = 2000):
    """Phase and theta over the last of ``periods`` periods, from theta(0) = 0 (fig. 4)."""
    stepper = Stepper(config)
    for _ in range((periods - 1) * n):
        stepper.step(1.0 / (config.frequency * n))
    phases, thetas = [], []
    for k in range(n):
        stepper.step(1.0 / (config.frequency * n))
        phases.append(2 * math.pi * (k + 1) / n)
        thetas.append(stepper.theta)
    return np.array(phases), np.array(thetas)


def viscous(K):  # noqa: N803
    base = FlapperConfig(medium='viscous')
    return base.with_dimensionless(1.0, K)


def test_viscous_large_k_theta_is_good_to_the_next_order():
    # theta = theta1/K + theta2/K^2 + O(K^-3): at K = 10 the misfit is ~1e-3 of b/(2K).
    t, theta = orbit(viscous(10.0))
    misfit = np.max(np.abs(theta - asymptotics.viscous_large_k_theta(t, 1.0, 10.0)))
    assert misfit < 2e-3 * 0.5 / 10.0 * 10
    leading_only = np.max(np.abs(theta + 0.5 * np.cos(t) / 10.0))
    assert misfit < leading_only / 5


def test_viscous_small_k_theta_is_good_to_first_order():
    # theta = theta0 + K theta1 + O(K^2): halving K divides the misfit by 4.
    def misfit(K, first_order=True):  # noqa: N803
        # Soft springs relax slowly (rate 3K per radian): start on the expansion instead.
        start = K * float(asymptotics.viscous_small_k_theta1(0.0, 1.0)[0])
        t, theta = orbit(viscous(K).replace(initial_angle=start), periods=3)
        expansion = asymptotics.viscous_small_k_theta0(t, 1.0)
        if first_order:
            expansion = expansion + K * asymptotics.viscous_small_k_theta1(t, 1.0)
        return np.max(np.abs(theta - expansion))

    assert misfit(0.01) / misfit(0.005) == pytest.approx(4.0, rel=0.1)
    assert misfit(0.01, first_order=False) / misfit(0.005, first_order=False) == pytest.approx(
        2.0, rel=0.1)


def plateau(t):
    """Where a stroke is more than 1.2 rad old: the rod has swung across and holds still."""
    return np.mod(t - math.pi / 2, math.pi) > 1.2


def test_granular_large_k_plateaus_are_theta1_over_k():
    # The square wave of eq. 4.1 away from the turning points; theta3/K^3 improves it.
    K = 10.0  # noqa: N806
    t, theta = orbit(FlapperConfig().with_dimensionless(1.0, K), periods=3)
    still = plateau(t)
    asymptote = asymptotics.granular_large_k_theta(t, K)
    assert np.max(np.abs(theta - asymptote)[still]) < 1e-4
    leading = asymptotics.granular_large_k_theta1(t) / K
    assert np.max(np.abs(theta - asymptote)[still]) < np.max(np.abs(theta - leading)[still])


def test_granular_plateau_is_the_steady_angle():
    K = 3.0  # noqa: N806
    t, theta = orbit(FlapperConfig().with_dimensionless(10.0, K), periods=3)
    plateau = np.abs(np.cos(t)) > 0.5  # b = 10: the swing takes a small part of the stroke
    stationary = asymptotics.steady_angle(K)
    assert np.abs(theta[plateau]) == pytest.approx(stationary, abs=1e-9)
