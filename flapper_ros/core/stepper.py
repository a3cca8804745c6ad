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
mean wrench is integrated exactly over that period (the period loop is
:class:`~flapper_ros.core.stepping.FlapperStepper`'s).  Parameters changed with
:meth:`Stepper.reconfigure` take effect from the next step: the phase is carried over, so the
actuation stays continuous in phase when amplitude or frequency change.

``Stepper.advance(dt, count)`` takes the steps that reach no boundary and need no fallback in
one compiled call (:func:`_plain_steps`), the others through ``step``, and ``Stepper.sample()``
reads the published state in one.  Both are compositions of the kernels the Python path calls
(:mod:`flapper_ros.core.rod_kernels`: ``predict``, ``radau_newton``, ``step_integrals``,
``stage_forces``, ``rod_rate``; here ``add_integrals`` and ``angle_bound_of``): one copy of
the arithmetic, so the two paths give the same numbers to the bit.
"""

from __future__ import annotations

import math
from typing import Iterator

from flapper_ros.core.dynamics import SolverError, stroke_sign, turn_stroke, ViscousModel
from flapper_ros.core.jit import kernel
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.rod_integration import History, integrate
from flapper_ros.core.rod_kernels import (_radau_newton, drive, GRANULAR, predict, rod_rate,
                                          stage_forces, step_integrals)
from flapper_ros.core.stepping import (next_boundary, Piece, PieceEnd, RodStepper,
                                       step_pieces, StepPiece, TWO_PI, UnphysicalState, Wrench)
from flapper_ros.core.thrust import config_model
from flapper_ros.core.waveform import SINE, SINE_CODE

__all__ = ['SolverError', 'step_pieces', 'StepPiece', 'Stepper', 'TWO_PI', 'UnphysicalState',
           'Wrench']

# A granular rod never passes theta = +-pi/2 (see Stepper.check_state); what a step may
# overstep that by through rounding alone.
ANGLE_SLACK = 1e-9
# Radau IIA's stability function dips to about -0.1 for coarse steps: a step may overshoot
# the angle it relaxes towards by a tenth of the way, so the viscous bound allows a fifth.
OVERSHOOT = 1.2


@kernel
def angle_bound_of(strokes: bool, band: float, theta: float) -> float:
    """
    Return the largest ``|theta|`` [rad] a step from ``theta`` may end at (see ``angle_bound``).

    ``strokes``: granular (within ``pi/2``); else viscous, with ``band`` the invariant band
    ``b v / (2 K_v)`` of the drive.
    """
    if strokes:
        return 0.5 * math.pi + ANGLE_SLACK
    return OVERSHOOT * max(abs(theta), band) + ANGLE_SLACK


@kernel
def within_bounds(theta: float, theta_dot: float, s0: float, s1: float, s2: float,
                  bound: float) -> bool:
    """Whether a step's end is finite (angle, rate, period sums) and ``|theta| <= bound``."""
    return (math.isfinite(theta) and math.isfinite(theta_dot) and math.isfinite(s0)
            and math.isfinite(s1) and math.isfinite(s2) and not abs(theta) > bound)


@kernel
def add_integrals(s0: float, s1: float, s2: float, fx: float, fy: float, tq: float,
                  force_scale: float, torque_scale: float, omega: float
                  ) -> tuple[float, float, float]:
    """Add a piece's dimensionless wrench integrals over the phase to the sums in SI (s)."""
    return (s0 + fx * force_scale / omega, s1 + fy * force_scale / omega,
            s2 + tq * torque_scale / omega)


# The model and the scales as the kernels take them (see Stepper._kernel_constants): the
# model's force_args (kernel_args and the drag ratio), the viscous angle band, omega, the
# force and torque scales.
KernelConstants = tuple[int, int, float, float, float, float, float, float, float, float,
                        float, float]


@kernel
def _wrench(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
            mu2: float, weight: float, drag_ratio: float, force_scale: float, length: float,
            phase: float, x: float, w: float, sigma: float) -> tuple[float, float, float]:
    fx, fy, tq = stage_forces(kind, wave, shape, b, K, mu2, weight, drag_ratio, phase, x, w,
                              sigma)
    return fx * force_scale, fy * force_scale, tq * force_scale * length


@kernel
def _sample(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
            mu2: float, weight: float, drag_ratio: float, omega: float, force_scale: float,
            length: float, amplitude: float, stiffness: float, phase: float, x: float,
            w: float, sigma: float) -> tuple[float, float, float, float, float, float, float,
                                             float]:
    """
    Return what :meth:`Stepper.sample` returns, by the kernels the properties call.

    ``(theta, theta_dot, hinge_position, hinge_velocity, spring_torque, force_x, force_y,
    torque)``; ``hinge_position`` only for the sine (the others' is not compiled), else 0.
    """
    theta = sigma * x
    theta_dot = rod_rate(kind, wave, shape, b, omega, sigma, phase, w)
    position = amplitude * math.sin(phase) if wave == SINE_CODE else 0.0
    velocity = drive(wave, shape, amplitude * omega, phase)
    fx, fy, tq = _wrench(kind, wave, shape, b, K, mu2, weight, drag_ratio, force_scale, length,
                         phase, x, w, sigma)
    return theta, theta_dot, position, velocity, -stiffness * theta, fx, fy, tq


@kernel
def _plain_steps(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                 mu2: float, weight: float, drag_ratio: float, band: float, omega: float,
                 force_scale: float, torque_scale: float, dt: float, count: int,
                 phase: float, x: float, w: float, sigma: float, history: bool,
                 hp: float, xa: float, xb: float, xc: float, g: float, wa: float,
                 s0: float, s1: float, s2: float, period_time: float, time: float
                 ) -> tuple[int, int, float, float, float, float, float, float, float, float,
                            float, float, float, float, float, float]:
    """
    Take up to ``count`` plain steps of :meth:`Stepper.step`, compiled.

    A plain step reaches no boundary of :func:`step_pieces`, converges in Newton's method on
    the stage rates (no halving, no fallback), does not carry ``phi`` through 0 (granular:
    no crossing quadrature) and passes :meth:`Stepper.check_state`.  At the first step that
    is not, this stops before it, for :meth:`Stepper.step` to take.  It calls the kernels
    the Python path calls, in its order, so the results are the same to the bit.

    :return: ``(steps, iterations, phase, x, w, hp, xa, xb, xc, g, wa, s0, s1, s2,
        period_time, time)``: the state after them, the history (``History``) valid if
        ``steps`` or ``history``.
    """
    granular = kind == GRANULAR
    taken = iterations = 0
    span = omega * dt
    slack = 1e-9 * span
    while taken < count:
        if next_boundary(phase, span, slack)[2]:
            break
        t0, x0, h = phase, x, span
        g1 = g2 = w
        if history:
            g1, g2 = predict(kind, wave, shape, b, K, t0, x0, w, h, hp, xa, xb, xc, g)
        ok, w1, w2, x1, x2, slope, used = _radau_newton(kind, wave, shape, b, K, mu2, weight,
                                                        t0, x0, h, g1, g2)
        if not ok or (granular and x0 * x2 < 0.0):
            break
        fx, fy, tq = step_integrals(kind, wave, shape, b, K, mu2, weight, drag_ratio, t0, h,
                                    x1, w1, x2, w2, sigma)
        # rod_integration.integrate adds each step's integrals to zeros.
        n0, n1, n2 = add_integrals(s0, s1, s2, 0.0 + fx, 0.0 + fy, 0.0 + tq, force_scale,
                                   torque_scale, omega)
        end = t0 + h
        theta_dot = rod_rate(kind, wave, shape, b, omega, sigma, end, w2)
        if not within_bounds(sigma * x2, theta_dot, n0, n1, n2,
                             angle_bound_of(granular, band, sigma * x0)):
            break
        phase, x, w = end, x2, w2
        history, hp, xa, xb, xc, g, wa = True, h, x0, x1, x2, slope, w1
        s0, s1, s2 = n0, n1, n2
        period_time += h / omega
        time += dt
        taken += 1
        iterations += used
    return (taken, iterations, phase, x, w, hp, xa, xb, xc, g, wa, s0, s1, s2, period_time,
            time)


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
             else 0.5 * abs(b) * peak_velocity / K) + ANGLE_SLACK
    if theta_amplitude > bound:
        return (f'theta amplitude {theta_amplitude:.6g} rad beyond the {bound:.6g} rad the '
                'torque balance allows')
    return None


