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

"""The N-link flapper stepped in SI units with fixed steps, for a timer-driven node."""

from __future__ import annotations

import math
from typing import Any, Iterator, NamedTuple

from flapper_ros.core.chain.ahead import BASELINE, Forecast, period_steps, snap_key, SnapBook
from flapper_ros.core.chain.integration import _start_rates, _step, snap, Tried
from flapper_ros.core.chain.model import ChainModel, config_chain, LinkWrench, totals
from flapper_ros.core.chain.orbit import ChainSteadyState, start_orbit
from flapper_ros.core.dynamics import SolverError, stroke_sign
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepping import (FlapperStepper, JointValues, Piece, PieceEnd, step_pieces,
                                       TWO_PI, UnphysicalState, Wrench)
import numpy as np


class _Snap(NamedTuple):
    """A snap of :class:`ChainStepper` in progress (see :meth:`ChainStepper.step`)."""

    start: float  # phase at its start
    span: float   # its length in phase
    x0: np.ndarray
    w0: np.ndarray
    x1: np.ndarray
    w1: np.ndarray
    integrals: np.ndarray  # of the wrench over the whole snap [N s, N s, N m s]

    def at(self, fraction: float) -> tuple[np.ndarray, np.ndarray]:
        """Angles and rates a ``fraction`` of the way, linearly interpolated."""
        return (self.x0 + fraction * (self.x1 - self.x0),
                self.w0 + fraction * (self.w1 - self.w0))


