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
The one stepping interface of the flapper's steppers, and the period loop they share.

:class:`FlapperStepper` is to the steppers what scipy's ``OdeSolver`` is to its methods:
:meth:`FlapperStepper.step` validates ``dt``, runs the pieces a subclass integrates
(:meth:`~FlapperStepper._pieces`, as ``OdeSolver.step`` runs ``_step_impl``), sums each
piece's wrench into the period's integrals, ends a period where a piece says so, checks the
state the pieces reached (:meth:`~FlapperStepper._check_end`) and commits it
(:meth:`~FlapperStepper._commit`), or on a :class:`SolverError` counts the failure and leaves
everything as it was.  A subclass keeps its trial state in the generator's locals and hands
it over at the generator's end (see the contract in ``_pieces``).

The accessors a node needs (``b``, ``K``, joints, the chain's points, whether it follows
commands) are here too, so that no caller branches on a stepper's class.
"""

from __future__ import annotations

import enum
import math
from typing import Iterable, Iterator, NamedTuple

from flapper_ros.core.errors import ConfigurationError, SolverError
from flapper_ros.core.jit import kernel
from flapper_ros.core.parameters import FlapperConfig

__all__ = ['FlapperStepper', 'JointValues', 'next_boundary', 'Piece', 'PieceEnd',
           'RodStepper', 'step_pieces', 'StepPiece', 'TWO_PI', 'UnphysicalState', 'Wrench']

TWO_PI = 2.0 * math.pi


class UnphysicalState(SolverError):
    """A step ended outside the bounds the model itself sets; the state is left unchanged."""


class Wrench(NamedTuple):
    """
    Force of the medium on the rod [N] and its torque about the hinge [N m].

    Frame: ``x`` along the rod at rest, ``y`` along the actuation; ``torque`` about ``z``.
    """

    force_x: float
    force_y: float
    torque: float


class JointValues(NamedTuple):
    """What ``joint_states`` publishes: per joint (hinges, then the drive), and the wrench."""

    positions: list[float]   # rad, then m
    velocities: list[float]  # rad/s, then m/s
    efforts: list[float]     # N m, then N
    wrench: Wrench


# --- the split of a step at the drive's phase boundaries ------------------------------------


@kernel
def next_boundary(phase: float, remaining: float, slack: float) -> tuple[float, float, bool]:
    """
    Return the next boundary after ``phase``, the phase to it, and whether a step reaches it.

    The boundaries are the driven end's turning points ``pi/2``, ``3 pi/2`` and the
    period's end ``2 pi``; a step of ``remaining`` reaches one if it ends no more than
    ``slack`` short of it.
    """
    boundary = 0.5 * math.pi if phase < 0.5 * math.pi else (
        1.5 * math.pi if phase < 1.5 * math.pi else TWO_PI)
    h = boundary - phase
    return boundary, h, remaining >= h - slack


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
    one step late because of it.  The rigid stepper and the chain's walk a step the same way
    (and the compiled plain steps, through :func:`next_boundary`).
    """
    remaining = span
    slack = 1e-9 * remaining
    while remaining > slack:
        boundary, h, reached = next_boundary(phase, remaining, slack)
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


# --- the stepping interface -----------------------------------------------------------------


class PieceEnd(enum.Enum):
    """What the end of a piece means for the period's integrals."""

    NONE = 0     # nothing: the period goes on
    PERIOD = 1   # a period ends: its mean wrench is taken, the integrals restart
    RESTART = 2  # the integrals restart without a period counted (a first cycle's start)


# What FlapperStepper._pieces yields for one piece of a step (a plain tuple: it is made
# millions of times): its duration [s], the integrals of the wrench over it [N s, N s,
# N m s], and what its end means for the period.
Piece = tuple[float, Iterable[float], PieceEnd]


