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
Every value inside the declared ranges either is refused with a reason or runs (issue 10).

Random draws (``parameter_draws``) against the node's own validation and the core, many in
this process, and a few through the real ``sim`` node as ``ros2 param set`` sends them.  A
longer run: ``bench/bench_parameter_property.py``.
"""

from __future__ import annotations

import math
import random

from flapper_ros.core.parameters import BY_NAME, CHAIN_FIELDS, FlapperConfig
from flapper_ros.core.sim_settings import SimSettings
from flapper_ros.core.stepper import orbit_violation, Stepper, UnphysicalState
from flapper_ros.core.thrust import mean_thrust
from flapper_ros.studies.sweep import core_task, Point
from parameter_draws import draw_value, run_case
from probes import FAST, NODE, start, when
import pytest

# Draws in this process; each runs a period, or at most MAX_STEPS steps.
DRAWS = 400
MAX_STEPS = 3000


def test_random_values_in_range_are_refused_with_a_reason_or_run():
    rng = random.Random(20261215)
    outcomes = {'rejected': 0, 'ran': 0}
    for _ in range(DRAWS):
        outcome, _ = run_case(rng, MAX_STEPS)
        outcomes[outcome] += 1
    # Both branches are exercised, or the property says little.
    assert outcomes['ran'] >= DRAWS // 4 and outcomes['rejected'] >= DRAWS // 10, outcomes


@pytest.mark.parametrize('values,reason', [
    ({'gamma0': math.pi / 2}, 'Parameter gamma0 out of range'),
    ({'C_F': 1e-320}, 'force scale of the granular model'),
    ({'medium': 'viscous', 'xi_perp': 1e-320}, 'force scale of the viscous model'),
    ({'C_F': 1e-300}, 'K_g = stiffness / torque scale must be <= 1e+12'),
    ({'amplitude': 1e3, 'stiffness': 2e-4}, 'time_step must resolve the stroke'),
    ({'frequency': 1e-300}, 'time_step must be >= period / 1e+09'),
])
def test_the_values_that_broke_the_node_are_refused_with_the_rule(values, reason):
    defaults = {name: row.default for name, row in BY_NAME.items()}
    with pytest.raises(ValueError, match=reason.replace('+', r'\+')):
        SimSettings.from_values({**defaults, **values})


def test_a_step_beyond_the_models_bounds_faults_and_leaves_the_state():
    # b = 1e4, K_g = 1e-3 at 1 ms: 63 rod lengths of travel per step; main published
    # theta = -45 rad after a first step to -76 rad.
    config = FlapperConfig(amplitude=1e3, stiffness=2e-4)
    assert config.b == pytest.approx(1e4) and config.K == pytest.approx(1e-3)
    stepper = Stepper(config)
    before = (stepper.theta, stepper.theta_dot, stepper.time, stepper.steps)
    with pytest.raises(UnphysicalState, match='beyond the 1.5708 rad the torque balance'):
        stepper.step(1e-3)
    assert (stepper.theta, stepper.theta_dot, stepper.time, stepper.steps) == before
    assert stepper.failures == 1
    # Resolved (1e-6 s: 0.06 rod lengths a step), the same flapper stays within pi/2.
    for _ in range(2000):
        stepper.step(1e-6)
        assert abs(stepper.theta) <= math.pi / 2


def test_random_values_through_the_node(spawn, probe):  # noqa: F811
    # As `ros2 param set` sends them, one at a time, to a paused node stepped a period (at
    # most 2000 steps) after each accepted one; a refused one leaves the old value.
    start(spawn, probe, '--paused', '--ros-args', *FAST)
    rng = random.Random(10)
    # publish_clock stays on: the probe follows the node's progress on /clock (that it
    # switches /clock off and on is test_urdf's).  The chain's rows are test_sim_chain's: a
    # granular chain of many links takes the core up to a minute to start (its orbit).
    names = [n for n in BY_NAME if n not in ('real_time_factor', 'step_count', 'publish_clock',
                                             *CHAIN_FIELDS)]
    accepted = 0
    for _ in range(16):
        name = rng.choice(names)
        value = draw_value(BY_NAME[name], rng)
        old = probe.get(name)[name]
        result = probe.set_parameter(name, value)
        if not result.successful:
            assert result.reason
            assert probe.get(name)[name] == old
        else:
            accepted += 1
        values = probe.get('frequency', 'time_step')
        period = math.ceil(1.0 / (values['frequency'] * values['time_step']))
        assert probe.set_parameter('step_count', min(period, 2000)).successful
        response = probe.trigger('step')
        assert response.success, (name, value, response.message)
        _, clock = when(response.message)
        probe.spin_until(lambda: probe.latest_stamp() == pytest.approx(clock, abs=1e-9))
    states = probe.received['/joint_states']
    thrusts = probe.received[f'{NODE}/thrust']
    assert states and thrusts
    for m in states:
        assert all(math.isfinite(v) for v in (*m.position, *m.velocity, *m.effort)), m
    for m in thrusts:
        w = m.wrench
        assert all(math.isfinite(v) for v in (w.force.x, w.force.y, w.torque.z)), m
    assert accepted >= 4


def test_sweep_reports_the_unresolvable_flapper_as_an_error_row():
    (row,) = core_task([Point('granular', 1e4, 1e-3)], 1e-6)
    assert row['status'].startswith('failed: SolverError')
    assert math.isnan(row['mean_thrust'])


@pytest.mark.parametrize('medium,b,K', [('granular', 1.0, 1.3), ('viscous', 1.0, 0.2)])
def test_an_orbit_beyond_the_models_bounds_is_a_violation(medium, b, K):
    state = mean_thrust(medium, b, K, rtol=1e-4)
    assert orbit_violation(medium, b, K, state.mean_thrust, state.theta_amplitude) is None
    # The bounds: pi/2 granular, b / (2 K) viscous (the band the spring confines it to).
    bound = math.pi / 2 if medium == 'granular' else b / (2.0 * K)
    assert state.theta_amplitude < bound
    assert 'beyond' in orbit_violation(medium, b, K, state.mean_thrust, 1.01 * bound)
    assert 'not finite' in orbit_violation(medium, b, K, math.nan, state.theta_amplitude)


def test_a_viscous_flapper_near_gamma0_pi_2_switches_to_granular_and_runs():
    # On main gamma0 = pi/2 ran in a viscous medium (unused there) and killed the node when
    # switched to granular; now pi/2 is refused and the largest float below it runs.
    defaults = {name: row.default for name, row in BY_NAME.items()}
    with pytest.raises(ValueError, match='Parameter gamma0 out of range'):
        SimSettings.from_values({**defaults, 'medium': 'viscous', 'gamma0': math.pi / 2})
    gamma0 = math.nextafter(math.pi / 2, 0.0)
    viscous = SimSettings.from_values({**defaults, 'medium': 'viscous', 'gamma0': gamma0})
    stepper = Stepper(viscous.config)
    for _ in range(300):
        stepper.step(viscous.time_step)
    granular = SimSettings.from_values({**defaults, 'medium': 'granular', 'gamma0': gamma0})
    stepper.reconfigure(granular.config)
    for _ in range(1000):
        stepper.step(granular.time_step)
    assert stepper.period_mean is not None and math.isfinite(stepper.period_mean.force_x)
