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

"""Drive waveforms: their shape, and the mean thrust against independent computations."""

import math

from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.thrust import make_model, mean_thrust
from flapper_ros.core.waveform import SINE, Waveform
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

WAVES = [Waveform('sine'), Waveform('triangle'), Waveform('tanh', 0.5), Waveform('tanh', 3.0),
         Waveform('tanh', 20.0)]


@pytest.mark.parametrize('wave', WAVES, ids=str)
def test_waveform_is_half_wave_symmetric_monotone_and_its_velocity_is_its_derivative(wave):
    t = np.linspace(-0.5 * math.pi, 0.5 * math.pi, 2001)
    y = wave.position(t)
    assert y[0] == pytest.approx(-1.0, abs=1e-12) and y[-1] == pytest.approx(1.0, abs=1e-12)
    # Monotone (at large shapes tanh rounds to +-1 towards the ends: not strictly there).
    assert np.all(np.diff(y) >= 0.0) and np.all(np.diff(y[np.abs(y) < 0.999]) > 0.0)
    np.testing.assert_allclose(wave.position(t + math.pi), -y, atol=1e-12)
    inside = np.abs(y) < 0.99
    np.testing.assert_allclose(wave.phase_of(y[inside]), t[inside], atol=1e-7)
    # Y' against a central difference of Y, away from the triangle's corners.
    inner = t[5:-5]
    h = 1e-6
    numeric = (wave.position(inner + h) - wave.position(inner - h)) / (2.0 * h)
    exact = np.array([wave.velocity(float(v)) for v in inner])
    np.testing.assert_allclose(exact, numeric, atol=1e-6 * max(1.0, wave.shape))


def test_triangle_velocity_at_a_turning_point_is_that_of_the_stroke_it_ends():
    wave = Waveform('triangle')
    for turn, before in ((0.5 * math.pi, 1.0), (1.5 * math.pi, -1.0)):
        for t in (turn, np.nextafter(turn, 10.0), np.nextafter(turn, 0.0)):
            assert wave.velocity(float(t)) == before * 2.0 / math.pi


def test_waveform_arguments_are_validated():
    for args in (('square',), ('tanh', -1.0), ('tanh', math.nan), ('tanh', 1e3),
                 ('triangle', 1.0)):
        with pytest.raises(ConfigurationError):
            Waveform(*args)
    assert Waveform.parse('tanh:2.5') == Waveform('tanh', 2.5)
    assert Waveform.parse('tanh', 4.0) == Waveform('tanh', 4.0)
    assert Waveform.parse('sine') == SINE
    with pytest.raises(ConfigurationError):
        Waveform.parse('tanh:x')


@pytest.mark.parametrize('medium, b, K', [
    ('granular', 1.0, 1.3), ('granular', 2.0, 0.3), ('viscous', 1.0, 0.3)])
def test_the_sine_path_is_unchanged(medium, b, K):  # noqa: N803
    # The default and an explicit sine (and a tanh of shape 0, the same velocity) take the
    # same arithmetic: equal to the last bit, not merely close.
    default = mean_thrust(medium, b, K, rtol=1e-8)
    assert mean_thrust(medium, b, K, rtol=1e-8, waveform=SINE) == default
    assert mean_thrust(medium, b, K, rtol=1e-8,
                       waveform=Waveform('tanh', 0.0)).mean_thrust == default.mean_thrust
    if medium == 'granular':
        default_stroke = stroke_thrust(K, [b], rtol=1e-8)
        assert stroke_thrust(K, [b], rtol=1e-8, waveform=SINE) == default_stroke


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
def test_tanh_family_tends_to_the_sine_as_its_shape_vanishes(medium):
    sine = mean_thrust(medium, 1.0, 1.3, rtol=1e-10).mean_thrust
    gaps = [abs(mean_thrust(medium, 1.0, 1.3, rtol=1e-10,
                            waveform=Waveform('tanh', s)).mean_thrust - sine)
            for s in (0.2, 0.1, 0.05)]
    # Y = sin t + O(s^2): the gap falls fourfold per halving of s.
    for coarse, fine in zip(gaps, gaps[1:]):
        assert 3.5 <= coarse / fine <= 4.5
    assert gaps[-1] < 1e-2 * abs(sine)


def _granular_path(model, phi0, length):
    """phi(s) from phi0 over the driven end's travel, by scipy from the core's torque balance."""
    def slope(_, phi):
        return [model.solve(0.0, float(phi[0]), 0.0)[0]]
    return solve_ivp(slope, (0.0, length), [phi0], method='LSODA', rtol=1e-11, atol=1e-13,
                     dense_output=True)


