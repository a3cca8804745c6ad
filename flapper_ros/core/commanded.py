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
A flapper whose driven end follows commanded samples instead of a waveform; no rclpy.

The model is the waveform's (:mod:`flapper_ros.core.dynamics`): only the driven end's
velocity ``v(t)`` enters it, as ``u = v / (L omega)`` in the phase ``omega t`` (``omega`` of
``frequency``, here only a unit of time).  Granular: ``phi' = |u| w`` with the torque balance
``J(phi, w) + K phi = 0`` in the stroke of sign ``sigma = sign(u)``; viscous:
``w / 3 + K theta + (u / 2) cos(theta) = 0``.  :class:`CommandedStepper` steps them with the
same 2-stage Radau IIA method, each step cut where the drive's path has a knot, turns, or
crosses ``y = 0`` upwards.

The path (:class:`DrivePath`) is made of commanded samples, each a position ``y`` [m] due at a
simulated time, with or without a velocity:

- between two samples that both give a velocity, the cubic Hermite through both positions
  and velocities; otherwise the straight line (velocity the chord's);
- a sample stamped ahead of the simulated present is due at its stamp (plus the stream's
  delay, below);
- a sample that arrives when the drive has reached the last one starts from where the
  drive holds, at rest; if it is late (stamped at or before the present, or unstamped), or
  too soon to reach from rest within the velocity limit, it is due one stream interval (its
  stamp less the previous sample's) from the present, or later if the velocity limit needs
  longer to get there (:attr:`DrivePath.retimed` counts these); the delay this adds is kept
  for the samples after it, so the stream's spacing is preserved and a stream that comes
  late settles at a constant delay;
- stale: past its last sample the drive holds that position, velocity 0;
- refused (the path unchanged, :attr:`DrivePath.refused` counts them, ``last_refusal``
  says why): a position or velocity not finite, a position beyond the travel
  ``+-amplitude``, a velocity beyond the velocity limit, a stamp not after the previous
  sample's, or a path to it from the previous sample (still ahead) faster than the velocity
  limit (by more than :data:`SPEED_SLACK`, the interpolation's overshoot): a jump.  The
  velocity limit is what a waveform run at this amplitude and frequency reaches, so it
  keeps every step within the step rule the waveform's time step is validated against
  (the driven end moving at most one rod length a step).

Cycles: with no waveform period, a period ends at each upward zero crossing of ``y`` (armed
once ``y`` went below ``-ARM_FRACTION`` of the amplitude), located on the path and ending a
step; :attr:`CommandedStepper.period_mean` is the wrench averaged over the last one, as the
waveform stepper's is over an actuation period.
"""

from __future__ import annotations

from collections import deque
import math
from typing import Iterator, NamedTuple

from flapper_ros.core.dynamics import _radau_on_angles, GranularModel, SolverError, turn_stroke
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.rod_integration import _crossing_forces, MAX_HALVINGS
from flapper_ros.core.rod_kernels import (C1, forces_at, radau_newton, step_integrals_at,
                                          viscous_rate)
from flapper_ros.core.stepper import angle_bound_of, within_bounds
from flapper_ros.core.stepping import Piece, PieceEnd, RodStepper, UnphysicalState, Wrench
from flapper_ros.core.thrust import config_model

__all__ = ['ARM_FRACTION', 'CommandedStepper', 'drive_limits', 'DriveLimits', 'DrivePath',
           'Knot', 'SPEED_SLACK']

# How far the path between samples may exceed the velocity limit (a Hermite cubic overshoots
# its end velocities by O((omega h)^3): 1e-5 for a sine at 100 samples a period).
SPEED_SLACK = 0.05
# A cycle's upward zero crossing counts once y went below this fraction of -amplitude.
ARM_FRACTION = 0.01
# Rounding allowed on the limits of a sample [relative].
_ROUNDING = 1e-9
# Knots kept ahead of the present; a stream further ahead than this is refused.
MAX_KNOTS = 100_000


class DriveLimits(NamedTuple):
    """The driven end's limits, as the URDF's ``drive`` joint states them."""

    position: float  # m: the travel is [-position, position]
    velocity: float  # m/s
    effort: float    # N: the largest force the medium can demand of the actuator


def drive_limits(config: FlapperConfig) -> DriveLimits:
    """
    Return the drive's limits for ``config``.

    Travel: the amplitude.  Velocity: the waveform's peak, ``amplitude omega max|Y'|``
    (``amplitude omega`` for the sine).  Effort: granular, the yield force of the rod moving
    broadside, ``(1 + (C_S/C_F) cos gamma0) 2 r C_F L``, the largest ``|F_y|`` the granular
    force reaches at any angle and rate; viscous, a bound of ``|F_y|`` at the velocity
    limit, ``xi_perp L v (max(1, 1/gamma) + 1.65)`` (the drag of the rod translating, plus
    its turning within the angle band the stepper enforces).
    """
    velocity = config.amplitude * config.omega * config.drive.peak_velocity
    if config.medium == 'granular':
        weight = config.C_S / config.C_F * math.cos(config.gamma0)
        effort = (1.0 + weight) * config.c_par * config.length
    else:
        effort = config.xi_perp * config.length * velocity * (
            max(1.0, 1.0 / config.drag_ratio) + 1.65)
    return DriveLimits(config.amplitude, velocity, effort)


class Knot(NamedTuple):
    """A sample of the path: due at ``time`` [s] at ``position`` [m], ``velocity`` [m/s]."""

    time: float
    position: float
    velocity: float | None


def _segment(a: Knot, b: Knot, t: float) -> tuple[float, float]:
    """Return ``(y, v)`` at ``t`` in ``[a.time, b.time]`` of the segment from ``a`` to ``b``."""
    h = b.time - a.time
    s = (t - a.time) / h
    if a.velocity is None or b.velocity is None:
        slope = (b.position - a.position) / h
        return a.position + slope * (t - a.time), slope
    y0, y1, m0, m1 = a.position, b.position, a.velocity * h, b.velocity * h
    s2, s3 = s * s, s * s * s
    y = ((2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * y1
         + (s3 - s2) * m1)
    dy = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * y1
          + (3 * s2 - 2 * s) * m1)
    return y, dy / h


def _velocity_roots(a: Knot, b: Knot) -> list[float]:
    """Return the times strictly inside the segment where its velocity changes sign."""
    if a.velocity is None or b.velocity is None:
        return []
    h = b.time - a.time
    y0, y1, m0, m1 = a.position, b.position, a.velocity * h, b.velocity * h
    # dy/ds = c2 s^2 + c1 s + c0
    c2 = 6 * y0 + 3 * m0 - 6 * y1 + 3 * m1
    c1 = -6 * y0 - 4 * m0 + 6 * y1 - 2 * m1
    c0 = m0
    roots = []
    if abs(c2) < 1e-300:
        if c1 != 0.0:
            roots = [-c0 / c1]
    else:
        disc = c1 * c1 - 4 * c2 * c0
        if disc > 0.0:
            q = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))
            roots = [q / c2] + ([c0 / q] if q != 0.0 else [])
    return sorted(a.time + s * h for s in roots if 1e-12 < s < 1.0 - 1e-12)


def _peak_speed(a: Knot, b: Knot) -> float:
    """Return the largest speed on the segment from ``a`` to ``b``."""
    if a.velocity is None or b.velocity is None:
        return abs(b.position - a.position) / (b.time - a.time)
    h = b.time - a.time
    y0, y1, m0, m1 = a.position, b.position, a.velocity * h, b.velocity * h
    c2 = 6 * y0 + 3 * m0 - 6 * y1 + 3 * m1
    c1 = -6 * y0 - 4 * m0 + 6 * y1 - 2 * m1
    candidates = [0.0, 1.0]
    if c2 != 0.0 and 0.0 < -c1 / (2 * c2) < 1.0:
        candidates.append(-c1 / (2 * c2))
    return max(abs(c2 * s * s + c1 * s + m0) for s in candidates) / h


class DrivePath:
    """
    The driven end's path in simulated time, from commanded samples (the module docstring).

    Times are the stepper's [s since its reset]; :meth:`offer` takes a sample, :meth:`at`
    evaluates the path, :meth:`advance_to` forgets what lies behind the present.
    """

    def __init__(self, limits: DriveLimits) -> None:
        self.limits = limits
        self.accepted = 0
        self.refused = 0
        self.retimed = 0  # accepted late (or unstamped): due later than stamped
        self.last_refusal: str | None = None
        self.restart(0.0, 0.0)

    def restart(self, now: float, position: float) -> None:
        """Hold at ``position`` from ``now`` with no sample pending (start and reset)."""
        self._base = Knot(now, position, 0.0)  # where the path starts: a knot reached
        self._ahead: deque[Knot] = deque()
        self._stamp: float | None = None        # stamp of the last accepted sample
        self._delay = 0.0
        self._now = now

    @property
    def holding(self) -> bool:
        """Whether the drive has reached its last sample (or has none): stale, at rest."""
        return not self._ahead

    @property
    def delay(self) -> float:
        """Return the delay [s] added to the stream's stamps (late samples), 0 if punctual."""
        return self._delay

    def at(self, t: float) -> tuple[float, float]:
        """Return the position [m] and velocity [m/s] at ``t`` (not before the present)."""
        a = self._base
        for b in self._ahead:
            if t <= b.time:
                return _segment(a, b, t) if t > a.time else (a.position, _start_velocity(a))
            a = b
        return a.position, 0.0

    def knots_between(self, t0: float, t1: float) -> list[float]:
        """Return the knot times in ``(t0, t1)`` and the velocity roots in that span."""
        cuts: list[float] = []
        a = self._base
        for b in self._ahead:
            if b.time > t0 and a.time < t1:
                cuts.extend(r for r in _velocity_roots(a, b) if t0 < r < t1)
                if b.time < t1:
                    cuts.append(b.time)
            if b.time >= t1:
                break
            a = b
        return sorted(cuts)

    def advance_to(self, now: float) -> None:
        """Make ``now`` the present: knots reached are dropped (the last one kept as base)."""
        self._now = now
        while self._ahead and self._ahead[0].time <= now:
            self._base = self._ahead.popleft()
        if not self._ahead and self._base.velocity != 0.0:
            # Reached the last sample: from here on it holds there, at rest.
            self._base = Knot(max(self._base.time, now), self._base.position, 0.0)

    def offer(self, stamp: float | None, position: float, velocity: float | None,
              min_duration: float) -> str | None:
        """
        Take a sample stamped ``stamp`` [s, stepper time; None: now], or say why not.

        :param min_duration: the shortest time [s] to a late sample (a step).
        :return: ``None`` if accepted, else the reason it was refused (and counted).
        """
        reason = self._check(stamp, position, velocity, min_duration)
        if reason is None:
            self.accepted += 1
        else:
            self.refused += 1
            self.last_refusal = reason
        return reason

    def _check(self, stamp: float | None, position: float, velocity: float | None,
               min_duration: float) -> str | None:
        limits, now = self.limits, self._now
        if not math.isfinite(position) or (velocity is not None and not math.isfinite(velocity)):
            return f'not finite: position {position!r} m, velocity {velocity!r} m/s'
        if abs(position) > limits.position * (1.0 + _ROUNDING):
            return (f'position {position:.6g} m beyond the travel +-{limits.position:.6g} m '
                    '(the amplitude)')
        if velocity is not None and abs(velocity) > limits.velocity * (1.0 + _ROUNDING):
            return (f'velocity {velocity:.6g} m/s beyond the velocity limit '
                    f'{limits.velocity:.6g} m/s')
        stamped = now if stamp is None else stamp
        if not math.isfinite(stamped):
            return f'stamp not finite: {stamp!r}'
        if self._stamp is not None and stamped <= self._stamp:
            return (f'stamp {stamped:.9g} s not after the previous command at '
                    f'{self._stamp:.9g} s')
        if len(self._ahead) >= MAX_KNOTS:
            return f'{MAX_KNOTS} commands ahead of the simulation already'
        due = stamped + self._delay
        delay = self._delay
        if self._ahead:
            start = self._ahead[-1]
        else:
            start = Knot(now, self._base.position, 0.0)
            if due <= now or _peak_speed(start, Knot(due, position, velocity)) > (
                    limits.velocity * (1.0 + SPEED_SLACK)):
                # Late, unstamped, or too soon to reach from rest: one stream interval
                # from now, or as long as the velocity limit needs to get there.
                interval = stamped - self._stamp if self._stamp is not None else 0.0
                wanted = max(interval, min_duration, due - now)
                due = now + _approach(start, position, velocity, wanted, limits.velocity)
                delay = due - stamped
                self.retimed += 1
        knot = Knot(due, position, velocity)
        speed = _peak_speed(start, knot)
        if speed > limits.velocity * (1.0 + SPEED_SLACK):
            return (f'too fast: the path from {start.position:.6g} m to {position:.6g} m in '
                    f'{due - start.time:.6g} s moves at {speed:.6g} m/s, beyond the velocity '
                    f'limit {limits.velocity:.6g} m/s')
        if not self._ahead:
            self._base = start
        self._ahead.append(knot)
        self._stamp, self._delay = stamped, delay
        return None


def _start_velocity(knot: Knot) -> float:
    return 0.0 if knot.velocity is None else knot.velocity


def _approach(start: Knot, position: float, velocity: float | None, duration: float,
              limit: float) -> float:
    """Return the shortest duration from ``duration`` up whose path keeps within ``limit``."""
    duration = max(duration, 1.5 * abs(position - start.position) / limit, 1e-12)
    for _ in range(60):
        knot = Knot(start.time + duration, position, velocity)
        if _peak_speed(start, knot) <= limit * (1.0 + 0.5 * SPEED_SLACK):
            break
        duration *= 1.25
    return duration


class CommandedStepper(RodStepper):
    """
    Integrate one flapper whose driven end follows :attr:`path`; SI units.

    The stepping interface (:class:`~flapper_ros.core.stepping.FlapperStepper`), and
    :meth:`offer` for the commands.
    """

    takes_commands = True

    def __init__(self, config: FlapperConfig) -> None:
        self._start_counters()
        self.path = DrivePath(drive_limits(config))
        self._set_config(config)
        self._dt = 1e-3
        self.reset()

    def _set_config(self, config: FlapperConfig) -> None:
        self._config = config
        self._model = config_model(config)
        self._granular = isinstance(self._model, GranularModel)
        self._limits = drive_limits(config)
        self._unit = config.length * config.omega  # m/s of a dimensionless drive velocity
        kind, _, _, _, K, mu2, weight, drag_ratio = self._model.force_args  # noqa: N806
        # The model as forces_at and radau_newton take it (kind, K, mu2, weight, gamma).
        self._args = kind, K, mu2, weight, drag_ratio

    # --- state ---------------------------------------------------------------------------

    def reset(self) -> None:
        """Return to time 0, the drive at 0 holding, and ``theta = config.initial_angle``."""
        self._start_period()
        self._cycle_started = False
        self._armed = False
        self.path.restart(0.0, 0.0)
        self._sigma = 1.0
        self._w = 0.0
        self._settle(self._config.initial_angle)

    def _settle(self, theta: float) -> None:
        model = self._model
        x = model.admissible(self._sigma * theta)
        u = self._u(self.time)
        if self._granular:
            self._w, used = model.solve(0.0, x, self._w)
            self.solver_iterations += used
        else:
            self._w = viscous_rate(model.K, u, x)
        self._x = x

    def reconfigure(self, config: FlapperConfig) -> None:
        """Use ``config`` from the next step on, keeping the angle, the path and the sums."""
        theta, previous = self.theta, self._config
        self._set_config(config)
        try:
            self._settle(theta)
        except SolverError:
            self._set_config(previous)
            raise
        self.path.limits = self._limits

    def offer(self, stamp: float | None, position: float,
              velocity: float | None = None) -> str | None:
        """Take a drive command (see :class:`DrivePath`); ``None`` if accepted, else why not."""
        return self.path.offer(stamp, position, velocity, self._dt)

    @property
    def limits(self) -> DriveLimits:
        return self._limits

    def _u(self, t: float) -> float:
        return self.path.at(t)[1] / self._unit

    @property
    def theta(self) -> float:
        """Rod angle from the rest direction [rad]."""
        return self._sigma * self._x

    @property
    def theta_dot(self) -> float:
        """Angular velocity of the rod [rad/s]."""
        rate = abs(self._u(self.time)) if self._granular else 1.0
        return self._config.omega * self._sigma * rate * self._w

    @property
    def hinge_position(self) -> float:
        """Displacement of the driven end along ``y`` [m]."""
        return self.path.at(self.time)[0]

    @property
    def hinge_velocity(self) -> float:
        """Velocity of the driven end along ``y`` [m/s]."""
        return self.path.at(self.time)[1]

    @property
    def spring_torque(self) -> float:
        return -self._config.stiffness * self.theta

    def wrench(self) -> Wrench:
        """Return the medium's force on the rod and its torque about the hinge, now."""
        fx, fy, tq = forces_at(*self._args, self._u(self.time), self._x, self._w, self._sigma)
        scale = self._config.force_scale
        return Wrench(fx * scale, fy * scale, tq * scale * self._config.length)

    def sample(self) -> tuple[float, float, float, float, float, Wrench]:
        """Return ``(theta, theta_dot, hinge_position, hinge_velocity, spring_torque, wrench)``."""
        return (self.theta, self.theta_dot, self.hinge_position, self.hinge_velocity,
                self.spring_torque, self.wrench())

    # --- stepping ------------------------------------------------------------------------

    def _pieces(self, dt: float) -> Iterator[Piece]:
        """
        Integrate a step of ``dt`` along the path (see :class:`FlapperStepper`).

        Cut at the path's knots and velocity roots, and at upward zero crossings of ``y``,
        where a cycle ends if one began armed.
        """
        self._dt = dt
        t0, t1 = self.time, self.time + dt
        path = self.path
        x, w, sigma = self._x, self._w, self._sigma
        started, armed = self._cycle_started, self._armed
        arm = -ARM_FRACTION * self._limits.position
        cuts = [*path.knots_between(t0, t1), t1]
        omega, scale = self._config.omega, self._config.force_scale
        length = self._config.length
        a = t0
        for b in cuts:
            if b <= a:
                continue
            ya, yb = path.at(a)[0], path.at(b)[0]
            mid_v = path.at(0.5 * (a + b))[1]
            ends = [b]
            if mid_v > 0.0 and ya < 0.0 <= yb:
                ends = [_upward_root(path, a, b), b]
            for e in ends:
                if e <= a:
                    continue
                direction = math.copysign(1.0, mid_v) if mid_v != 0.0 else sigma
                if self._granular and direction != sigma:
                    sigma, x, w, used = turn_stroke(self._model, 0.0, x, sigma)
                    self._iterations += used
                x, w, used, integrals = self._piece(a, e, x, w, sigma)
                self._iterations += used
                i0, i1, i2 = integrals
                scaled = (i0 * scale / omega, i1 * scale / omega, i2 * scale * length / omega)
                if path.at(e)[0] <= arm:
                    armed = True
                end = PieceEnd.NONE
                if len(ends) == 2 and e == ends[0]:
                    # An upward zero crossing of y: a cycle ends if one began armed.
                    if started and armed:
                        end = PieceEnd.PERIOD
                    elif not started:
                        end = PieceEnd.RESTART
                    if armed or not started:
                        started, armed = True, False
                yield e - a, scaled, end
                a = e
        self._trial = t1, x, w, sigma, started, armed

    def _check_end(self, sums: list[float]) -> None:
        t1, x, w, sigma, _, _ = self._trial
        theta_dot = self._config.omega * sigma * (abs(self._u(t1)) if self._granular
                                                  else 1.0) * w
        self._check_state(self.theta, sigma * x, theta_dot, sums)

    def _commit(self) -> None:
        t1, self._x, self._w, self._sigma, self._cycle_started, self._armed = self._trial
        self.path.advance_to(t1)

    def _piece(self, a: float, b: float, x: float, w: float, sigma: float, depth: int = 0
               ) -> tuple[float, float, int, tuple[float, float, float]]:
        """One Radau step from ``a`` to ``b`` [s], halved on failure; the wrench's integrals."""
        omega = self._config.omega
        h = omega * (b - a)
        u1 = self._u(a + C1 * (b - a))
        u2 = self._u(b)
        model = self._model
        kind, K, mu2, weight, _ = self._args  # noqa: N806
        try:
            ok, w1, w2, x1, x2, _, used = radau_newton(kind, K, mu2, weight, x, h, u1, u2, w,
                                                       w, False)
            if not ok and isinstance(model, GranularModel):
                step = _radau_on_angles(model, 0.0, x, h, h * abs(u1), h * abs(u2), used)
                w1, w2, x1, x2, used = step.w1, step.w2, step.x1, step.x2, step.iterations
            elif not ok:
                raise SolverError(f'implicit step did not converge (h={h!r}, x={x!r})')
        except SolverError:
            if depth >= MAX_HALVINGS:
                raise
            mid = 0.5 * (a + b)
            xa, wa, na, ia = self._piece(a, mid, x, w, sigma, depth + 1)
            xb, wb, nb, ib = self._piece(mid, b, xa, wa, sigma, depth + 1)
            return xb, wb, na + nb, (ia[0] + ib[0], ia[1] + ib[1], ia[2] + ib[2])
        if isinstance(model, GranularModel) and x * x2 < 0.0:
            integrals = _crossing_forces(model, 0.0, h, (x, x1, x2), w1, sigma)
        else:
            integrals = step_integrals_at(*self._args, h, u1, x1, w1, u2, x2, w2, sigma)
        return x2, w2, used, integrals

    def _check_state(self, theta_before: float, theta: float, theta_dot: float,
                     sums: list[float]) -> None:
        """Raise :class:`UnphysicalState` for a step out of the model's bounds."""
        u_max = self._limits.velocity * (1.0 + SPEED_SLACK) / self._unit
        bound = angle_bound_of(self._granular, 0.5 * u_max / self._model.K, theta_before)
        if within_bounds(theta, theta_dot, sums[0], sums[1], sums[2], bound):
            return
        if not all(math.isfinite(v) for v in (theta, theta_dot, *sums)):
            raise UnphysicalState(f'the state is not finite: theta = {theta!r} rad, '
                                  f'theta_dot = {theta_dot!r} rad/s')
        raise UnphysicalState(f'theta = {theta:.6g} rad after a step from '
                              f'{theta_before:.6g} rad, beyond the {bound:.6g} rad the '
                              'torque balance allows')


def _upward_root(path: DrivePath, a: float, b: float) -> float:
    """Return where ``y`` crosses 0 upwards in ``(a, b]``, ``y`` rising there (bisection)."""
    lo, hi = a, b
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if path.at(mid)[0] < 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * max(1.0, abs(hi)):
            break
    return hi
