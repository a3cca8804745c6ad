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
The commanded drive of :mod:`flapper_ros.core.commanded`, against the waveform stepper.

A sine streamed as samples must give the waveform's motion and period means (the same
model, the drive given by samples instead of a formula); bad samples are refused and
counted and leave the path alone; past its last sample the drive holds.
"""

from __future__ import annotations

import math

from flapper_ros.core.commanded import CommandedStepper, drive_limits, DrivePath, SPEED_SLACK
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper
import pytest

DT = 1e-3


def waveform_means(config: FlapperConfig, periods: int) -> list[float]:
    stepper = Stepper(config)
    means = []
    while stepper.periods < periods:
        before = stepper.periods
        stepper.advance(DT, 10 ** 6)
        if stepper.periods != before:
            means.append(stepper.period_mean.force_x)
    return means


def stream_sine(stepper: CommandedStepper, config: FlapperConfig, steps: int, rate: float,
                velocities: bool = True, lead: float = 0.05) -> list[float]:
    """
    Step with sine samples sent ``lead`` ahead; return the cycle means' force_x.

    The sine starts at the first sample, ``1 / rate``, from 0 rising (as drive_sine's).
    """
    a, omega = config.amplitude, config.omega
    k, means = 1, []
    for _ in range(steps):
        while k / rate <= stepper.time + lead:
            t = k / rate
            phase = omega * (t - 1.0 / rate)
            v = a * omega * math.cos(phase) if velocities else None
            assert stepper.offer(t, a * math.sin(phase), v) is None
            k += 1
        before = stepper.periods
        stepper.step(DT)
        if stepper.periods != before:
            means.append(stepper.period_mean.force_x)
    return means


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
def test_a_sine_of_samples_gives_the_waveforms_period_means(medium):
    config = FlapperConfig(medium=medium)
    expected = waveform_means(config, 4)[-1]
    stepper = CommandedStepper(config)
    # Cubic Hermite through samples with their velocities, 100 a period.
    means = stream_sine(stepper, config, 4200, rate=100.0)
    # Cycles from the first upward crossing of y, at the first sample (t = 1/100; the path
    # from rest to it dips below 0): the first holds the transient from rest.
    assert len(means) == 4
    assert means[-1] == pytest.approx(expected, rel=1e-6)
    assert stepper.hinge_position == pytest.approx(
        config.amplitude * math.sin(config.omega * (stepper.time - 0.01)), abs=1e-6)
    assert stepper.path.refused == 0 and stepper.path.retimed == 0


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
def test_samples_without_velocities_are_joined_by_lines(medium):
    config = FlapperConfig(medium=medium)
    expected = waveform_means(config, 4)[-1]
    stepper = CommandedStepper(config)
    means = stream_sine(stepper, config, 4200, rate=1000.0, velocities=False)
    # The chords cut the sine's peaks by (omega h)^2 / 8 = 5e-6 of the amplitude.
    assert means[-1] == pytest.approx(expected, rel=1e-3)
    # Piecewise linear: between two samples the velocity is the chord's.
    stepper = CommandedStepper(config)
    assert stepper.offer(0.05, 0.002, None) is None
    for _ in range(10):
        stepper.step(DT)
        assert stepper.hinge_velocity == pytest.approx(0.002 / 0.05)
        assert stepper.hinge_position == pytest.approx(0.002 * stepper.time / 0.05)


def test_bad_samples_are_refused_counted_and_leave_the_path_alone():
    config = FlapperConfig()
    limits = drive_limits(config)
    stepper = CommandedStepper(config)
    assert stepper.offer(0.1, 0.01, 0.0) is None
    stepper.step(DT)
    bad = [
        (0.2, math.nan, None, 'not finite'),
        (0.2, 0.0, math.inf, 'not finite'),
        (0.2, 1.01 * limits.position, None, 'beyond the travel'),
        (0.2, 0.0, 1.01 * limits.velocity, 'beyond the velocity limit'),
        (0.05, 0.0, None, 'not after the previous'),
        (math.nan, 0.0, None, 'stamp not finite'),
        # A jump: 0.01 to -0.09 m in 2 ms, 50 m/s.
        (0.102, -0.09, None, 'too fast'),
    ]
    for stamp, position, velocity, why in bad:
        reason = stepper.offer(stamp, position, velocity)
        assert reason is not None and why in reason, (why, reason)
    assert stepper.path.refused == len(bad) and stepper.path.accepted == 1
    assert stepper.path.last_refusal is not None and 'too fast' in stepper.path.last_refusal
    # The path is the accepted sample's: the drive gets to 0.01 m at 0.1 s, then holds.
    while stepper.time < 0.15:
        stepper.step(DT)
    assert stepper.hinge_position == pytest.approx(0.01)
    assert stepper.hinge_velocity == 0.0 and stepper.path.holding
    assert math.isfinite(stepper.theta) and stepper.failures == 0


@pytest.mark.parametrize('medium', ['granular', 'viscous'])
def test_a_stale_stream_holds_the_last_position_at_rest(medium):
    config = FlapperConfig(medium=medium)
    stepper = CommandedStepper(config)
    # The last sample: 0.31 s (sent 20 ms ahead of the last step, from 0.299 s), phase
    # omega (0.31 - 0.01).
    stream_sine(stepper, config, 300, rate=100.0, lead=0.02)
    last = config.amplitude * math.sin(config.omega * 0.3)
    while stepper.time < 0.6:
        stepper.step(DT)
        if stepper.time > 0.3105:
            assert stepper.hinge_position == pytest.approx(last, abs=1e-12)
            assert stepper.hinge_velocity == 0.0
    theta = stepper.theta
    stepper.step(DT)
    if medium == 'granular':
        # Rate-independent: a drive at rest leaves the rod where it is.
        assert stepper.theta == pytest.approx(theta, abs=1e-12)
    else:
        # The spring relaxes the rod through the fluid: |theta| falls.
        assert abs(stepper.theta) < abs(theta)


def test_a_late_sample_is_due_one_stream_interval_from_now_and_the_delay_stays():
    stepper = CommandedStepper(FlapperConfig())
    for _ in range(100):
        stepper.step(DT)
    now = stepper.time
    # Stamped 50 ms late, 10 ms after the previous (there is none: the approach rule).
    assert stepper.offer(now - 0.05, 0.0, 0.0) is None
    assert stepper.path.retimed == 1
    delay = stepper.path.delay
    assert delay >= 0.05
    # The next, 10 ms later by its stamp, is due 10 ms later: the spacing is kept.
    assert stepper.offer(now - 0.04, 0.001, 0.0) is None
    assert stepper.path.retimed == 1 and stepper.path.delay == delay
    # A sample far from the held drive, stamped too soon to reach: reached at the limit.
    path = DrivePath(drive_limits(FlapperConfig()))
    assert path.offer(0.001, 0.09, None, DT) is None and path.retimed == 1
    limit = drive_limits(FlapperConfig()).velocity
    assert 0.09 / limit <= path.delay + 0.001 <= 1.6 * 0.09 / limit


def test_limits_are_the_waveforms_and_the_granular_effort_is_reached():
    config = FlapperConfig()
    limits = drive_limits(config)
    assert limits.position == config.amplitude
    assert limits.velocity == pytest.approx(config.amplitude * config.omega)
    stepper = Stepper(config)
    peak = 0.0
    while stepper.periods < 3:
        stepper.advance(DT, 1)
        peak = max(peak, abs(stepper.wrench().force_y))
    # The yield force of the rod moving broadside; the flexible rod turns as it passes
    # theta = 0 and stays below it, a stiff one reaches it.
    assert 0.5 * limits.effort < peak <= limits.effort * (1 + 1e-9)
    stiff = config.replace(stiffness=1000 * config.stiffness)
    stepper, peak = Stepper(stiff), 0.0
    while stepper.periods < 2:
        stepper.advance(DT, 1)
        peak = max(peak, abs(stepper.wrench().force_y))
    assert peak == pytest.approx(drive_limits(stiff).effort, rel=1e-2)
    viscous = FlapperConfig(medium='viscous')
    stepper, peak = Stepper(viscous), 0.0
    while stepper.periods < 3:
        stepper.advance(DT, 1)
        peak = max(peak, abs(stepper.wrench().force_y))
    assert 0.1 * drive_limits(viscous).effort < peak <= drive_limits(viscous).effort


def test_the_speed_slack_covers_hermite_overshoot_at_ten_samples_a_period():
    config = FlapperConfig()
    stepper = CommandedStepper(config)
    stream_sine(stepper, config, 2000, rate=10.0, lead=0.2)
    assert stepper.path.refused == 0
    assert SPEED_SLACK < 0.1
