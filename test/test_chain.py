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

"""The N-link flapper against the one-link core, quadrature, EHD theory and asymptotes."""

import functools
import json
import math
import os
import subprocess
import sys

from flapper_ros.core import chain, filament, jit
from flapper_ros.core.chain import integration, kernels as ck
from flapper_ros.core.dynamics import GranularModel, ViscousModel
from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper, UnphysicalState
from flapper_ros.core.thrust import half_period, make_model, mean_thrust, uniform_steps
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

MEDIUM = GranularMedium()
RATIO, TAN2 = 1.82, math.tan(math.radians(13.8)) ** 2


def test_one_link_balance_is_the_core_torque_balance():
    # N = 1: R_0 = -(J + K phi), and its derivatives, bit for bit.
    rod = GranularModel(MEDIUM, 1.0, 1.3)
    fluid = ViscousModel(1.0, 0.3)
    rng = np.random.default_rng(3)
    for theta, w, t in zip(rng.uniform(-1.2, 1.2, 20), rng.normal(0.0, 2.0, 20),
                           rng.uniform(-1.5, 1.5, 20)):
        for model, core in ((chain.chain_model('granular', 1.0, 1.3), rod),
                            (chain.chain_model('viscous', 1.0, 0.3), fluid)):
            r, rx, rw, _ = model.balance(t, [theta], [w], jacobian=True)
            expected = core.residual(t, theta, w)
            assert [r[0], rx[0, 0], rw[0, 0]] == pytest.approx(
                [-v for v in expected], rel=1e-13, abs=1e-14)


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
def test_jacobian_is_exact(medium):
    # Central differences (error ~1e-10 here) against the closed-form Jacobian.
    model = chain.chain_model(medium, 1.0, 0.7, 6, [1.0, 2.0, 0.5, 1.0, 3.0, 1.0])
    rng = np.random.default_rng(5)
    theta, w = rng.normal(0.0, 0.6, 6), rng.normal(0.0, 2.0, 6)
    _, rx, rw, _ = model.balance(0.4, theta, w, jacobian=True)
    e = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = e
        fx = (model.balance(0.4, theta + d, w)[0] - model.balance(0.4, theta - d, w)[0]) / (2 * e)
        fw = (model.balance(0.4, theta, w + d)[0] - model.balance(0.4, theta, w - d)[0]) / (2 * e)
        assert fx == pytest.approx(rx[:, k], abs=1e-8)
        assert fw == pytest.approx(rw[:, k], abs=1e-8)


def _link_forces_by_quadrature(theta, w, sigma=1.0):
    """Force and torque on each link from the paper's f_g (eqs. 2.5-2.6) by scipy quad."""
    n = len(theta)
    ell = 1.0 / n
    out, vel = [], np.array([0.0, sigma])
    for i in range(n):
        t = np.array([math.cos(theta[i]), math.sin(theta[i])])
        nn = np.array([-t[1], t[0]])

        def density(s, k, t=t, nn=nn, base=vel.copy(), rate=w[i]):
            u = base + s * rate * nn
            uh = u / np.linalg.norm(u)
            un = uh @ nn
            f = -(uh @ t) * t - (1.0 + RATIO / math.sqrt(TAN2 + un * un)) * un * nn
            return f[k] if k < 2 else s * (f[1] * t[0] - f[0] * t[1])

        kink = [-(vel @ nn) / w[i]] if w[i] and 0.0 < -(vel @ nn) / w[i] < ell else None
        out.append([quad(density, 0.0, ell, args=(k,), points=kink, epsabs=1e-13)[0]
                    for k in range(3)])
        vel = vel + ell * w[i] * nn
    return np.array(out)


def test_balance_along_the_granular_orbit_is_exact_and_matches_quadrature():
    # Every step's end on the periodic orbit of a 4-link chain: the torque balance of every
    # sub-chain holds to rounding, and the closed-form link forces are the paper's force
    # density integrated by adaptive quadrature.
    model = chain.chain_model('granular', 1.0, 3.0, 4)
    state = chain.chain_mean_thrust(model, rtol=1e-4)
    steps = uniform_steps(32)
    trace, warm = [], {}
    chain.half_period(model, state.orbit_start, steps, warm=warm, trace=trace)
    worst = 0.0
    for k, (t, x) in enumerate(trace[1:]):
        w = warm[k][1]
        r, _, _, links = model.balance(t, x, w)
        worst = max(worst, float(np.max(np.abs(r))))
        if k % 4 == 0:
            assert links[:, :3] == pytest.approx(_link_forces_by_quadrature(x, w), abs=1e-9)
    assert worst < 1e-13  # measured 8.9e-16