@pytest.mark.parametrize('b, K', [(1.0, 0.3), (1.0, 1.3), (2.0, 4.0)])
def test_granular_triangle_thrust_is_the_travel_average_of_the_thrust_density(b, K):  # noqa: N803
    # Independent of the core's integrators: the orbit by shooting on phi(2b; phi0) = -phi0
    # with scipy's LSODA along the path, and F as the plain average of -F_x over the travel
    # (constant speed 2b/pi: dt = pi ds / (2b)), by adaptive quadrature.
    model = make_model('granular', b, K)
    limit = 0.999 * model.medium.max_torque / K

    def mismatch(phi0):
        return _granular_path(model, phi0, 2.0 * b).sol(2.0 * b)[0] + phi0

    phi0 = brentq(mismatch, 1e-6, min(limit, 0.5 * math.pi), xtol=1e-13)
    path = _granular_path(model, phi0, 2.0 * b)

    def density(s):
        phi = float(path.sol(s)[0])
        return -model.forces(0.0, phi, model.solve(0.0, phi, 0.0)[0], 1.0)[0]

    average = quad(density, 0.0, 2.0 * b, limit=200, epsabs=1e-12, epsrel=1e-11)[0] / (2.0 * b)
    triangle = Waveform('triangle')
    direct = mean_thrust('granular', b, K, rtol=1e-8, waveform=triangle)
    stroke = stroke_thrust(K, [b], rtol=1e-8, waveform=triangle)[0]
    assert direct.mean_thrust == pytest.approx(average, rel=1e-6)
    assert stroke.mean_thrust == pytest.approx(average, rel=1e-6)
    assert direct.theta_amplitude == pytest.approx(phi0, rel=1e-6)


@pytest.mark.parametrize('wave', WAVES[1:], ids=str)
@pytest.mark.parametrize('K', [0.1, 1.3, 10.0])
def test_stroke_method_matches_direct_time_integration(wave, K):  # noqa: N803
    # Two methods that share only the torque balance: Radau IIA in t with the waveform's
    # velocity, and the tabulated stroke in y with the waveform's time weights.
    direct = mean_thrust('granular', 1.0, K, rtol=1e-8, waveform=wave)
    stroke = stroke_thrust(K, [0.5, 1.0], rtol=1e-8, waveform=wave)[1]
    assert stroke.mean_thrust == pytest.approx(direct.mean_thrust, rel=1e-6)
    # The orbit is the path's, whatever the time spent along it.
    sine = mean_thrust('granular', 1.0, K, rtol=1e-8)
    assert direct.theta_amplitude == pytest.approx(sine.theta_amplitude, rel=1e-6)


@pytest.mark.parametrize('wave', [Waveform('triangle'), Waveform('tanh', 3.0)], ids=str)
def test_viscous_waveform_thrust_against_scipy(wave):
    # Eq. 3.1 with the waveform's velocity, integrated by scipy (each quarter period apart,
    # so the triangle's velocity jumps at a piece's end), the orbit by the half-wave symmetry.
    b, K = 1.0, 0.3  # noqa: N806
    model = make_model('viscous', b, K, waveform=wave)

    def rhs(t, y):
        theta = y[0]
        v = b * wave.velocity(t)
        return [-3.0 * (K * theta + 0.5 * v * math.cos(theta)), model.forces(
            t, theta, -3.0 * (K * theta + 0.5 * v * math.cos(theta)), 1.0)[0]]

    def half(theta0):
        y = [theta0, 0.0]
        for start in (0.0, 0.5 * math.pi):
            y = solve_ivp(rhs, (start, start + 0.5 * math.pi), y, method='DOP853',
                          rtol=1e-12, atol=1e-14).y[:, -1]
        return y

    theta0 = brentq(lambda x: half(x)[0] + x, -1.0, 1.0, xtol=1e-14)
    reference = -half(theta0)[1] / math.pi
    state = mean_thrust('viscous', b, K, rtol=1e-9, waveform=wave)
    assert state.mean_thrust == pytest.approx(reference, rel=1e-7)


