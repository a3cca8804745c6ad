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

"""Mean thrust at periodic steady state against the paper's numbers, limits and asymptotes."""

import math

from flapper_ros.core import asymptotics
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import make_model, march, mean_thrust, steady_mean_thrust
import numpy as np
import pytest
from scipy.optimize import minimize_scalar


def granular(b, K, rtol=1e-7):  # noqa: N803
    return mean_thrust('granular', b, K, rtol=rtol).mean_thrust


def viscous(b, K, rtol=1e-8):  # noqa: N803
    return mean_thrust('viscous', b, K, rtol=rtol).mean_thrust


def test_granular_thrust_peaks_near_k_1_3_at_f_0_85():
    # Paper, sec. III B: at b = 1 'the maximum propulsive force is achieved when K_g ~ 1.3
    # with F ~ 0.85', two significant digits; locate the maximum instead of sampling it.
    best = minimize_scalar(lambda k: -granular(1.0, k), bounds=(0.5, 3.0), method='bounded',
                           options={'xatol': 1e-4})
    assert 1.25 <= best.x <= 1.35
    assert -best.fun == pytest.approx(0.85, abs=0.005)
    # Non-monotonic: lower on both sides.
    assert granular(1.0, 0.3) < -best.fun > granular(1.0, 5.0)


def test_steady_limit_closed_forms_reproduce_the_paper():
    # Sec. IV B: F_max ~ 1.427, Theta_opt ~ 64 deg, K_opt ~ 0.91 (as printed, rounded).
    assert asymptotics.steady_max_thrust() == pytest.approx(1.427, abs=5e-4)
    assert math.degrees(asymptotics.steady_optimum_angle()) == pytest.approx(64.0, abs=0.5)
    assert asymptotics.steady_optimum_stiffness() == pytest.approx(0.91, abs=5e-3)


def test_steady_limit_closed_forms_agree_with_maximising_eq_4_5():
    # Independent route: maximise F(K) = sin(Theta)(2 K Theta - cos Theta) numerically.
    best = minimize_scalar(lambda k: -asymptotics.steady_thrust(k), bounds=(0.2, 5.0),
                           method='bounded', options={'xatol': 1e-10})
    assert -best.fun == pytest.approx(asymptotics.steady_max_thrust(), rel=1e-12)
    assert best.x == pytest.approx(asymptotics.steady_optimum_stiffness(), rel=1e-6)
    assert asymptotics.steady_angle(best.x) == pytest.approx(
        asymptotics.steady_optimum_angle(), rel=1e-6)


@pytest.mark.parametrize('K', [0.3, 0.6, 1.0, 2.0, 5.0, 10.0])
def test_large_amplitude_thrust_lies_just_below_the_steady_limit(K):  # noqa: N803
    # Fig. 5: at b = 10 the numerical F is below the steady (b >> 1) curve but close: the
    # steady limit is an upper bound, and b = 10 already gets within 15 % of it here.
    ratio = granular(10.0, K, rtol=1e-5) / asymptotics.steady_thrust(K)
    assert 0.85 < ratio < 1.0


def test_thrust_approaches_the_steady_limit_as_b_grows():
    gaps = [asymptotics.steady_thrust(1.0) - granular(b, 1.0, rtol=1e-5)
            for b in (1.0, 3.0, 10.0, 30.0)]
    assert all(g > 0.0 for g in gaps)
    assert gaps == sorted(gaps, reverse=True)


def test_large_stiffness_thrust_tends_to_f1_over_k():
    # Eq. 4.2: F = F1/K + ... . The deficit of K F against F1 comes from the turning points,
    # where the rod needs dy ~ 1/K of stroke, i.e. dt ~ K^(-1/2), to swing across: so it
    # falls like K^(-1/2), slower than the regular expansion's O(1/K).
    f1 = asymptotics.granular_large_k_f1()
    ks = np.array([10.0, 20.0, 40.0, 80.0])
    deficit = np.array([(f1 - k * granular(1.0, k, rtol=1e-4)) / f1 for k in ks])
    assert np.all(deficit > 0.0) and np.all(np.diff(deficit) < 0.0)
    slope = np.polyfit(np.log(ks), np.log(deficit), 1)[0]
    assert -0.8 < slope < -0.3
    assert deficit[-1] < 0.06


def test_theta_is_square_wave_like_at_large_k_and_smooth_at_small_k():
    # Fig. 3a insets. Measured on the periodic orbit: the third harmonic relative to the
    # first (1/3 for a square wave, 0 for a sinusoid) and the fraction of the period in
    # which the rod is nearly still.
    from flapper_ros.core.stepper import Stepper

    def shape(K):  # noqa: N803
        stepper, n = Stepper(FlapperConfig().with_dimensionless(1.0, K)), 1000
        for _ in range(8 * n):
            stepper.step(1.0 / n)
        theta = []
        for _ in range(n):
            stepper.step(1.0 / n)
            theta.append(stepper.theta)
        spectrum = np.abs(np.fft.rfft(theta))
        rates = np.abs(np.diff(theta))
        return spectrum[3] / spectrum[1], np.mean(rates < 0.01 * rates.max())

    harmonic, still = shape(10.0)
    assert harmonic > 0.25 and still > 0.6
    harmonic, still = shape(0.1)
    assert harmonic < 0.1 and still < 0.1


def test_viscous_thrust_matches_large_k_asymptote_at_k_10():
    # Eq. 3.4, relative error O(K^-2) = O(1 %) at K = 10.
    exact = viscous(1.0, 10.0)
    assert exact == pytest.approx(asymptotics.viscous_large_k_thrust(1.0, 10.0), rel=0.01)


