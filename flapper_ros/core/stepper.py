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

``Stepper.advance(dt, count)`` takes many steps in one compiled call (:func:`_plain_steps`,
a port of the Python path's arithmetic for the steps that reach no boundary and need no
fallback; those go through ``step``), and ``Stepper.sample()`` reads the published state in
one: the same numbers to the bit, a tenth of the time (test_stepper compares them; a change
to ``dynamics._predict``, ``dynamics._step`` or ``Stepper.step`` must be made in the port).
"""

from __future__ import annotations

import math
from typing import Iterator, NamedTuple

from flapper_ros.core.dynamics import (_radau_newton, _rate, A21, A22, C1, C2, GRANULAR, History,
                                       integrate, SolverError, stroke_sign, turn_stroke,
                                       ViscousModel)
from flapper_ros.core.granular import forces_kernel
from flapper_ros.core.jit import kernel
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import config_model
from flapper_ros.core.waveform import drive_velocity, SINE, SINE_CODE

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


# The model and the scales as _plain_steps takes them (see Stepper._kernel_constants): the
# model's kernel_args, the viscous drag ratio and angle band, omega, the force and torque
# scales.
KernelConstants = tuple[int, int, float, float, float, float, float, float, float, float,
                        float, float]


@kernel
def _drive(b: float, wave: int, shape: float, t: float) -> float:
    return b * (math.cos(t) if wave == SINE_CODE else drive_velocity(wave, shape, t))


@kernel
def _stage_forces(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                  mu2: float, weight: float, drag_ratio: float, t: float, x: float, w: float,
                  sigma: float) -> tuple[float, float, float]:
    """``Model.forces`` of :mod:`~flapper_ros.core.dynamics`, op for op."""
    c, s = math.cos(x), math.sin(x)
    if kind == GRANULAR:
        tangential, normal = forces_kernel(x, w, mu2, weight)
        return (-(tangential * c - normal * s), -sigma * (tangential * s + normal * c),
                sigma * K * x)
    bc = _drive(b, wave, shape, t)
    tangential = bc * s / drag_ratio
    normal = bc * c + 0.5 * w
    return (-(tangential * c - normal * s), -(tangential * s + normal * c),
            -(0.5 * bc * c + w / 3.0))


@kernel
def _guess(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
           t0: float, x0: float, w: float, s: float, hp: float, xa: float, xb: float,
           xc: float, g: float) -> float:
    """Return a stage rate of ``dynamics._predict``, ``s`` after the last step, op for op."""
    x = (3.0 * s * (s + 2.0 * hp / 3.0) * xa - 4.5 * s * (s + hp) * xb
         + 1.5 * (s + hp) * (s + 2.0 * hp / 3.0) * xc) / (hp * hp)
    if kind == GRANULAR:
        return w + g * (x - x0)
    return -3.0 * (K * x + 0.5 * _drive(b, wave, shape, t0 + s) * math.cos(x))


@kernel
def _sample(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
            mu2: float, weight: float, drag_ratio: float, omega: float, force_scale: float,
            length: float, amplitude: float, stiffness: float, phase: float, x: float,
            w: float, sigma: float) -> tuple[float, float, float, float, float, float, float,
                                             float]:
    """
    Return what :meth:`Stepper.sample` returns, op for op as the properties compute it.

    ``(theta, theta_dot, hinge_position, hinge_velocity, spring_torque, force_x, force_y,
    torque)``; ``hinge_position`` only for the sine (the others' is not compiled), else 0.
    """
    theta = sigma * x
    theta_dot = omega * sigma * _rate(kind, wave, shape, b, phase) * w
    sine = wave == SINE_CODE
    position = amplitude * math.sin(phase) if sine else 0.0
    velocity = amplitude * omega * (math.cos(phase) if sine else
                                    drive_velocity(wave, shape, phase))
    fx, fy, tq = _stage_forces(kind, wave, shape, b, K, mu2, weight, drag_ratio, phase, x, w,
                               sigma)
    return (theta, theta_dot, position, velocity, -stiffness * theta, fx * force_scale,
            fy * force_scale, tq * force_scale * length)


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
    Take up to ``count`` plain steps of :meth:`Stepper.step`, compiled, with its arithmetic.

    A plain step reaches no boundary of :func:`step_pieces`, converges in Newton's method on
    the stage rates (no halving, no fallback), does not carry ``phi`` through 0 (granular:
    no crossing quadrature) and passes :meth:`Stepper.check_state`.  At the first step that
    is not, this stops before it, for :meth:`Stepper.step` to take.  Every operation is the
    Python path's, in its order (``dynamics._predict``, ``dynamics._step``, the sums of
    ``Stepper.step``), so the results are the same to the bit (test_stepper checks).

    :return: ``(steps, iterations, phase, x, w, hp, xa, xb, xc, g, wa, s0, s1, s2,
        period_time, time)``: the state after them, the history (``History``) valid if
        ``steps`` or ``history``.
    """
    granular = kind == GRANULAR
    taken = iterations = 0
    span = omega * dt
    slack = 1e-9 * span
    while taken < count:
        boundary = 0.5 * math.pi if phase < 0.5 * math.pi else (
            1.5 * math.pi if phase < 1.5 * math.pi else TWO_PI)
        if span >= boundary - phase - slack:
            break
        t0, x0, h = phase, x, span
        g1 = g2 = w
        if history:
            g1 = _guess(kind, wave, shape, b, K, t0, x0, w, C1 * h, hp, xa, xb, xc, g)
            g2 = _guess(kind, wave, shape, b, K, t0, x0, w, C2 * h, hp, xa, xb, xc, g)
        ok, w1, w2, x1, x2, slope, used = _radau_newton(kind, wave, shape, b, K, mu2, weight,
                                                        t0, x0, h, g1, g2)
        if not ok or (granular and x0 * x2 < 0.0):
            break
        a0, a1, a2 = _stage_forces(kind, wave, shape, b, K, mu2, weight, drag_ratio,
                                   t0 + C1 * h, x1, w1, sigma)
        e0, e1, e2 = _stage_forces(kind, wave, shape, b, K, mu2, weight, drag_ratio,
                                   t0 + h, x2, w2, sigma)
        # dynamics.integrate adds each step's integrals to zeros, Stepper.step scales them.
        n0 = s0 + (0.0 + h * (A21 * a0 + A22 * e0)) * force_scale / omega
        n1 = s1 + (0.0 + h * (A21 * a1 + A22 * e1)) * force_scale / omega
        n2 = s2 + (0.0 + h * (A21 * a2 + A22 * e2)) * torque_scale / omega
        end = t0 + h
        theta = sigma * x2
        theta_dot = omega * sigma * _rate(kind, wave, shape, b, end) * w2
        if not (math.isfinite(theta) and math.isfinite(theta_dot) and math.isfinite(n0)
                and math.isfinite(n1) and math.isfinite(n2)):
            break
        bound = (0.5 * math.pi + _ANGLE_SLACK if granular
                 else _OVERSHOOT * max(abs(sigma * x0), band) + _ANGLE_SLACK)
        if abs(theta) > bound:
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
        self._constants = self._kernel_constants()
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
        self._constants = self._kernel_constants()

    def _kernel_constants(self) -> KernelConstants:
        model, config = self._model, self._config
        if isinstance(model, ViscousModel):
            drag_ratio = model.drag_ratio
            band = 0.5 * model.b * model.waveform.peak_velocity / model.K  # as angle_bound
        else:
            drag_ratio = band = 0.0
        return (*model.kernel_args, drag_ratio, band, config.omega, config.force_scale,
                config.force_scale * config.length)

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
        _check_step(dt)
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

    def advance(self, dt: float, count: int) -> int:
        """
        Take up to ``count`` steps of ``dt``, as many calls of :meth:`step` would.

        The same states to the bit, and faster: each run of plain steps (see
        :func:`_plain_steps`: no turning point, period end or solver trouble) is one
        compiled call, and :meth:`step` takes the others.  It stops after a step that
        completes a period, so that a caller sees each :attr:`period_mean` at the step
        that ends that period.

        :return: the steps taken.
        :raises ValueError, SolverError: as :meth:`step`; the steps before the failing one
            are taken (:attr:`steps` counts them).
        """
        _check_step(dt)
        taken = 0
        while taken < count:
            history, sums = self._history or _NO_HISTORY, self._sums
            (steps, iterations, self.phase, self._x, self._w, *after, s0, s1, s2,
             self._period_time, self.time) = _plain_steps(
                *self._constants, dt, count - taken, self.phase, self._x, self._w,
                self._sigma, self._history is not None, *history, sums[0], sums[1], sums[2],
                self._period_time, self.time)
            if steps:
                self._history = (after[0], after[1], after[2], after[3], after[4], after[5])
                self._sums = [s0, s1, s2]
                self.steps += steps
                self.solver_iterations += iterations
                taken += steps
            if taken == count:
                break
            periods = self.periods
            self.step(dt)
            taken += 1
            if self.periods != periods:
                break
        return taken


# What _plain_steps takes for "no history" (ignored there).
_NO_HISTORY: History = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _check_step(dt: float) -> None:
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt must be finite and > 0, got {dt!r}')