def test_one_link_trajectory_equals_the_core():
    # Same method, same steps: the half-period map of the core, to rounding.
    steps = uniform_steps(64)
    for medium, K in (('granular', 1.3), ('viscous', 0.3)):  # noqa: N806
        for x0 in (0.2, 0.6):
            x_end, thrust, _ = chain.half_period(chain.chain_model(medium, 1.0, K), [x0],
                                                 steps)
            core_end, core_thrust, _, _ = half_period(make_model(medium, 1.0, K), x0, steps)
            assert x_end[0] == pytest.approx(core_end, abs=1e-12)
            if medium == 'viscous':
                assert thrust == pytest.approx(core_thrust, abs=1e-13)


@pytest.mark.parametrize('medium, K, rtol', [('granular', 1.3, 1e-8), ('viscous', 0.3, 1e-9)])
def test_one_link_mean_thrust_equals_the_core(medium, K, rtol):  # noqa: N803
    # Granular thrust differs per grid only where phi crosses 0 (the core's own quadrature
    # there); the converged values agree within the chain's error estimate, ~1e-8 relative.
    state = chain.chain_mean_thrust(chain.chain_model(medium, 1.0, K), rtol=rtol)
    core = mean_thrust(medium, 1.0, K, rtol=1e-11).mean_thrust
    assert state.mean_thrust == pytest.approx(core, abs=2.0 * state.error + 1e-11)
    assert state.error <= rtol * core


@pytest.mark.parametrize('config', [FlapperConfig(),
                                    FlapperConfig(medium='viscous', stiffness=0.005)],
                         ids=['granular', 'viscous'])
def test_one_link_stepper_equals_the_core_stepper(config):
    core, mine = Stepper(config), chain.ChainStepper(config)
    for _ in range(1300):
        core.step(1e-3)
        mine.step(1e-3)
    assert mine.link_angles[0] == pytest.approx(core.theta, abs=1e-10)
    assert mine.link_rates[0] == pytest.approx(core.theta_dot, rel=1e-9, abs=1e-9)
    assert list(mine.wrench()) == pytest.approx(list(core.wrench()), rel=1e-9, abs=1e-12)
    assert mine.spring_torques[0] == pytest.approx(core.spring_torque, rel=1e-9, abs=1e-12)
    assert mine.hinge_velocity == pytest.approx(core.hinge_velocity, rel=1e-12, abs=1e-15)
    assert mine.solver_iterations >= mine.steps and mine.snaps == 0


def test_filament_closed_form_equals_quadrature_and_rigid_limit():
    for K, H in ((0.05, filament.CLAMPED), (0.05, filament.HINGED), (0.02, 3.0)):  # noqa: N806
        assert filament.linear_thrust(0.1, K, H) == pytest.approx(
            filament.linear_thrust_by_quadrature(0.1, K, H), rel=1e-10)
    # A stiff filament on a spring K_h is the paper's rod: its small-b thrust, from the
    # viscous core itself, and the optimum K_h = 1/3.
    for k_h in (0.1, 1.0 / 3.0, 1.0):
        rigid = filament.linear_thrust(0.01, 1e6, k_h / 1e6)
        assert rigid == pytest.approx(filament.rigid_hinged_thrust(0.01, k_h), rel=1e-6)
        assert rigid == pytest.approx(mean_thrust('viscous', 0.01, k_h, rtol=1e-9).mean_thrust,
                                      rel=2e-4)


B_SMALL, K_FILAMENT = 1e-3, 0.05


def _viscous_thrust(links, profile=None, K=K_FILAMENT, rtol=1e-7):  # noqa: N803
    model = chain.chain_model('viscous', B_SMALL, K, links, profile)
    return chain.chain_mean_thrust(model, rtol=rtol).mean_thrust