def test_flapper_thrust_takes_the_waveform(capsys):
    from flapper_ros.cli.thrust import main
    import json

    assert main(['-b', '1', '-K', '1.3', '--waveform', 'tanh:4', '--json']) == 0
    row = json.loads(capsys.readouterr().out)[0]
    assert row['waveform'] == 'tanh:4'
    assert row['mean_thrust'] == mean_thrust('granular', 1.0, 1.3,
                                             waveform=Waveform('tanh', 4.0)).mean_thrust
    with pytest.raises(SystemExit) as exit_:
        main(['-b', '1', '-K', '1.3', '--waveform', 'square'])
    assert exit_.value.code == 2


def test_tanh_family_tends_to_the_square_wave_limit():
    # As S grows the end rests at -b and then at b, half a period each: F tends to the mean
    # of the thrust densities at the two ends of the (path-only) orbit, -F_x at phi0 and at
    # -phi0, computed here from the core's torque balance and forces alone.
    b, K = 1.0, 1.3  # noqa: N806
    model = make_model('granular', b, K)
    phi0 = mean_thrust('granular', b, K, rtol=1e-9).theta_amplitude

    def density(phi):
        return -model.forces(0.0, phi, model.solve(0.0, phi, 0.0)[0], 1.0)[0]

    square = 0.5 * (density(phi0) + density(-phi0))
    gaps = [square - stroke_thrust(K, [b], rtol=1e-8, waveform=Waveform('tanh', s))[0]
            .mean_thrust for s in (12.5, 25.0, 50.0)]
    assert all(g > 0.0 for g in gaps)
    # The end leaves its rest within |t| ~ 1/S: the gap falls about twofold per doubling.
    for coarse, fine in zip(gaps, gaps[1:]):
        assert 1.6 <= coarse / fine <= 2.4


def test_sweep_carries_the_waveform_through_both_methods_and_resumes_per_waveform(tmp_path):
    from flapper_ros.studies.sweep import grid, sweep

    out = tmp_path / 'sweep.csv'
    wave = Waveform('tanh', 4.0)
    points = grid('granular', [0.5, 1.0, 2.0, 4.0], 1.3, waveform=wave)
    stroke = sweep(points, rtol=1e-8, method='stroke', output=out, progress=False,
                   workers=1)
    core = sweep(points, rtol=1e-8, method='core', progress=False, workers=1)
    for a, c in zip(stroke, core):
        assert a['waveform'] == c['waveform'] == 'tanh:4'
        assert a['mean_thrust'] == pytest.approx(c['mean_thrust'], rel=1e-6)
    # The sine's points are other points: resuming the same file computes them too.
    sine = sweep(grid('granular', [0.5, 1.0], 1.3), rtol=1e-8, method='stroke', output=out,
                 progress=False, workers=1)
    assert [r['waveform'] for r in sine] == ['sine', 'sine']
    assert sine[1]['mean_thrust'] == pytest.approx(
        mean_thrust('granular', 1.0, 1.3, rtol=1e-8).mean_thrust, rel=1e-6)
    assert sine[1]['mean_thrust'] < stroke[1]['mean_thrust']


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
@pytest.mark.parametrize('waveform, shape', [('triangle', 4.0), ('tanh', 3.0)])
def test_stepper_period_mean_matches_the_steady_thrust_for_each_waveform(
        medium, waveform, shape):
    # The SI stepper (what the sim node runs), started from rest and stepped at 1 ms,
    # settles on the periodic steady state that mean_thrust finds with the same waveform.
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Stepper
    from flapper_ros.core.thrust import steady_mean_thrust

    config = FlapperConfig(medium=medium, waveform=waveform, waveform_shape=shape)
    stepper = Stepper(config)
    for _ in range(8000):
        stepper.step(1e-3)
    assert -stepper.period_mean.force_x == pytest.approx(steady_mean_thrust(config), rel=1e-4)
    drive = config.drive
    phase = stepper.phase
    assert stepper.hinge_position == pytest.approx(
        config.amplitude * float(drive.position(phase)), abs=1e-15)
    assert stepper.hinge_velocity == pytest.approx(
        config.amplitude * config.omega * drive.velocity(phase), abs=1e-15)


def test_config_waveform_shape_applies_to_tanh_only():
    from flapper_ros.core.parameters import FlapperConfig

    assert FlapperConfig().drive == SINE
    assert FlapperConfig(waveform='triangle', waveform_shape=7.0).drive == Waveform('triangle')
    assert FlapperConfig(waveform='tanh', waveform_shape=7.0).drive == Waveform('tanh', 7.0)
    for bad in ({'waveform': 'square'}, {'waveform_shape': -1.0}, {'waveform_shape': 1e3}):
        with pytest.raises(ValueError):
            FlapperConfig(**bad)