class ChainStepper(FlapperStepper):
    """
    Integrate the N-link flapper in SI units with fixed steps, for a timer-driven node.

    A :class:`~flapper_ros.core.stepping.FlapperStepper`, as the one-link stepper: the base
    holds the period loop (the per-period mean wrench, the counters), this class the pieces
    of a step (:meth:`_pieces`: Radau steps, and the snaps of soft chains, see
    :meth:`step`) and the state bound (:meth:`check_state`).  State per joint (``hinge_0 ...
    hinge_{N-1}``): angle, rate and spring torque; per link: the medium's wrench.
    """

    def __init__(self, config: FlapperConfig, *, ahead: bool = False) -> None:
        """
        Build the stepper at its start (see :meth:`reset`), its chain ``config``'s shape.

        :param ahead: work each snap out ahead, in a thread of its own (see
            :mod:`flapper_ros.core.chain.ahead`), from the first step on; a deep copy does
            not (it shares the snaps found, though).  ``FLAPPER_CHAIN_BASELINE=1`` in the
            environment turns this off, for benchmarks against the path without it.
        """
        self._start_counters()
        self.snaps = 0  # snaps begun (see step)
        self.snaps_booked = 0  # of them, those found worked out already (see ahead)
        self._config = config
        self._model = config_chain(config)
        self._book: SnapBook[tuple[_Snap, int]] = SnapBook()
        self._ahead = ahead and not BASELINE
        self._forecast: Forecast | None = None
        self.reset()

    def __getstate__(self) -> dict[str, Any]:
        # A copy steps on its own, with no forecast of its own (see __init__).
        state = self.__dict__.copy()
        state['_ahead'], state['_forecast'] = False, None
        return state

    @property
    def model(self) -> ChainModel:
        return self._model

    @property
    def links(self) -> int:
        return self._model.links

    def joint_values(self) -> JointValues:
        """Hinge ``i``: joint i's angle, rate and spring torque on link i; then the drive."""
        wrench = self.wrench()
        return JointValues([*self.joint_angles.tolist(), self.hinge_position],
                           [*self.joint_rates.tolist(), self.hinge_velocity],
                           [*self.spring_torques.tolist(), -wrench.force_y], wrench)

    def chain_points(self) -> list[tuple[float, float]]:
        return [(float(x), float(y)) for x, y in self.joint_positions]

    def state_text(self) -> str:
        return f'link angles {np.round(self.link_angles, 6).tolist()} rad'

    def finite(self) -> bool:
        return bool(np.isfinite(self.link_angles).all())

    def reset(self) -> None:
        """
        Return to time 0: phase 0 and a straight chain at ``config.initial_angle``.

        A granular chain of N > 1 links starts on its periodic orbit instead, at the
        turning point (phase ``3 pi / 2``): a straight chain is either normal to its motion,
        where the granular torque is flat in every rate and Newton's method cannot start, or
        bent at joint 0 only, which a stiff spring 0 cannot hold against the medium.  That
        orbit (:func:`start_orbit`) is found once per chain: a node finds it first, outside
        the lock its stepping holds, and the reset itself is then quick.
        """
        self._start_period()
        self.phase = 0.0
        self._x = np.full(self.links, self._config.initial_angle)
        self.orbit = self.reset_orbit()  # the periodic orbit it starts on, or None
        if self.orbit is not None:
            self.phase = 1.5 * math.pi
            self._x = np.array(self.orbit.orbit_start)
        # The stroke from the turning point on, the orbit's (the driven end moving +y): not
        # stroke_sign(1.5 pi), as cos(1.5 pi) rounds to -1.8e-16.
        self._settle(1.0)

    def reset_orbit(self) -> ChainSteadyState | None:
        """Return the periodic orbit :meth:`reset` starts on (granular, N > 1), or None."""
        return start_orbit(self._model) if self._model.strokes and self.links > 1 else None

    def _settle(self, sigma: float) -> None:
        model = self._model
        self._sigma = sigma if model.strokes else 1.0
        self._w = _start_rates(model, self.phase, self._x, self._sigma)
        self._snap: _Snap | None = None
        if self._forecast is not None:
            self._forecast.cancel()
            self._forecast = None

    def reconfigure(self, config: FlapperConfig) -> None:
        """Use ``config``, its chain shape too, from the next step on; angles kept if N is."""
        model = config_chain(config)
        if model.links != self.links:
            self._x = np.full(model.links, float(np.mean(self._x)))
        # The stroke goes on (at a turning point stroke_sign could not tell which it is).
        sigma = self._sigma if self._model.strokes else stroke_sign(self.phase)
        if (config, model) != (self._config, self._model):
            self._book = SnapBook()
        self._config, self._model = config, model
        self._settle(sigma)

    # --- state ---------------------------------------------------------------------------

    @property
    def link_angles(self) -> np.ndarray:
        """Angle of each link from the rest direction ``e_x`` [rad]."""
        return self._x.copy()

    @property
    def joint_angles(self) -> np.ndarray:
        """Angle at each joint, link ``i`` relative to link ``i - 1`` [rad]."""
        return np.diff(self._x, prepend=0.0)

    @property
    def link_rates(self) -> np.ndarray:
        """Angular velocity of each link [rad/s]."""
        return self._config.omega * self._model.rate(self.phase) * self._w

    @property
    def joint_rates(self) -> np.ndarray:
        """Rate of each joint angle [rad/s]."""
        return np.diff(self.link_rates, prepend=0.0)

    @property
    def spring_torques(self) -> np.ndarray:
        """Torque of each spring on the link after it [N m]."""
        kappa = np.array(self._model.springs) * self._config.torque_scale
        return np.asarray(-kappa * self.joint_angles, dtype=float)

    @property
    def joint_positions(self) -> np.ndarray:
        """``(N + 1, 2)`` positions of the joints and the tip, from the mean hinge [m]."""
        length = self._config.length
        steps = np.column_stack((np.cos(self._x), np.sin(self._x))) * length / self.links
        points = np.vstack((np.zeros(2), np.cumsum(steps, axis=0)))
        points[:, 1] += self.hinge_position
        return points

    @property
    def hinge_position(self) -> float:
        """Displacement of the driven end along ``y`` [m]."""
        return self._config.amplitude * math.sin(self.phase)

    def _links(self) -> np.ndarray:
        return self._model.balance(self.phase, self._x, self._w, self._sigma)[3]

    def link_wrenches(self) -> list[LinkWrench]:
        """Return the medium's wrench on every link now (torque about the link's own joint)."""
        force, torque = self._config.force_scale, self._config.torque_scale
        return [LinkWrench(float(fx * force), float(fy * force), float(tq * torque))
                for fx, fy, tq, _, _ in self._links()]

    def wrench(self) -> Wrench:
        """Return the medium's total force on the chain and its torque about the driven end."""
        fx, fy, tq = totals(self._links())
        force = self._config.force_scale
        return Wrench(float(fx * force), float(fy * force), float(tq * self._config.torque_scale))

    # --- stepping ------------------------------------------------------------------------

    @property
    def hinge_velocity(self) -> float:
        """Velocity of the driven end along ``y`` [m/s]."""
        return self._config.amplitude * self._config.omega * math.cos(self.phase)

    def angle_bound(self) -> float:
        """
        Return the largest link angle ``|theta_i|`` [rad] a step may end at.

        Granular: ``pi/2``, as the one-link rod's (:meth:`Stepper.angle_bound`), measured to
        hold link by link on the orbits of K = 0.1 and 0.3 at N = 4 and 8 (at most 1.52
        rad; a snap's interpolated states lie between two such).  Viscous: no bound
        derived, so a loose one: ``2 pi`` plus ``N`` times the one-link band ``b / (2 K)``.
        """
        if self._model.strokes:
            return 0.5 * math.pi + 1e-9
        return TWO_PI + self.links * 0.5 * abs(self._model.b) / self._model.K

    def check_state(self, x: np.ndarray, w: np.ndarray, sums: np.ndarray) -> None:
        """Raise :class:`UnphysicalState` if a step ended at a state out of the model."""
        if not (np.isfinite(x).all() and np.isfinite(w).all() and np.isfinite(sums).all()):
            raise UnphysicalState(f'the state is not finite: link angles {x.tolist()!r}, '
                                  f'rates {w.tolist()!r}, period sums {sums.tolist()!r}')
        bound = self.angle_bound()
        if float(np.max(np.abs(x))) > bound:
            raise UnphysicalState(
                f'a link angle of {float(np.max(np.abs(x))):.6g} rad, beyond the {bound:.6g} '
                f'rad the model allows (time_step too coarse for b = {self._model.b:.6g}, '
                f'K = {self._model.K:.6g}?)')

    def _snapped(self, start: float, h: float, x: np.ndarray, w: np.ndarray, sigma: float,
                 tried: Tried) -> tuple[_Snap, int]:
        """
        Resolve a snap where the piece ``(start, h)`` failed, as :func:`snap` does; book it.

        The snap must end short of the next turning point or period end: its sums belong to
        one stroke and one period.
        :param tried: the Radau steps the failed piece tried (see :func:`snap`).
        :return: ``(snap, iterations)``.
        """
        boundary = next(b for b in (0.5 * math.pi, 1.5 * math.pi, TWO_PI) if b > start)
        span, (x1, w1, integrals, _, used, _), _ = snap(self._model, start, x, w, h, sigma,
                                                        tried=tried)
        if start + span >= boundary:
            raise SolverError(f'a snap of the chain from phase {start!r} does not end before '
                              f'phase {boundary!r}')
        config = self._config
        scale = np.array([config.force_scale] * 2 + [config.torque_scale]) / config.omega
        found = _Snap(start, span, x, w, x1, w1, np.array(integrals) * scale), used
        self._book.add(snap_key(start, h, sigma, x, w), found)
        return found

    def _look_ahead(self, dt: float) -> None:
        """Keep a forecast of the snaps ahead running, unless the last one found none."""
        forecast = self._forecast
        if forecast is not None and not forecast.done:
            forecast.follow(self.steps)
        elif forecast is None or not forecast.barren:
            self._forecast = Forecast(self, dt, period_steps(self._config.omega, dt))

    def close(self) -> None:
        """
        Stop the forecast, waiting for the step its thread is taking.

        A daemon thread still in the compiled kernels as the process exits can crash it.
        """
        if self._forecast is not None:
            self._forecast.stop()
            self._forecast = None

    def snap_ready(self, timeout: float | None = None) -> bool:
        """
        Wait until the forecast (see ``ahead``) has booked a snap beyond this step, or ended.

        :return: whether it booked one within ``timeout`` [s].
        """
        forecast = self._forecast
        return forecast is not None and forecast.booked_beyond(self.steps, timeout)

    def warm_up(self, dt: float) -> None:
        """
        Step this scratch copy to its first snap, which the stepper it copies then finds done.

        A granular chain starts on its orbit at the turning point, and its first snap comes
        a few steps later: too soon for a forecast (see ``ahead``) to work it out ahead, so
        it would cost the first ticks its 0.2 s.  A deep copy shares the stepper's book of
        snaps (:class:`~flapper_ros.core.chain.ahead.SnapBook`): stepped here with the same
        ``dt``, from the same state, it books that snap, bit for bit the one the stepper
        meets.  At most a quarter period's steps (the snaps come 0.01 to 0.03 rad after
        the turn, see ``docs/model.md``), for a granular chain only.
        """
        super().warm_up(dt)
        if not self._model.strokes or self.links == 1:
            return
        snaps, last = self.snaps, self.steps + period_steps(self._config.omega, dt) // 4
        while self.snaps == snaps and self.steps < last:
            self.step(dt)

    def step(self, dt: float) -> None:
        """
        Advance ``dt`` seconds.

        A granular step that fails within a stroke (a soft chain snapping near the stroke's
        start: no balance of the new stroke holds its shape) is taken as :func:`snap`
        resolves it, on the continuous travel whatever ``dt``; while it lasts, the calls
        report the state interpolated linearly in phase between its ends, and the period
        sums take its integrals in proportion.  Steps go on from its end.  :meth:`reset`
        and :meth:`reconfigure` drop the rest of a snap.  A snap this stepper or a copy of
        it (a forecast, see ``ahead``) resolved before from the same piece and state is taken
        as it was found, at no cost: it is the same snap.

        :raises SolverError: if the balance fails, or (:class:`UnphysicalState`) the step
            ends out of the model (:meth:`check_state`); the state is then left unchanged.
        """
        super().step(dt)
        if self._ahead:
            self._look_ahead(dt)

    def _pieces(self, dt: float) -> Iterator[Piece]:
        """Integrate one step of ``dt`` piece by piece (see :meth:`step`), into the trial."""
        forecast = self._forecast
        if forecast is not None and forecast.dt != dt:
            forecast.cancel()  # of other steps: another path
            self._forecast = None
        elif forecast is not None:
            # Not past the forecast (which falls behind on a machine short of cores): a snap
            # of this step is then being worked out there already, and is not worked out
            # twice.  Mostly it is far ahead, and this returns at once.
            forecast.wait(self.steps + 1)
        config, model = self._config, self._model
        omega = config.omega
        scale = np.array([config.force_scale, config.force_scale, config.torque_scale]) / omega
        phase, x, w, sigma = self.phase, self._x, self._w, self._sigma
        snap_ = self._snap
        started, booked = 0, 0
        remaining = omega * dt
        if snap_ is not None:
            # Within a snap: no boundary falls in it (see _snapped).
            current, end = snap_, snap_.start + snap_.span
            h = end - phase
            if h <= remaining * (1.0 + 1e-9):  # it ends in this call
                phase, x, w, snap_ = end, current.x1, current.w1, None
                remaining = max(remaining - h, 0.0)
            else:
                h, remaining = remaining, 0.0
                phase += h
                x, w = current.at((phase - current.start) / current.span)
            yield h / omega, current.integrals * (h / current.span), PieceEnd.NONE
        for start, h, phase, boundary in step_pieces(phase, remaining):
            snapped = self._book.find(start, h, sigma, x, w)
            booked += snapped is not None
            if snapped is None:
                tried: Tried = {}
                try:
                    x, w, integrals, _, used, _ = _step(model, start, x, w, h, sigma, False,
                                                        None, 0, tried)
                    piece = integrals * scale
                except SolverError:
                    if not model.strokes:
                        raise
                    snapped = self._snapped(start, h, x, w, sigma, tried)
            if snapped is not None:
                snap_, used = snapped
                started += 1
                if snap_.span < h:
                    # It ends within the piece: the rest of the piece from its end (its
                    # integrals added after the snap's, as one piece of no duration).
                    yield 0.0, snap_.integrals, PieceEnd.NONE
                    rest = h - snap_.span
                    x, w, integrals, _, more, _ = _step(model, start + snap_.span, snap_.x1,
                                                        snap_.w1, rest, sigma, False, None, 0)
                    piece = integrals * scale
                    used += more
                    snap_ = None
                else:
                    piece = snap_.integrals * (h / snap_.span)
                    x, w = snap_.at(h / snap_.span)
            self._iterations += used
            yield h / omega, piece, PieceEnd.PERIOD if boundary == TWO_PI else PieceEnd.NONE
            if model.strokes and boundary is not None and boundary != TWO_PI:
                # The driven end turns: the rates jump; solve them for the new stroke.
                sigma = -sigma
                w = _start_rates(model, phase, x, sigma)
        self._trial = (phase, x, w, sigma, snap_, started, booked)

    def _check_end(self, sums: list[float]) -> None:
        phase, x, w = self._trial[:3]
        self.check_state(x, w, np.asarray(sums))

    def _commit(self) -> None:
        phase, x, w, sigma, snap_, started, booked = self._trial
        self.phase, self._x, self._w, self._sigma, self._snap = phase, x, w, sigma, snap_
        self.snaps += started
        self.snaps_booked += booked