def test_uniform_viscous_chain_tends_to_the_clamped_filament_at_first_order():
    # Spring 0 (A N / L) stands for half a link's bending only, so the uniform chain is a
    # filament on a base spring H = 2N: first order towards the clamped end, second order
    # towards H = 2N. Measured (b = 1e-3, Sp = 2.11): -0.0998, -0.0486 against the clamped
    # theory, -3.6e-3, -7.4e-4 against H = 2N.
    clamped = filament.linear_thrust(B_SMALL, K_FILAMENT)
    errors, spring_errors = [], []
    for n in (8, 16):
        f = _viscous_thrust(n)
        errors.append(f / clamped - 1.0)
        spring_errors.append(f / filament.linear_thrust(B_SMALL, K_FILAMENT, 2.0 * n) - 1.0)
    assert 0.9 < math.log2(errors[0] / errors[1]) < 1.1
    assert math.log2(spring_errors[0] / spring_errors[1]) > 1.9
    assert abs(spring_errors[1]) < 1e-3


def test_viscous_chain_with_a_half_link_base_spring_converges_at_second_order():
    # Spring 0 doubled (2 A N / L, the stiffness of half a link): second order to clamped.
    clamped = filament.linear_thrust(B_SMALL, K_FILAMENT)
    e8, e16 = (_viscous_thrust(n, [2.0] + [1.0] * (n - 1)) / clamped - 1.0 for n in (8, 16))
    assert math.log2(e8 / e16) > 1.8
    assert abs(e16) < 1e-3


def test_hinged_chain_tends_to_the_hinged_filament():
    # A free first joint (spring 0 = 0): the hinged filament, y_xx(0) = 0.
    hinged = filament.linear_thrust(B_SMALL, K_FILAMENT, filament.HINGED)
    e8, e16 = (_viscous_thrust(n, [0.0] + [1.0] * (n - 1)) / hinged - 1.0 for n in (8, 16))
    assert abs(e16) < abs(e8) / 3.0
    assert abs(e16) < 5e-3


def test_thrust_maximum_over_sperm_number_is_where_the_theory_puts_it():
    def theory(sp):
        return -filament.linear_thrust(B_SMALL, sp ** -4.0)

    best = minimize_scalar(theory, bounds=(1.0, 5.0), method='bounded',
                           options={'xatol': 1e-6})
    n = 12
    found = minimize_scalar(
        lambda sp: -_viscous_thrust(n, [2.0] + [1.0] * (n - 1), sp ** -4.0, rtol=1e-6),
        bounds=(1.0, 5.0), method='bounded', options={'xatol': 1e-3})
    assert 1.5 < best.x < 3.5  # an interior optimum: measured Sp* = 1.890, chain 1.888
    assert found.x == pytest.approx(best.x, rel=0.01)
    assert -found.fun == pytest.approx(-best.fun, rel=0.01)
    assert chain.sperm_number('viscous', best.x ** -4.0) == pytest.approx(best.x)


def test_granular_chain_converges_in_n():
    # K = 3, b = 1: successive N agree at a measured order ~1.1 (as the viscous chain's
    # first order, from spring 0 standing for half a link).
    thrusts = [chain.chain_mean_thrust(chain.chain_model('granular', 1.0, 3.0, n), rtol=1e-5)
               .mean_thrust for n in (2, 4, 8)]
    d1, d2 = thrusts[0] - thrusts[1], thrusts[1] - thrusts[2]
    assert d1 > d2 > 0.0
    assert 0.8 < math.log2(d1 / d2) < 1.5


def test_stiff_granular_chain_tends_to_the_weakly_flexible_asymptote():
    # The paper's large-K_g limit link by link: F ~ c_N F1 / K, c_N = mean (1 - j/N)^3;
    # approached like K^(-1/2), as for one link (the swing after each turning point).
    ratios = [chain.chain_mean_thrust(chain.chain_model('granular', 1.0, K, 2), rtol=1e-5)
              .mean_thrust / chain.large_stiffness_thrust(2, K) for K in (10.0, 30.0)]
    assert 1.0 - ratios[1] < (1.0 - ratios[0]) / 1.4
    assert 0.0 < 1.0 - ratios[1] < 0.08
    assert chain.large_stiffness_thrust(1, 10.0) == pytest.approx(
        GranularMedium().weight * (1.0 + GranularMedium().weight) / 20.0)
    assert chain.large_stiffness_thrust(400, 1.0) == pytest.approx(
        0.25 * chain.large_stiffness_thrust(1, 1.0), rel=0.01)


