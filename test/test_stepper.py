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

"""The SI stepper a node calls: convergence order, turning points, reconfiguration, errors."""

import math

from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import SolverError, Stepper
from flapper_ros.core.thrust import steady_mean_thrust
import numpy as np
import pytest

GRANULAR = FlapperConfig()  # b = 1, K_g = 1.3, 1 Hz
VISCOUS = FlapperConfig(medium='viscous', stiffness=0.005)  # K_v ~ 0.4


def run(config, steps_per_period, periods=1.0, theta=None):
    stepper = Stepper(config if theta is None else config.replace(initial_angle=theta))
    dt = 1.0 / (config.frequency * steps_per_period)
    for _ in range(round(periods * steps_per_period)):
        stepper.step(dt)
    return stepper


@pytest.mark.parametrize('config', [GRANULAR, VISCOUS, GRANULAR.with_dimensionless(1.0, 0.1)],
                         ids=['granular', 'viscous', 'granular-soft'])
def test_error_falls_at_third_order_across_turning_points(config):
    # 1.3 periods from rest: through three turning points of the driven end and the jump of
    # the granular rate there. Radau IIA with 2 stages is of order 3; observed per halving
    # of dt, 2.9 to 3.0 for the default, and about 3 on average, unevenly, for a soft spring.
    reference = run(config, 12800, 1.3).theta
    errors = [abs(run(config, n, 1.3).theta - reference) for n in (100, 200, 400, 800)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.mean(orders) > 2.8 and np.all(orders > 2.0), orders


def test_error_falls_for_a_stiff_spring_too():
    # K_g = 10: after each turning point the rod swings across within dy ~ 1/K_g, and the
    # equilibrium it then holds is stiff like K_g^3. The L-stable method stays stable and
    # exact on the plateau; inside the swing its order drops (Radau IIA's stage order is
    # 2), observed about 2 on average from 100 to 3200 steps per period.
    config = GRANULAR.with_dimensionless(1.0, 10.0)
    reference = run(config, 25600, 1.3).theta
    errors = [abs(run(config, n, 1.3).theta - reference) for n in (100, 400, 1600)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[0] / errors[2] > 16 ** 1.8
    # On the plateau the error is gone: the state is the stationary angle.
    assert run(config, 100, 1.0).theta == pytest.approx(
        run(config, 3200, 1.0).theta, abs=1e-12)


def test_period_mean_thrust_converges_to_the_steady_state():
    stepper = run(GRANULAR, 1000, 6)
    assert stepper.periods == 6
    # The mean over one period of 1000 steps: O(h^2) from the phi = 0 crossings, ~1e-5.
    assert -stepper.period_mean.force_x == pytest.approx(steady_mean_thrust(GRANULAR),
                                                         rel=1e-4)
    # The mirror symmetry leaves no mean lateral force and no mean torque.
    assert abs(stepper.period_mean.force_y) < 1e-9
    assert abs(stepper.period_mean.torque) < 1e-9


def test_medium_torque_balances_the_spring():
    stepper = run(GRANULAR, 1000, 0.37)
    assert stepper.wrench().torque == pytest.approx(-stepper.spring_torque, rel=1e-12)
    stepper = run(VISCOUS, 1000, 0.37)
    assert stepper.wrench().torque == pytest.approx(-stepper.spring_torque, rel=1e-9)


def test_theta_dot_is_the_derivative_of_theta():
    stepper = run(GRANULAR, 2000, 0.3)
    theta, rate, dt = stepper.theta, stepper.theta_dot, 1e-6
    stepper.step(dt)
    assert (stepper.theta - theta) / dt == pytest.approx(rate, rel=1e-4)


def test_rod_is_still_at_the_turning_points():
    stepper = Stepper(GRANULAR)
    stepper.step(0.25)  # phase pi/2 exactly: the driven end stops
    assert stepper.phase == pytest.approx(math.pi / 2)
    assert stepper.theta_dot == pytest.approx(0.0, abs=1e-14)
    assert stepper.hinge_velocity == pytest.approx(0.0, abs=1e-15)


def test_reconfigure_keeps_phase_and_angle():
    stepper = run(GRANULAR, 1000, 0.3)
    phase, theta = stepper.phase, stepper.theta
    stepper.reconfigure(GRANULAR.replace(frequency=2.0, amplitude=0.2))
    assert (stepper.phase, stepper.theta) == (phase, theta)
    stepper.step(1e-3)
    assert stepper.phase == pytest.approx(phase + 2 * math.pi * 2.0 * 1e-3)
    assert stepper.b == pytest.approx(2.0)


def test_stiffer_spring_than_the_medium_holds_snaps_back():
    # A spring torque beyond the medium's capacity turns the rod at once (friction has no
    # rate); the stepper puts it where the two balance, and carries on.
    stepper = run(GRANULAR, 1000, 0.1)
    stepper.reconfigure(GRANULAR.replace(stiffness=100.0))
    capacity = 0.5 * (1 + 1.82 * math.cos(math.radians(13.8))) * GRANULAR.torque_scale
    assert abs(stepper.spring_torque) <= capacity
    stepper.step(1e-3)
    assert math.isfinite(stepper.theta)


def test_reset_returns_to_the_initial_angle():
    stepper = run(GRANULAR.replace(initial_angle=0.2), 1000, 1.5)
    stepper.reset()
    assert (stepper.time, stepper.phase, stepper.periods) == (0.0, 0.0, 0)
    assert stepper.theta == pytest.approx(0.2)
    assert stepper.period_mean is None


def test_counters_count():
    stepper = run(GRANULAR, 100, 1)
    assert stepper.steps == 100
    assert stepper.solver_iterations >= 200
    assert stepper.failures == 0


@pytest.mark.parametrize('dt', [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_is_rejected_and_changes_nothing(dt):
    stepper = run(GRANULAR, 100, 0.5)
    before = (stepper.time, stepper.phase, stepper.theta, stepper.steps)
    with pytest.raises(ValueError, match='dt must be finite and > 0'):
        stepper.step(dt)
    assert (stepper.time, stepper.phase, stepper.theta, stepper.steps) == before


def state(stepper):
    """Everything a step reads and writes, and what the node publishes."""
    return (stepper.time, stepper.phase, stepper.theta, stepper.theta_dot, stepper._w,
            stepper._history, stepper._sums, stepper._period_time, stepper.periods,
            stepper.period_mean, stepper.steps, stepper.solver_iterations, stepper.wrench(),
            stepper.hinge_position, stepper.hinge_velocity, stepper.spring_torque)


@pytest.mark.parametrize('config', [
    GRANULAR, GRANULAR.replace(medium='viscous'), GRANULAR.replace(initial_angle=0.4),
    GRANULAR.replace(waveform='tanh', waveform_shape=3.0), GRANULAR.replace(waveform='triangle'),
    GRANULAR.replace(medium='viscous', waveform='triangle')], ids=str)
@pytest.mark.parametrize('dt, count', [(1e-3, 10), (7e-4, 3), (2e-3, 1), (1e-3, 333)])
def test_advance_and_sample_are_step_and_the_properties_to_the_bit(config, dt, count):
    fast, slow = Stepper(config), Stepper(config)
    stiffer = config.replace(stiffness=3.0 * config.stiffness)
    while fast.time < 2.5:
        periods = fast.periods
        taken = fast.advance(dt, count)
        # All of them, or up to the step that ends a period (its mean is then on hand).
        assert taken == count or (taken < count and fast.periods == periods + 1)
        for _ in range(taken):
            slow.step(dt)
        assert state(fast) == state(slow), fast.steps
        assert fast.sample() == (fast.theta, fast.theta_dot, fast.hinge_position,
                                 fast.hinge_velocity, fast.spring_torque, fast.wrench())
        if fast.time > 1.2 and fast.config != stiffer:  # from the next step on, as step()
            fast.reconfigure(stiffer)
            slow.reconfigure(stiffer)
    assert fast.periods >= 2


def test_advance_stops_before_a_step_beyond_the_models_bounds():
    # b = 1e4, K_g = 1e-3 at 1 ms: the first step lands at -76 rad (see check_state).
    stepper = Stepper(FlapperConfig(amplitude=1e3, stiffness=2e-4))
    before = state(stepper)
    with pytest.raises(SolverError, match='the torque balance allows'):
        stepper.advance(1e-3, 10)
    assert state(stepper) == before


@pytest.mark.parametrize('dt', [0.0, math.nan])
def test_advance_rejects_a_bad_step(dt):
    stepper = run(GRANULAR, 100, 0.5)
    before = state(stepper)
    with pytest.raises(ValueError, match='dt must be finite and > 0'):
        stepper.advance(dt, 10)
    assert state(stepper) == before


def test_solver_error_is_a_runtime_error():
    assert issubclass(SolverError, RuntimeError)


def _rft_wrench(config, theta, theta_dot, hinge_velocity):
    """Integrate the paper's force densities (eqs. 2.3-2.6) along the rod, by quadrature."""
    from scipy.integrate import quad

    t = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-math.sin(theta), math.cos(theta)])
    L = config.length  # noqa: N806

    def density(s):
        u = np.array([0.0, hinge_velocity]) + s * theta_dot * n
        if config.medium == 'viscous':
            xi_par = config.xi_perp / config.drag_ratio
            return -(xi_par * (u @ t) * t + config.xi_perp * (u @ n) * n)
        u_hat = u / np.linalg.norm(u)
        c_par = 2 * config.radius * config.C_F
        c_perp = c_par * (1 + config.C_S / (config.C_F * math.sqrt(
            math.tan(config.gamma0) ** 2 + (u_hat @ n) ** 2)))
        return -(c_par * (u_hat @ t) * t + c_perp * (u_hat @ n) * n)

    s_zero = -hinge_velocity * math.cos(theta) / theta_dot if theta_dot else -1.0
    points = [s_zero] if 0.0 < s_zero < L else None

    def integral(f):
        return quad(f, 0.0, L, points=points, epsabs=1e-13, epsrel=1e-12, limit=400)[0]

    fx = integral(lambda s: density(s)[0])
    fy = integral(lambda s: density(s)[1])
    # Torque about the hinge: e_z . (s t) x f = s (t_x f_y - t_y f_x).
    tq = integral(lambda s: s * (t[0] * density(s)[1] - t[1] * density(s)[0]))
    return fx, fy, tq


@pytest.mark.parametrize('config', [GRANULAR, VISCOUS, GRANULAR.replace(C_S=1000.0, radius=0.01)],
                         ids=['granular', 'viscous', 'granular-other'])
@pytest.mark.parametrize('periods', [0.1, 0.35, 0.8])
def test_wrench_is_the_paper_force_density_integrated_along_the_rod(config, periods):
    # The closed forms against the force densities as printed, with the stepper's state.
    stepper = run(config, 1000, periods)
    expected = _rft_wrench(config, stepper.theta, stepper.theta_dot, stepper.hinge_velocity)
    assert stepper.wrench() == pytest.approx(expected, rel=1e-8, abs=1e-12)


def test_dimensionless_numbers_convert_exactly_both_ways():
    config = FlapperConfig(length=0.2, radius=0.004, C_F=1500.0, amplitude=0.05,
                           stiffness=0.3)
    # K_g = kappa / (C_par L^2), C_par = 2 r C_F; b = y0 / L.
    assert config.b == pytest.approx(0.05 / 0.2, rel=1e-15)
    assert config.K == pytest.approx(0.3 / (2 * 0.004 * 1500.0 * 0.2 ** 2), rel=1e-15)
    back = config.with_dimensionless(config.b, config.K)
    assert back.amplitude == pytest.approx(config.amplitude, rel=1e-15)
    assert back.stiffness == pytest.approx(config.stiffness, rel=1e-15)
    fluid = FlapperConfig(medium='viscous', length=0.2, xi_perp=3.0, frequency=2.0,
                          stiffness=0.01)
    # K_v = kappa / (xi_perp L^3 omega).
    assert fluid.K == pytest.approx(0.01 / (3.0 * 0.2 ** 3 * 4 * math.pi), rel=1e-15)
    assert fluid.with_dimensionless(2.0, 0.5).K == pytest.approx(0.5, rel=1e-15)
