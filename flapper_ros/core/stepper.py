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
A fixed-step integrator of one flapper in SI units, for a timer-driven node.

``Stepper.step(dt)`` advances the rod angle and the actuation phase by ``dt`` seconds with the
L-stable Radau IIA method of :mod:`flapper_ros.core.dynamics` (global error ``O(dt^3)``).  A step
is split at the turning points of the driven end, where the granular force changes direction
and the rate variable jumps, and at the end of each actuation period, so that every period's
mean wrench is integrated exactly over that period.  Parameters changed with
:meth:`Stepper.reconfigure` take effect from the next step: the phase is carried over, so the
actuation stays continuous in phase when amplitude or frequency change.
"""

from __future__ import annotations

import math
from typing import Iterator, NamedTuple

from flapper_ros.core.dynamics import History, integrate, SolverError, stroke_sign, turn_stroke
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import config_model
from flapper_ros.core.waveform import SINE

__all__ = ['SolverError', 'step_pieces', 'StepPiece', 'Stepper', 'UnphysicalState', 'Wrench']

TWO_PI = 2.0 * math.pi
# Phases at which a step is split: the turning points of the driven end, and the period end.
_BOUNDARIES = (0.5 * math.pi, 1.5 * math.pi, TWO_PI)


class StepPiece(NamedTuple):
    """One piece of a step between boundaries of the drive phase (see :func:`step_pieces`)."""

    start: float                # drive phase at its start
    h: float                    # its length in drive phase
    end: float                  # drive phase at its end, 0 after a whole period
    boundary: float | None      # the boundary it reaches (pi/2, 3 pi/2, 2 pi), or None


def step_pieces(phase: float, span: float) -> Iterator[StepPiece]:
    """
    Split a step of ``span`` in drive phase from ``phase`` at the turns and the period's end.

    The pieces run up to each turning point of the driven end (``pi/2``, ``3 pi/2``) and to
    the period's end (``2 pi``, after which the phase restarts at 0), the last one ending
    short of a boundary unless it reaches one.  A boundary closer than ``1e-9 span`` counts
    as reached: the phase, a sum of many steps, carries rounding, and a period must not end
    one step late because of it.  The rigid stepper and the chain's walk a step the same way.
    """
    remaining = span
    slack = 1e-9 * remaining
    while remaining > slack:
        boundary = next(b for b in _BOUNDARIES if b > phase)
        h = boundary - phase
        reached = remaining >= h - slack
        if not reached:
            h = remaining
        remaining -= h
        if reached:
            end = 0.0 if boundary == TWO_PI else boundary
            yield StepPiece(phase, h, end, boundary)
        else:
            end = phase + h
            yield StepPiece(phase, h, end, None)
        phase = end


# A granular rod never passes theta = +-pi/2 (see Stepper.check_state); what a step may
# overstep that by through rounding alone.
_ANGLE_SLACK = 1e-9
# Radau IIA's stability function dips to about -0.1 for coarse steps: a step may overshoot
# the angle it relaxes towards by a tenth of the way, so the viscous bound allows a fifth.
_OVERSHOOT = 1.2


class UnphysicalState(SolverError):
    """A step ended outside the bounds the model itself sets; the state is left unchanged."""


def orbit_violation(medium: str, b: float, K: float, mean_thrust: float,  # noqa: N803
                    theta_amplitude: float, peak_velocity: float = 1.0) -> str | None:
    """
    Say why a periodic steady state breaks the model's bounds, or return ``None``.

    The same bounds as :meth:`Stepper.angle_bound`: a granular orbit within ``pi/2``, a
    viscous one within ``b v / (2 K_v)`` (its invariant band; ``v`` the waveform's
    ``peak_velocity``, 1 for the sine); ``F`` and the amplitude finite.
    """
    if not (math.isfinite(mean_thrust) and math.isfinite(theta_amplitude)):
        return f'not finite: F = {mean_thrust!r}, theta amplitude = {theta_amplitude!r}'
    bound = (0.5 * math.pi if medium == 'granular'
             else 0.5 * abs(b) * peak_velocity / K) + _ANGLE_SLACK
    if theta_amplitude > bound:
        return (f'theta amplitude {theta_amplitude:.6g} rad beyond the {bound:.6g} rad the '
                'torque balance allows')
    return None


class Wrench(NamedTuple):
    """
    Force of the medium on the rod [N] and its torque about the hinge [N m].

    Frame: ``x`` along the rod at rest, ``y`` along the actuation; ``torque`` about ``z``.
    """

    force_x: float
    force_y: float
    torque: float


class Stepper:
    """Integrate ``theta(t)`` of one flapper; all quantities SI unless named otherwise."""

    def __init__(self, config: FlapperConfig) -> None:
        self.steps = 0
        self.solver_iterations = 0
        self.failures = 0
        self._config = config
        self._model = config_model(config)
        self.reset()

    # --- state ---------------------------------------------------------------------------

    def reset(self) -> None:
        """Return to time 0, phase 0 and ``theta = config.initial_angle``."""
        self.time = 0.0
        self.phase = 0.0
        self.periods = 0
        self.period_mean: Wrench | None = None
        self._sums = [0.0, 0.0, 0.0]
        self._period_time = 0.0
        self._settle(self._config.initial_angle)

    def _settle(self, theta: float) -> None:
        """Put the rod at ``theta`` (limited to what the medium holds) and solve its rate."""
        model = self._model
        self._sigma = stroke_sign(self.phase) if model.strokes else 1.0
        x = model.admissible(self._sigma * theta)
        self._w, used = model.solve(self.phase, x, getattr(self, '_w', 0.0))
        self.solver_iterations += used
        self._x = x
        self._history: History | None = None

    @property
    def config(self) -> FlapperConfig:
        return self._config

    def reconfigure(self, config: FlapperConfig) -> None:
        """Use ``config`` from the next step on, keeping phase, angle and period sums."""
        model = config_model(config)
        theta = self.theta
        previous = self._config, self._model
        self._config, self._model = config, model
        try:
            self._settle(theta)
        except SolverError:
            self._config, self._model = previous
            raise

    @property
    def b(self) -> float:
        return self._model.b

    @property
    def K(self) -> float:  # noqa: N802 (the paper's name)
        return self._model.K

    @property
    def theta(self) -> float:
        """Rod angle from the rest direction [rad]."""
        return self._sigma * self._x

    @property
    def theta_dot(self) -> float:
        """Angular velocity of the rod [rad/s]."""
        model = self._model
        return self._config.omega * self._sigma * model.rate(self.phase) * self._w

    @property
    def hinge_position(self) -> float:
        """Displacement of the driven end along ``y`` [m]."""
        drive = self._model.waveform
        y = math.sin(self.phase) if drive == SINE else float(drive.position(self.phase))
        return self._config.amplitude * y

    @property
    def hinge_velocity(self) -> float:
        """Velocity of the driven end along ``y`` [m/s]."""
        drive = self._model.waveform
        v = math.cos(self.phase) if drive == SINE else drive.velocity(self.phase)
        return self._config.amplitude * self._config.omega * v

    @property
    def spring_torque(self) -> float:
        """Torque of the spring on the rod [N m]."""
        return -self._config.stiffness * self.theta

    def wrench(self) -> Wrench:
        """Return the medium's force on the rod and its torque about the hinge, now."""
        fx, fy, tq = self._model.forces(self.phase, self._x, self._w, self._sigma)
        scale = self._config.force_scale
        return Wrench(fx * scale, fy * scale, tq * scale * self._config.length)

    # --- bounds ---------------------------------------------------------------------------

    def angle_bound(self, theta: float) -> float:
        """
        Return the largest ``|theta|`` [rad] the model allows one step after ``theta``.

        Granular (eq. 2.7): ``J(phi, w)`` depends on ``phi`` through ``cos phi`` and
        ``|sin phi|``, and at ``phi = +-pi/2`` the torque balance makes ``w`` carry ``phi``
        back, so a rod within ``[-pi/2, pi/2]`` (where ``initial_angle`` puts it) stays there.
        Viscous (eq. 3.1): beyond ``|theta| = b v / (2 K_v)`` (``v = max |Y'|`` of the
        waveform, 1 for the sine) the spring outweighs the drag and ``|theta|`` falls, so it
        never exceeds ``max(|theta|, b v / (2 K_v))``.
        """
        model = self._model
        if model.strokes:
            return 0.5 * math.pi + _ANGLE_SLACK
        band = 0.5 * model.b * model.waveform.peak_velocity / model.K
        return _OVERSHOOT * max(abs(theta), band) + _ANGLE_SLACK

    def check_state(self, theta_before: float, theta: float, theta_dot: float,
                    sums: list[float]) -> None:
        """
        Raise :class:`UnphysicalState` if a step from ``theta_before`` ended out of bounds.

        A step far too coarse for the motion (the driven end travelling many rod lengths
        in one step) can land Newton's method on a spurious root of the collocation
        equations, angles of tens of radians; that must stop the run, not be published.
        """
        if not all(math.isfinite(v) for v in (theta, theta_dot, *sums)):
            raise UnphysicalState(f'the state is not finite: theta = {theta!r} rad, '
                                  f'theta_dot = {theta_dot!r} rad/s, period sums = {sums!r}')
        bound = self.angle_bound(theta_before)
        if abs(theta) > bound:
            raise UnphysicalState(
                f'theta = {theta:.6g} rad after a step from {theta_before:.6g} rad, beyond '
                f'the {bound:.6g} rad the torque balance allows (time_step too coarse for '
                f'b = {self.b:.6g}, K = {self.K:.6g}?)')

    # --- stepping ------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """
        Advance ``dt`` seconds.

        :raises ValueError: if ``dt`` is not finite and > 0.
        :raises SolverError: if the torque balance fails, or (:class:`UnphysicalState`) the
            step ends beyond the model's bounds; the state is then left unchanged.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        config, model = self._config, self._model
        omega = config.omega
        force_scale, torque_scale = config.force_scale, config.force_scale * config.length
        phase, x, w, sigma = self.phase, self._x, self._w, self._sigma
        history = self._history
        sums, period_time = list(self._sums), self._period_time
        periods, period_mean = self.periods, self.period_mean
        iterations = 0
        try:
            for start, h, phase, boundary in step_pieces(phase, omega * dt):
                x, w, used, (fx, fy, tq), history = integrate(model, start, x, w, (h,), sigma,
                                                              history=history)
                iterations += used
                # Integrals over the phase; divide by omega for seconds.
                sums[0] += fx * force_scale / omega
                sums[1] += fy * force_scale / omega
                sums[2] += tq * torque_scale / omega
                period_time += h / omega
                if boundary is None:
                    continue
                if boundary == TWO_PI:
                    periods += 1
                    period_mean = Wrench(*(s / period_time for s in sums))
                    sums, period_time = [0.0, 0.0, 0.0], 0.0
                if model.strokes and boundary != TWO_PI:
                    # The driven end turns: the next stroke starts.
                    sigma, x, w, used = turn_stroke(model, phase, x, sigma)
                    iterations += used
                    history = None  # the rate jumps: nothing to extrapolate from
            theta_dot = omega * sigma * model.rate(phase) * w
            self.check_state(self.theta, sigma * x, theta_dot, sums)
        except SolverError:
            self.failures += 1
            raise
        self.phase, self._x, self._w, self._sigma = phase, x, w, sigma
        self._history = history
        self._sums, self._period_time = sums, period_time
        self.periods, self.period_mean = periods, period_mean
        self.time += dt
        self.steps += 1
        self.solver_iterations += iterations