def test_viscous_stepper_mean_force_tends_to_the_mean_thrust():
    config = FlapperConfig(medium='viscous', stiffness=0.005, amplitude=0.05, links=4)
    stepper = chain.ChainStepper(config)
    for _ in range(12000):
        stepper.step(1e-3)
    expected = chain.chain_mean_thrust(chain.config_chain(config), rtol=1e-8).mean_thrust
    assert -stepper.period_mean.force_x / config.force_scale == pytest.approx(expected,
                                                                              rel=1e-4)
    assert stepper.joint_positions.shape == (5, 2)
    assert len(stepper.link_wrenches()) == 4
    total = np.sum([list(w)[:2] for w in stepper.link_wrenches()], axis=0)
    assert total == pytest.approx(list(stepper.wrench())[:2], rel=1e-12)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        chain.chain_model('granular', 1.0, 1.0, 0)
    with pytest.raises(ValueError):
        chain.chain_model('granular', 1.0, 1.0, 2, [1.0])
    with pytest.raises(ValueError):
        chain.chain_model('granular', 1.0, 1.0, 2, [0.0, 1.0])
    with pytest.raises(ValueError):
        chain.chain_model('viscous', 1.0, -1.0, 2)
    assert ck.GRANULAR != ck.VISCOUS


def test_granular_stepper_runs_on_the_periodic_orbit():
    # N > 1 granular starts on the orbit at the turning point: its period means are the
    # chain's mean thrust (measured 4e-6 relative at 1000 steps per period).
    config = FlapperConfig(links=4).with_dimensionless(1.0, 3.0)
    stepper = chain.ChainStepper(config)
    assert stepper.phase == pytest.approx(1.5 * math.pi)
    for _ in range(1130):
        stepper.step(2e-3)
    expected = chain.chain_mean_thrust(chain.config_chain(config), rtol=1e-6).mean_thrust
    assert stepper.periods == 3  # the first ends a quarter period after the start
    assert -stepper.period_mean.force_x / config.force_scale == pytest.approx(expected,
                                                                              rel=1e-3)
    assert stepper.joint_angles.sum() == pytest.approx(stepper.link_angles[-1])


NO_JIT_SCRIPT = """
import json
from flapper_ros.core import chain, jit
m = chain.chain_model('granular', 1.0, 3.0, 3)
r, rx, rw, _ = m.balance(0.0, [0.3, 0.5, 0.6], [-2.0, 0.5, 0.1], jacobian=True)
print(json.dumps({'jit': jit.ENABLED, 'balance': [r.tolist(), rx.tolist(), rw.tolist()],
    'viscous': chain.chain_mean_thrust(chain.chain_model('viscous', 1.0, 0.3, 3),
                                 rtol=1e-4).mean_thrust}))
"""