def test_viscous_thrust_matches_small_k_asymptote_at_k_0_01():
    # Eq. 3.8, relative error O(K) = O(1 %) at K = 0.01.
    exact = viscous(1.0, 0.01)
    assert exact == pytest.approx(asymptotics.viscous_small_k_thrust(1.0, 0.01), rel=0.01)


def test_viscous_optimum_tends_to_one_third_as_b_vanishes():
    def optimum(b):
        # F is flat at its maximum: rtol 1e-8 places the optimum to ~5e-5.
        return minimize_scalar(lambda k: -viscous(b, k, rtol=1e-8), bounds=(0.2, 0.6),
                               method='bounded', options={'xatol': 1e-5}).x

    gaps = [abs(optimum(b) - asymptotics.VISCOUS_SMALL_B_OPTIMUM) for b in (0.4, 0.2, 0.1)]
    assert gaps[0] > gaps[1] > gaps[2]
    # The correction is even in b, so halving b divides the gap by about 4.
    assert gaps[1] / gaps[2] == pytest.approx(4.0, rel=0.15)
    assert gaps[2] < 0.005


@pytest.mark.parametrize('medium,K', [('granular', 1.3), ('granular', 0.2), ('viscous', 0.3)])
def test_thrust_is_even_in_the_amplitude(medium, K):  # noqa: N803
    # F(-b) = F(b) by the flapper's mirror symmetry; marched from theta = 0 without it.
    plus, _ = march(make_model(medium, 1.0, K), 256)
    minus, _ = march(make_model(medium, -1.0, K), 256)
    assert minus == pytest.approx(plus, rel=1e-12)
    assert viscous(-0.7, K) == pytest.approx(viscous(0.7, K), rel=1e-10)


@pytest.mark.parametrize('medium,K', [('granular', 1.3), ('granular', 10.0), ('viscous', 0.3)])
def test_fixed_point_agrees_with_marching_period_after_period(medium, K):  # noqa: N803
    # Marching uses equal steps, whose error at phi = 0 is O(h^2): ~1e-6 at 2048 per period.
    marched, periods = march(make_model(medium, 1.0, K), 2048, rtol=1e-10)
    assert periods < 50
    assert marched == pytest.approx(mean_thrust(medium, 1.0, K, rtol=1e-8).mean_thrust,
                                    rel=2e-6)


def test_thrust_vanishes_for_rigid_and_for_free_hinges():
    assert granular(1.0, 1e3, rtol=1e-3) == pytest.approx(
        asymptotics.granular_large_k_f1() / 1e3, rel=0.05)
    assert viscous(1.0, 1e3) == pytest.approx(asymptotics.viscous_large_k_thrust(1.0, 1e3),
                                              rel=1e-4)
    # Free hinge, viscous: F = O(K_v).
    assert viscous(1.0, 1e-4) == pytest.approx(asymptotics.viscous_small_k_thrust(1.0, 1e-4),
                                               rel=1e-3)


def test_no_anisotropy_no_thrust():
    # Viscous, gamma = 1: eq. 3.2 leaves only <-theta' sin theta>, zero on a periodic orbit;
    # what is left is the discretisation error, ~1e-10 (rtol 1e-6 of the floor b^2/8000),
    # against 0.109 with gamma = 2.
    assert abs(mean_thrust('viscous', 1.0, 0.3, drag_ratio=1.0).mean_thrust) < 1e-9


def test_error_estimate_is_honest():
    state = mean_thrust('granular', 1.0, 1.3, rtol=1e-4)
    reference = granular(1.0, 1.3, rtol=1e-10)
    assert abs(state.mean_thrust - reference) <= 3.0 * state.error
    assert abs(state.mean_thrust - reference) <= 1e-4 * reference


def test_si_thrust_is_dimensionless_thrust_times_force_scale():
    config = FlapperConfig()  # b = 1, K_g = 1.3, force scale C_par L = 2 r C_F L = 2 N
    assert config.force_scale == pytest.approx(2.0)
    assert steady_mean_thrust(config) == pytest.approx(2.0 * granular(1.0, 1.3, 1e-8), rel=1e-7)
    viscous_config = FlapperConfig(medium='viscous')
    scale = viscous_config.xi_perp * viscous_config.length ** 2 * viscous_config.omega
    assert steady_mean_thrust(viscous_config) == pytest.approx(
        scale * viscous(viscous_config.b, viscous_config.K), rel=1e-7)


@pytest.mark.parametrize('kwargs,match', [
    ({'medium': 'sand', 'b': 1.0, 'K': 1.0}, 'medium'),
    ({'medium': 'granular', 'b': math.nan, 'K': 1.0}, 'b must be finite'),
    ({'medium': 'granular', 'b': 1.0, 'K': math.nan}, 'K must be finite and > 0'),
    ({'medium': 'granular', 'b': 1.0, 'K': -2.0}, 'K must be finite and > 0'),
    ({'medium': 'viscous', 'b': 1.0, 'K': 1.0, 'drag_ratio': 0.0}, 'drag_ratio'),
    ({'medium': 'granular', 'b': 1.0, 'K': 1.0, 'gamma0': 2.0}, 'gamma0'),
    ({'medium': 'granular', 'b': 1.0, 'K': 1.0, 'rtol': math.inf}, 'rtol'),
])
def test_bad_arguments_name_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mean_thrust(**kwargs)