def check_step(dt: float) -> None:
    """
    Refuse a time step that is not finite and > 0.

    :raises ConfigurationError: (a ``ValueError``) naming ``dt``.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ConfigurationError(f'dt must be finite and > 0, got {dt!r}')


class FlapperStepper:
    """
    A fixed-step integrator of a flapper for a timer-driven node; SI units.

    State common to all: :attr:`time` [s], :attr:`periods` completed, :attr:`period_mean`
    (the last one's mean :class:`Wrench`, or None), counters :attr:`steps`,
    :attr:`solver_iterations`, :attr:`failures`.  A subclass supplies:

    - ``_pieces(dt)``: a generator that integrates one step of ``dt`` from the committed
      state, piece by piece, yielding a ``Piece`` ``(duration, integrals, end)`` for each,
      adding its Newton iterations to ``self._iterations``, and at its end storing the
      trial state where
      ``_check_end`` and ``_commit`` find it; it must not change the committed state.  A
      :class:`SolverError` from it leaves the committed state as it was;
    - ``_check_end(sums)``: raise :class:`UnphysicalState` if the trial state (and the
      period's integrals ``sums`` so far) is out of the model;
    - ``_commit()``: make the trial state the state;
    - ``_config``, the accessors below that raise ``NotImplementedError``, and ``reset``,
      ``reconfigure``, ``sample``, ``wrench``.
    """

    # Whether the driven end follows commands (:meth:`offer`) rather than a waveform.
    takes_commands = False
    # The configuration in force, set by the subclass (a chain's model is made from it).
    _config: FlapperConfig

    def _start_counters(self) -> None:
        self.steps = 0
        self.solver_iterations = 0
        self.failures = 0
        self._iterations = 0

    def _start_period(self) -> None:
        """Time 0, no period yet (a subclass's ``reset`` calls this)."""
        self.time = 0.0
        self.periods = 0
        self.period_mean: Wrench | None = None
        self._sums = [0.0, 0.0, 0.0]
        self._period_time = 0.0

    # --- stepping ------------------------------------------------------------------------

    def step(self, dt: float) -> None:
        """
        Advance ``dt`` seconds.

        :raises ConfigurationError: (a ``ValueError``) if ``dt`` is not finite and > 0.
        :raises SolverError: if the model's balance fails, or (:class:`UnphysicalState`) the
            step ends beyond the model's bounds; the state is then left unchanged.
        """
        check_step(dt)
        s0, s1, s2 = self._sums
        period_time = self._period_time
        periods, period_mean = self.periods, self.period_mean
        self._iterations = 0
        try:
            for duration, (i0, i1, i2), end in self._pieces(dt):
                s0, s1, s2 = s0 + i0, s1 + i1, s2 + i2
                period_time += duration
                if end is PieceEnd.NONE:
                    continue
                if end is PieceEnd.PERIOD:
                    periods += 1
                    period_mean = Wrench(float(s0) / period_time, float(s1) / period_time,
                                         float(s2) / period_time)
                s0 = s1 = s2 = period_time = 0.0
            sums = [float(s0), float(s1), float(s2)]
            self._check_end(sums)
        except SolverError:
            self.failures += 1
            raise
        self._commit()
        self._sums, self._period_time = sums, float(period_time)
        self.periods, self.period_mean = periods, period_mean
        self.time += dt
        self.steps += 1
        self.solver_iterations += self._iterations

    def advance(self, dt: float, count: int) -> int:
        """
        Take up to ``count`` steps of ``dt``, as many calls of :meth:`step` would.

        Runs of steps a subclass can take faster go to :meth:`_plain_run` (the one-link
        stepper's compiled plain steps), the others to :meth:`step`.  It stops after a step
        that completes a period, so that a caller sees each :attr:`period_mean` at the step
        that ends that period.

        :return: the steps taken.
        :raises ValueError, SolverError: as :meth:`step`; the steps before the failing one
            are taken (:attr:`steps` counts them).
        """
        check_step(dt)
        taken = 0
        while taken < count:
            taken += self._plain_run(dt, count - taken)
            if taken == count:
                break
            periods = self.periods
            self.step(dt)
            taken += 1
            if self.periods != periods:
                break
        return taken

    def warm_up(self, dt: float) -> None:
        """
        Step a scratch copy (this one) so that the stepper it copies starts at full speed.

        The base: a step and a run of plain steps, which load the compiled kernels.  A
        subclass may do more that the copied stepper then finds done (a chain: its first
        snap, see :meth:`flapper_ros.core.chain.ChainStepper.warm_up`).
        """
        self.step(dt)
        self.advance(dt, 1)

    def close(self) -> None:
        """End the work the stepper does in threads of its own, and wait for it (none here)."""

    def _plain_run(self, dt: float, count: int) -> int:
        """Take up to ``count`` steps that end no period, as :meth:`step` would; how many."""
        return 0

    def _pieces(self, dt: float) -> Iterator[Piece]:
        raise NotImplementedError

    def _check_end(self, sums: list[float]) -> None:
        raise NotImplementedError

    def _commit(self) -> None:
        raise NotImplementedError

    # --- what a node reads ---------------------------------------------------------------
    # One stub per member of the interface, each raising NotImplementedError (a subclass
    # supplies it): the same shape, repeated by design (what `duplicates` pairs here).

    @property
    def config(self) -> FlapperConfig:
        """Return the SI configuration in force."""
        return self._config

    @property
    def b(self) -> float:
        """Return the dimensionless amplitude ``b`` of the driven end."""
        return self._config.b

    @property
    def K(self) -> float:  # noqa: N802 (the paper's name)
        """Return the dimensionless stiffness (a chain's: the filament's, ``config.K``)."""
        return self._config.K

    @property
    def links(self) -> int:
        """Return how many rigid links the flapper has: 1 for the paper's rod."""
        return 1

    def joint_values(self) -> JointValues:
        """
        Return the positions, velocities and efforts of ``joint_states`` and the wrench.

        Hinges, then the drive: a hinge's angle [rad], rate [rad/s] and its spring's torque
        on the link after it [N m]; the drive's position [m], velocity [m/s], and the
        actuator's force along ``y`` [N], which the massless rod makes equal and opposite
        to the medium's ``force_y``.
        """
        raise NotImplementedError

    def chain_points(self) -> list[tuple[float, float]]:
        """Return the driven end, the joints and the tip [m] in the node's frame."""
        raise NotImplementedError

    def state_text(self) -> str:
        """Say where the flapper is, for a log line or a fault."""
        raise NotImplementedError

    def finite(self) -> bool:
        """Return whether the published angles are finite."""
        raise NotImplementedError

    def offer(self, stamp: float | None, position: float,
              velocity: float | None = None) -> str | None:
        """Take a drive command; ``None`` if accepted, else why not (see ``takes_commands``)."""
        return 'drive_source is waveform: set drive_source command to follow commands'


class RodStepper(FlapperStepper):
    """
    A stepper of the paper's one rigid rod: its readings from ``theta`` and :meth:`sample`.

    A subclass supplies :attr:`theta`, :attr:`hinge_position` and :meth:`sample`
    (``(theta, theta_dot, hinge_position, hinge_velocity, spring_torque, wrench)``).
    """

    @property
    def theta(self) -> float:
        """Rod angle from the rest direction [rad]."""
        raise NotImplementedError

    @property
    def hinge_position(self) -> float:
        """Displacement of the driven end along ``y`` [m]."""
        raise NotImplementedError

    def sample(self) -> tuple[float, float, float, float, float, Wrench]:
        raise NotImplementedError

    def joint_values(self) -> JointValues:
        theta, theta_dot, position, velocity, torque, wrench = self.sample()
        return JointValues([theta, position], [theta_dot, velocity], [torque, -wrench.force_y],
                           wrench)

    def chain_points(self) -> list[tuple[float, float]]:
        length, hinge_y, theta = self.config.length, self.hinge_position, self.theta
        return [(0.0, hinge_y), (length * math.cos(theta), hinge_y + length * math.sin(theta))]

    def state_text(self) -> str:
        return f'theta = {self.theta:.9g} rad'

    def finite(self) -> bool:
        return math.isfinite(self.theta)