def test_chain_kernels_without_numba_give_the_same_numbers():
    if not jit.ENABLED:
        pytest.skip('numba is not installed: only the Python kernels exist')
    env = dict(os.environ, FLAPPER_NO_JIT='1')
    result = subprocess.run([sys.executable, '-c', NO_JIT_SCRIPT], env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    python = json.loads(result.stdout)
    assert python['jit'] is False
    model = chain.chain_model('granular', 1.0, 3.0, 3)
    compiled = model.balance(0.0, [0.3, 0.5, 0.6], [-2.0, 0.5, 0.1], jacobian=True)[:3]
    for mine, theirs in zip(compiled, python['balance']):
        assert mine == pytest.approx(np.array(theirs), rel=1e-12, abs=1e-14)
    viscous = chain.chain_mean_thrust(chain.chain_model('viscous', 1.0, 0.3, 3), rtol=1e-4)
    assert viscous.mean_thrust == pytest.approx(python['viscous'], rel=1e-10)


# The orbit search over a grid that covers last week's failures (granular K = 1.3 at N = 16
# and 20, soft granular chains at N >= 4); the softest granular chains only where they
# failed, as they cost seconds each (their strokes start with a snap, see chain.integrate).
GRID = ([('viscous', n, K) for n in (1, 2, 4, 8, 16, 20, 50) for K in (0.1, 0.3, 1.3, 10.0)]
        + [('granular', n, K) for n in (1, 2, 4, 8, 16, 20) for K in (1.3, 10.0)]
        + [('granular', 50, 1.3), ('granular', 50, 10.0), ('granular', 2, 0.1),
           ('granular', 4, 0.1), ('granular', 8, 0.1), ('granular', 4, 0.3)])


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
def test_orbit_search_converges_over_links_and_stiffness(medium):
    for kind, n, K in GRID:  # noqa: N806
        if kind != medium:
            continue
        model = chain.chain_model(medium, 1.0, K, n)
        state = chain.chain_mean_thrust(model, rtol=1e-3)
        assert 0.0 < state.mean_thrust < 1.0, (n, K)
        assert state.error <= 1e-3 * state.mean_thrust, (n, K)
        # The start is a fixed point of the half-period map on a grid of the level's
        # resolution: -x_end = x0 within the orbit search's tolerance.
        x_end, _, _ = chain.half_period(model, state.orbit_start,
                                        chain.start_steps(state.steps_per_period // 4)
                                        if medium == 'granular' and n > 1 else
                                        uniform_steps(state.steps_per_period // 2))
        assert -x_end == pytest.approx(np.array(state.orbit_start), abs=1e-3), (n, K)


@pytest.mark.parametrize('medium, links, K', [('granular', 16, 1.3), ('granular', 20, 1.3),
                                              ('viscous', 20, 0.1)])
def test_stepper_from_the_orbit_start_reproduces_the_mean_thrust(medium, links, K):  # noqa: N803
    # Fixed steps in time (no grading, no orbit search): three periods' mean force.
    config = FlapperConfig(medium=medium, links=links).with_dimensionless(1.0, K)
    stepper = chain.ChainStepper(config)
    for _ in range(round(6.0 * math.pi / config.omega / 2e-3)):
        stepper.step(2e-3)
    assert stepper.periods >= 2
    expected = chain.chain_mean_thrust(chain.config_chain(config), rtol=1e-5).mean_thrust
    assert -stepper.period_mean.force_x / config.force_scale == pytest.approx(expected,
                                                                              rel=2e-3)


def period_means(stepper: chain.ChainStepper, periods: int, dt: float = 1e-3) -> list[float]:
    """Step until ``periods`` more periods end; their mean thrust, dimensionless."""
    means, seen = [], stepper.periods
    while stepper.periods < seen + periods:
        stepper.step(dt)
        if stepper.periods > seen + len(means):
            means.append(-stepper.period_mean.force_x / stepper.config.force_scale)
    return means


def test_a_snapping_chain_steps_deterministically_through_its_snap():
    # K = 0.1, N = 4 starts at the turning point in a shape no balance of the new stroke
    # holds after a short travel: one Radau step of 1 ms fails there, and the stepper
    # takes the snap (chain.snap) over the calls it spans.
    config = FlapperConfig(links=4).with_dimensionless(1.0, 0.1)
    first, second = chain.ChainStepper(config), chain.ChainStepper(config)
    start = first.link_angles
    with pytest.raises(chain.SolverError):
        chain.integrate(first.model, first.phase, start, first._w, (config.omega * 1e-3,), 1.0)
    path = []
    for _ in range(60):
        first.step(1e-3)
        second.step(1e-3)
        path.append(first.link_angles)
        assert np.array_equal(first.link_angles, second.link_angles)
        assert np.array_equal(first.link_rates, second.link_rates)
    assert first.snaps == second.snaps == 1
    # Within the snap the angles run on the straight segment between its ends, evenly in
    # time; from its end on the steps are single Radau steps again.
    steps = np.diff(np.vstack((start, path)), axis=0)
    even = [np.allclose(step, steps[0], rtol=1e-9, atol=1e-15) for step in steps]
    span = even.index(False)
    assert span > 1 and span * config.omega * 1e-3 <= chain.MAX_SNAP
    assert first._snap is None and np.isfinite(first.wrench()).all()


SOFT = [(0.1, 4), (0.3, 4), (0.1, 8), (0.3, 8)]


@functools.lru_cache
def soft_mean_thrust(K: float, links: int, rtol: float) -> chain.ChainSteadyState:  # noqa: N803
    # Several tests ask for the same soft chains, each some seconds of snaps.
    return chain.chain_mean_thrust(chain.chain_model('granular', 1.0, K, links), rtol=rtol)


@pytest.mark.parametrize('rtol', [1e-3, 1e-4])
@pytest.mark.parametrize('K, links', SOFT)
def test_a_snapping_chain_mean_thrust_is_within_its_error(K, links, rtol):  # noqa: N803
    # Granular, b = 1.  Each stroke starts with a snap, now resolved on the continuous
    # travel: the answer is within its reported error of the rtol = 1e-6 one, whose levels
    # run 4 to 30 times finer (measured: 0.06 to 0.74 of it).
    state, fine = soft_mean_thrust(K, links, rtol), soft_mean_thrust(K, links, 1e-6)
    assert fine.steps_per_period >= 3 * state.steps_per_period
    difference = abs(state.mean_thrust - fine.mean_thrust)
    assert difference + fine.error <= state.error <= rtol * state.mean_thrust


def test_links_that_stop_turning_are_not_taken_for_a_snap():
    # K = 0.1, N = 10: links 2-9 stick (rates 0) at phase 0.009 of the stroke, where
    # Newton's method fails on the path, before the fold at 0.018; grids of 290 steps per
    # period and more met the stick and took it for the snap, which moved the thrust by
    # 1.7e-3 relative.  Now the snap starts at the fold on those grids, and the answers at
    # two rtols agree within their errors.  (On one of 64 steps a step from phase 0.012 to
    # 0.028 converges, past the fold: mean_thrust grades its steps at the fold instead.)
    coarse, fine = soft_mean_thrust(0.1, 10, 1e-3), soft_mean_thrust(0.1, 10, 1e-4)
    model = chain.chain_model('granular', 1.0, 0.1, 10)
    for n in (64, 128, 256):  # 256 ... 1024 steps a period
        warm: dict = {}
        chain.half_period(model, coarse.orbit_start, chain.start_steps(n), warm=warm)
        assert warm[chain.SNAP_HINT][0][0] + math.pi / 2 == pytest.approx(0.0181, abs=1e-4)
    assert abs(coarse.mean_thrust - fine.mean_thrust) <= coarse.error + fine.error


def test_a_snapping_chains_levels_converge_at_an_order():
    # K = 0.1, N = 8: the levels of mean_thrust at rtol = 1e-6 (steps graded at the start,
    # then at the last level's fold and jump), 32 ... 2768 steps a period: the changes fall
    # at an order of 2 to 3 (measured 2.9), each at least threefold; on a grid tied snap
    # they did not fall at all.
    levels = soft_mean_thrust(0.1, 8, 1e-6).levels
    assert len(levels) >= 6
    assert [n for n, _ in levels] == sorted(n for n, _ in levels)
    changes = np.abs(np.diff([f for _, f in levels]))
    assert all(later <= earlier / 3.0 for earlier, later in zip(changes, changes[1:]))
    assert 2.0 <= math.log2(changes[0] / changes[-1]) / (len(changes) - 1) <= 3.5


def test_the_snap_does_not_depend_on_the_grid():
    # The same stroke on grids of 64 and 256 steps, and in the stepper at two time steps
    # (from its own orbit start): the snap ends at the same phase from the turning point.
    config = FlapperConfig(links=8).with_dimensionless(1.0, 0.1)
    model = chain.config_chain(config)
    x0 = np.array(chain.chain_mean_thrust(model, rtol=1e-3).orbit_start)
    ends = []
    for steps in (chain.start_steps(32), chain.start_steps(128)):
        warm: dict = {}
        chain.half_period(model, x0, steps, warm=warm)
        fold, jump = warm[chain.SNAP_HINT][0]
        ends.append(fold + jump + math.pi / 2)
    for dt in (1e-3, 7e-4):
        stepper = chain.ChainStepper(config)
        while stepper._snap is None:
            stepper.step(dt)
        ends.append(stepper._snap.start + stepper._snap.span - 1.5 * math.pi)
    assert 0.1 < ends[0] < chain.MAX_SNAP
    assert ends == pytest.approx([ends[0]] * 4, abs=1e-4)


def test_a_pass_that_knows_where_it_snapped_goes_to_the_fold_search_at_once(monkeypatch):
    # K = 0.3, N = 4, 64 steps a stroke from the orbit's start: a pass given the last pass's
    # fold (as each pass of chain_mean_thrust after the first is) does not halve the step that
    # holds it, which cannot get across a fold, but searches for the fold at once: the same
    # stroke to the bit, for a third fewer Newton iterations (measured: 2228 against 3339).
    model = chain.chain_model('granular', 1.0, 0.3, 4)
    x0 = np.array(soft_mean_thrust(0.3, 4, 1e-3).orbit_start)
    steps = chain.start_steps(64)
    warm: dict = {}
    chain.half_period(model, x0, steps, warm=warm)
    iterations = [0]
    radau_step = integration._radau_step

    def counted(*args, **kwargs):
        found, used = radau_step(*args, **kwargs)
        iterations[0] += used
        return found, used

    monkeypatch.setattr(integration, '_radau_step', counted)
    passes = []
    for start in ({}, {chain.SNAP_HINT: warm[chain.SNAP_HINT]}):
        iterations[0] = 0
        x_end, thrust, _ = chain.half_period(model, x0, steps, warm=start)
        passes.append((x_end, thrust, iterations[0]))
    (x_cold, f_cold, cold), (x_hinted, f_hinted, hinted) = passes
    assert np.array_equal(x_cold, x_hinted) and f_cold == f_hinted
    assert hinted < 0.8 * cold


@pytest.mark.parametrize('K, links', SOFT)
def test_a_snapping_chain_stepper_reproduces_the_mean_thrust(K, links):  # noqa: N803
    # Granular, b = 1, 1 ms steps, the snap of each stroke as mean_thrust's (on the
    # continuous travel, not on the step grid): the second period's mean within a few
    # rtol of mean_thrust's at rtol = 1e-4 (measured: 4e-6 relative at K = 0.1, N = 8; on a
    # grid tied snap they differed by 8e-3).
    config = FlapperConfig(links=links).with_dimensionless(1.0, K)
    stepper = chain.ChainStepper(config)
    means = period_means(stepper, 2)
    assert stepper.snaps >= 2
    expected = soft_mean_thrust(K, links, 1e-4)
    assert means[1] == pytest.approx(expected.mean_thrust, rel=3e-4)


def test_a_granular_chains_start_orbit_is_found_once():
    # A node resets the same chain again and again: its orbit is solved once, then kept.
    # A chain no other test asks.
    config = FlapperConfig(links=4).with_dimensionless(1.0, 1.3125)
    assert not chain.kept_orbit(chain.config_chain(config))
    first = chain.ChainStepper(config)
    assert chain.kept_orbit(chain.config_chain(config))
    first.step(1e-3)
    first.reset()
    second = chain.ChainStepper(config)
    assert first.orbit is second.orbit
    assert np.array_equal(first.link_angles, second.link_angles)


def test_a_stiff_chain_takes_no_merged_step():
    config = FlapperConfig(links=8).with_dimensionless(1.0, 1.3)
    stepper = chain.ChainStepper(config)
    period_means(stepper, 2)
    assert stepper.snaps == 0 and stepper._snap is None


def test_a_state_out_of_the_model_is_refused():
    config = FlapperConfig(links=3).with_dimensionless(1.0, 1.3)
    stepper = chain.ChainStepper(config)
    x, w, sums = stepper.link_angles, np.zeros(3), np.zeros(3)
    stepper.check_state(x, w, sums)
    for bad in (np.array([0.1, math.nan, 0.2]), np.array([0.1, 0.2, 1.6])):
        with pytest.raises(UnphysicalState):
            stepper.check_state(bad, w, sums)
    with pytest.raises(UnphysicalState):
        stepper.check_state(x, w, np.array([0.0, math.inf, 0.0]))