class Stepper(RodStepper):
    """Integrate ``theta(t)`` of one flapper; all quantities SI unless named otherwise."""

    def __init__(self, config: FlapperConfig) -> None:
        self._start_counters()
        self._config = config
        self._model = config_model(config)
        self._constants = self._kernel_constants()
        self.reset()

    # --- state ---------------------------------------------------------------------------

    def reset(self) -> None:
        """Return to time 0, phase 0 and ``theta = config.initial_angle``."""
        self._start_period()
        self.phase = 0.0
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
        self._constants = self._kernel_constants()

    def _kernel_constants(self) -> KernelConstants:
        model, config = self._model, self._config
        if isinstance(model, ViscousModel):
            band = 0.5 * model.b * model.waveform.peak_velocity / model.K  # as angle_bound
        else:
            band = 0.0
        return (*model.force_args, band, config.omega, config.force_scale,
                config.force_scale * config.length)

    @property
    def theta(self) -> float:
        """Rod angle from the rest direction [rad]."""
        return self._sigma * self._x

    @property
    def theta_dot(self) -> float:
        """Angular velocity of the rod [rad/s]."""
        return rod_rate(*self._constants[:4], self._config.omega, self._sigma, self.phase,
                        self._w)

    @property
    def hinge_position(self) -> float:
        """Displacement of the driven end along ``y`` [m]."""
        drive_ = self._model.waveform
        y = math.sin(self.phase) if drive_ == SINE else float(drive_.position(self.phase))
        return self._config.amplitude * y

    @property
    def hinge_velocity(self) -> float:
        """Velocity of the driven end along ``y`` [m/s]."""
        config = self._config
        return drive(*self._constants[1:3], config.amplitude * config.omega, self.phase)

    @property
    def spring_torque(self) -> float:
        """Torque of the spring on the rod [N m]."""
        return -self._config.stiffness * self.theta

    def sample(self) -> tuple[float, float, float, float, float, Wrench]:
        """
        Return what a node publishes of the state now, in one compiled call.

        ``(theta, theta_dot, hinge_position, hinge_velocity, spring_torque, wrench())``,
        equal to the bit to those properties.
        """
        config = self._config
        (theta, theta_dot, position, velocity, torque, fx, fy, tq) = _sample(
            *self._constants[:8], config.omega, config.force_scale, config.length,
            config.amplitude, config.stiffness, self.phase, self._x, self._w, self._sigma)
        if self._constants[1] != SINE_CODE:
            position = self.hinge_position
        return theta, theta_dot, position, velocity, torque, Wrench(fx, fy, tq)

    def wrench(self) -> Wrench:
        """Return the medium's force on the rod and its torque about the hinge, now."""
        config = self._config
        return Wrench(*_wrench(*self._constants[:8], config.force_scale, config.length,
                               self.phase, self._x, self._w, self._sigma))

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
        return angle_bound_of(self._model.strokes, self._constants[8], theta)

    def check_state(self, theta_before: float, theta: float, theta_dot: float,
                    sums: list[float]) -> None:
        """
        Raise :class:`UnphysicalState` if a step from ``theta_before`` ended out of bounds.

        A step far too coarse for the motion (the driven end travelling many rod lengths
        in one step) can land Newton's method on a spurious root of the collocation
        equations, angles of tens of radians; that must stop the run, not be published.
        """
        bound = self.angle_bound(theta_before)
        if within_bounds(theta, theta_dot, sums[0], sums[1], sums[2], bound):
            return
        if not all(math.isfinite(v) for v in (theta, theta_dot, *sums)):
            raise UnphysicalState(f'the state is not finite: theta = {theta!r} rad, '
                                  f'theta_dot = {theta_dot!r} rad/s, period sums = {sums!r}')
        raise UnphysicalState(
            f'theta = {theta:.6g} rad after a step from {theta_before:.6g} rad, beyond '
            f'the {bound:.6g} rad the torque balance allows (time_step too coarse for '
            f'b = {self.b:.6g}, K = {self.K:.6g}?)')

    # --- stepping ------------------------------------------------------------------------

    def _pieces(self, dt: float) -> Iterator[Piece]:
        """Integrate a step of ``dt`` piece by piece (see :class:`FlapperStepper`)."""
        config, model = self._config, self._model
        omega = config.omega
        force_scale, torque_scale = config.force_scale, config.force_scale * config.length
        phase, x, w, sigma = self.phase, self._x, self._w, self._sigma
        history = self._history
        for start, h, phase, boundary in step_pieces(phase, omega * dt):
            x, w, used, (fx, fy, tq), history = integrate(model, start, x, w, (h,), sigma,
                                                          history=history)
            self._iterations += used
            # Integrals over the phase; divide by omega for seconds.
            sums = add_integrals(0.0, 0.0, 0.0, fx, fy, tq, force_scale, torque_scale, omega)
            if boundary is None:
                yield h / omega, sums, PieceEnd.NONE
                continue
            yield h / omega, sums, PieceEnd.PERIOD if boundary == TWO_PI else PieceEnd.NONE
            if model.strokes and boundary != TWO_PI:
                # The driven end turns: the next stroke starts.
                sigma, x, w, used = turn_stroke(model, phase, x, sigma)
                self._iterations += used
                history = None  # the rate jumps: nothing to extrapolate from
        self._trial = phase, x, w, sigma, history

    def _check_end(self, sums: list[float]) -> None:
        phase, x, w, sigma, _ = self._trial
        theta_dot = rod_rate(*self._constants[:4], self._config.omega, sigma, phase, w)
        self.check_state(self.theta, sigma * x, theta_dot, sums)

    def _commit(self) -> None:
        self.phase, self._x, self._w, self._sigma, self._history = self._trial

    def _plain_run(self, dt: float, count: int) -> int:
        """
        Take up to ``count`` plain steps in one compiled call (:func:`_plain_steps`).

        No turning point, period end or solver trouble: the same states to the bit as
        :meth:`step`, faster; :meth:`advance` takes the others through :meth:`step`.
        """
        history, sums = self._history or _NO_HISTORY, self._sums
        (steps, iterations, self.phase, self._x, self._w, *after, s0, s1, s2,
         self._period_time, self.time) = _plain_steps(
            *self._constants, dt, count, self.phase, self._x, self._w,
            self._sigma, self._history is not None, *history, sums[0], sums[1], sums[2],
            self._period_time, self.time)
        if steps:
            self._history = (after[0], after[1], after[2], after[3], after[4], after[5])
            self._sums = [s0, s1, s2]
            self.steps += steps
            self.solver_iterations += iterations
        return steps


# What _plain_steps takes for "no history" (ignored there).
_NO_HISTORY: History = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
