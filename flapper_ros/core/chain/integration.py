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
A chain's path over one stroke (granular) or half period (viscous), and the snap.

Numerics as in the one-link core (:mod:`flapper_ros.core.dynamics`): an index-1 DAE
``theta' = rate(t) w``, ``R(theta, w) = 0``, integrated by the 2-stage Radau IIA method
(L-stable, order 3), Newton's method on the 2N stage rates with the exact Jacobian.  In
granular media ``w = dtheta/dy`` and ``R`` has no ``t``: a stroke is autonomous in the driven
end's travel.  A soft granular chain's quasi-static path ends soon after the turning point (a
fold); it then snaps, which the model takes as one implicit step from the fold to the end of
a branch of balances (:func:`snap`).
"""

from __future__ import annotations

import math
from typing import Sequence

from flapper_ros.core.chain import kernels as ck
from flapper_ros.core.chain.ahead import BASELINE
from flapper_ros.core.chain.model import ChainModel, totals
from flapper_ros.core.deadline import Deadline
from flapper_ros.core.dynamics import GranularModel, SolverError
from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.rod_kernels import A21, A22, C1
import numpy as np

MAX_HALVINGS = 6
MAX_SNAP = math.pi / 4  # the longest snap (see snap)
SNAP_TOL = 1e-7  # the snap's ends found to this, in phase (see snap)
REGULAR = 12  # Newton iterations of a step in a snap's continuation (see snap)

# Stage rates ``(w1, w2)`` of one Radau step.
Stages = tuple[np.ndarray, np.ndarray]
# Stage rates by step number, from an earlier pass over the same steps (Newton's start);
# under SNAP_HINT, ``([fold, jump], [])`` of the pass's last snap (see snap), where the
# next level's steps are graded.
Warm = dict[int, Stages]
SNAP_HINT = -1
# ``(t, link angles)`` after each step of a pass.
ChainTrace = list[tuple[float, np.ndarray]]
# One step of :func:`_step`: x, w, wrench integrals, dx/dx0, iterations, stage rates.
_StepResult = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, Stages | None]
# One Radau step's, as _StepResult's with its stage rates.
_RadauStep = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, Stages]
# Radau steps already tried from one state, by their arguments (see _radau).
Tried = dict[tuple[float, float, float, bool, bytes, bytes, bytes, int],
             tuple[_RadauStep | None, int]]


def _start(model: ChainModel) -> float:
    # Granular: one stroke of the driven end, from the turning point at -pi/2; viscous: any
    # half period.
    return -math.pi / 2 if model.strokes else 0.0


def integrate(model: ChainModel, t: float, x: np.ndarray, w: np.ndarray, steps: Sequence[float],
              sigma: float, sensitivity: bool = False, warm: Warm | None = None,
              trace: ChainTrace | None = None, snap_tol: float = SNAP_TOL,
              deadline: Deadline | None = None
              ) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float], np.ndarray | None,
                         int]:
    """
    Take Radau steps of the given sizes from ``(t, x, w)`` within one stroke.

    A granular step that finds no balance (a soft chain snapping, see :func:`snap`) is
    replaced by the snap, resolved on the continuous travel to ``snap_tol`` in phase; the
    steps go on from the snap's end to the next node of the grid.

    :param warm: stage rates by step number from an earlier pass over the same steps, as
        Newton's starting point; updated.
    :param deadline: checked before every step (and within a snap).
    :raises TimeLimitError: once ``deadline`` has passed.
    :return: ``(x, w, (int F_x dt, int F_y dt, int torque dt), dx/dx_start, iterations)``;
        the torque about the driven end, the integrals by the method's stage weights.
    """
    n = x.size
    total = np.zeros(3)
    monodromy = np.eye(n) if sensitivity else None
    iterations = 0
    k = 0
    node = t  # where step k of the grid starts; t is past it after a snap
    last: tuple[float, float, Stages] | None = None  # the last step's start, h, stages
    while k < len(steps):
        if deadline is not None:
            deadline.check()
        full = t == node
        h = steps[k] if full else node + steps[k] - t
        guess = warm.get(k) if warm is not None and full else None
        if guess is None and last is not None:
            guess = _extrapolated(*last, t, h)
        tried: Tried = {}
        # Halving a step that holds the fold cannot get across it, and costs as much as the
        # snap's own fold search: in a step at whose start or end, or within which, the last
        # pass snapped (steps are graded to end at its fold), the fold search starts at once.
        hint = warm.get(SNAP_HINT) if warm is not None else None
        near = hint is not None and t - 1e-9 * h <= hint[0][0] <= t + h * (1.0 + 1e-9)
        depth = MAX_HALVINGS if near else 0
        try:
            x_new, w, wrench, sens, used, stages = _step(model, t, x, w, h, sigma,
                                                         sensitivity, guess, depth, tried)
        except SolverError:
            if not model.strokes:
                raise
            h, (x_new, w, wrench, sens, used, stages), where = snap(
                model, t, x, w, h, sigma, snap_tol, sensitivity, deadline, tried)
            if warm is not None:
                warm[SNAP_HINT] = (np.array(where), np.zeros(0))
            full = False
        iterations += used
        if warm is not None and stages is not None and full:
            warm[k] = stages
        last = None if stages is None else (t, h, stages)
        x = x_new
        total += wrench
        if monodromy is not None:
            monodromy = sens @ monodromy
        t += h
        # On to the next node of the grid (after a snap, the first beyond its end).
        node += steps[k]
        k += 1
        while k < len(steps) and node + steps[k] <= t + 1e-9 * steps[k]:
            node += steps[k]
            k += 1
        if t > node + 1e-9 * h and k == len(steps):
            raise SolverError(f'a snap of the chain ends beyond the steps (t={t!r})')
        if t < node + 1e-9 * h:
            t = node
        if trace is not None:
            trace.append((t, x.copy()))
    return x, w, (float(total[0]), float(total[1]), float(total[2])), monodromy, iterations


def _extrapolated(t0: float, h0: float, stages: Stages, t: float, h: float) -> Stages:
    """Stage rates of a step ``(t, h)``, linear in time through a step ``(t0, h0)``'s."""
    w1, w2 = stages
    slope = (w2 - w1) / ((1.0 - C1) * h0)
    return (w2 + slope * (t + C1 * h - t0 - h0), w2 + slope * (t + h - t0 - h0))


def _turning(model: ChainModel, t: float) -> bool:
    """Whether ``t`` is a turning point of the driven end (granular only)."""
    return model.strokes and abs(math.cos(t)) < 1e-9


def _radau(model: ChainModel, t0: float, x0: np.ndarray, h: float, sigma: float,
           sensitivity: bool, guess: Stages, tried: Tried | None = None,
           newton_max: int = ck.NEWTON_MAX) -> tuple[_RadauStep | None, int]:
    """
    One Radau step from Newton's start ``guess``: its result (None if none), iterations.

    :param tried: the steps tried before from the same state, by their arguments; the step
        is taken from there if it was (the kernel is a function of its arguments alone, so
        that is the step it would take), and kept there.  A failing step costs 40 Newton
        iterations, and within one step's failure the same trial recurs: a halved step's
        first trial is its parent's longer one, the snap's fold search starts with the
        halved steps' first trials, its short steps try each other's spans (at K = 0.1, N =
        10 a third of the snap's Radau steps).
    """
    key = None
    if tried is not None and not BASELINE:
        key = (t0, h, sigma, sensitivity, x0.tobytes(), guess[0].tobytes(), guess[1].tobytes(),
               newton_max)
        known = tried.get(key)
        if known is not None:
            return known
    found = _radau_step(model, t0, x0, h, sigma, sensitivity, guess, newton_max)
    if key is not None and tried is not None:
        tried[key] = found
    return found


def _radau_step(model: ChainModel, t0: float, x0: np.ndarray, h: float, sigma: float,
                sensitivity: bool, guess: Stages, newton_max: int = ck.NEWTON_MAX
                ) -> tuple[_RadauStep | None, int]:
    kind, mu2, weight, inv_gamma, springs = model.kernel_args
    ok, w1, w2, _, x2, used, links1, links2, sens, _ = ck.chain_radau(
        kind, mu2, weight, inv_gamma, springs, model.b, sigma, t0, h, x0, guess[0], guess[1],
        sensitivity, newton_max)
    if not ok:
        return None, used
    wrench = h * (A21 * totals(links1) + A22 * totals(links2))
    return (x2, w2, wrench, sens, used, (w1, w2)), used


def _step(model: ChainModel, t0: float, x0: np.ndarray, w0: np.ndarray, h: float, sigma: float,
          sensitivity: bool, guess: Stages | None, depth: int, tried: Tried | None = None
          ) -> _StepResult:
    """
    One Radau step; on failure other starting points for Newton, then halved.

    :param tried: as :func:`_radau`'s, shared by the trials and halvings.

    :return: ``(x, w, wrench integrals, dx/dx0, iterations, stage rates)``; without
        ``sensitivity`` dx/dx0 is the identity (as the kernel's), and the stage rates are
        None for a halved step.
    """
    first = (w0, w0) if guess is None else guess
    result, used = _radau(model, t0, x0, h, sigma, sensitivity, first, tried)
    if result is None and model.strokes:
        # Granular: where the springs hold nearly all the medium can give (the start of a
        # stroke) Newton's method converges from some points only. Try rest, a slow turn
        # against the stroke, then the stage angles of a longer step (whose rates are
        # smaller: easier) as continuation.
        trials: list[Stages | None] = [(np.zeros(x0.size),) * 2,
                                       (np.full(x0.size, -sigma),) * 2, None]
        for trial in trials:
            if trial is None:
                for factor in (2.0, 4.0):
                    longer, spent = _radau(model, t0, x0, factor * h, sigma, False, first,
                                           tried)
                    used += spent
                    if longer is not None:
                        trial = longer[5]
                        break
                else:
                    break
            result, spent = _radau(model, t0, x0, h, sigma, sensitivity, trial, tried)
            used += spent
            if result is not None:
                break
    if result is not None:
        return result[:4] + (used, result[5])
    if depth >= MAX_HALVINGS or _turning(model, t0):
        raise SolverError(f'implicit step did not converge (t={t0!r}, h={h!r})')
    xa, wa, fa, sa, ia, _ = _step(model, t0, x0, w0, h / 2, sigma, sensitivity, None, depth + 1,
                                  tried)
    xb, wb, fb, sb, ib, _ = _step(model, t0 + h / 2, xa, wa, h / 2, sigma, sensitivity, None,
                                  depth + 1, tried)
    return xb, wb, fa + fb, (sb @ sa if sensitivity else np.eye(x0.size)), used + ia + ib, None


def snap(model: ChainModel, t: float, x: np.ndarray, w: np.ndarray, h: float, sigma: float,
         tol: float = SNAP_TOL, sensitivity: bool = False, deadline: Deadline | None = None,
         tried: Tried | None = None) -> tuple[float, _StepResult, tuple[float, float]]:
    """
    Resolve a soft granular chain's snap, where a step ``(t, h)`` from ``(x, w)`` failed.

    Near a stroke's start a soft chain's quasi-static path ends at a fold: its springs then
    hold more than any balance of the new stroke gives, and the chain must jump.  First the
    fold: single steps from ``t``, of ``h / 2`` and halved at each failure down to ``tol``.
    Then the jump: one implicit step from the fold, the shortest on the branch of solutions
    through the step of ``MAX_SNAP``, to ``tol``; its end is a Radau step's, its wrench
    that at its end times its span (backward Euler).  Both are found on the continuous
    travel, so the snap does not depend on the step grid.  Newton's method starts on the
    secant through the branch's last two solutions: from the last one alone it converged
    only on ever shorter decrements near the branch's end, which took 60 times as many
    steps, and F's error from the end was 4e-4 relative at ``tol`` = 1e-5, not 3e-7 (K =
    0.1, N = 10).

    :return: ``(span, step, (fold, jump))``: the span from ``t`` to the jump's end, the step
        over it as :func:`_step`'s (the stage rates None), and where the fold and jump were
        (the jump 0 where a short step went on: no fold).
    :raises SolverError: if no step of up to ``MAX_SNAP`` has a balance.
    :param tried: the Radau steps tried from ``(t, x)`` (by the failed step), as
        :func:`_radau`'s; the snap's own are kept there too.
    :raises TimeLimitError: once ``deadline`` (checked at every trial step) has passed.
    """
    tried = {} if tried is None else tried
    n = x.size
    spent = 0
    fold, x_f, w_f, wrench, sens = t, x, w, np.zeros(3), np.eye(n)
    guess: Stages = (w, w)
    last: tuple[float, float, Stages] | None = None
    s = 0.5 * h
    while s > tol:
        if deadline is not None:
            deadline.check()
        if last is not None:
            guess = _extrapolated(*last, fold, s)
        trial, used = _radau(model, fold, x_f, s, sigma, sensitivity, guess, tried)
        spent += used
        if trial is None:
            s *= 0.5
            continue
        x_f, w_f = trial[0], trial[1]
        wrench = wrench + trial[2]
        sens = trial[3] @ sens
        last = (fold, s, trial[5])
        fold += s

    # Not a fold if a short step from there has a balance: where links stop turning (their
    # rates 0 in a stick, the granular torque flat in them) Newton's method fails on the
    # path, and a step across goes on (measured at K = 0.1, N = 10: stuck links at phase
    # 0.009, then the fold at 0.018).
    for short in (MAX_SNAP / 512.0, MAX_SNAP / 256.0, MAX_SNAP / 128.0, MAX_SNAP / 64.0):
        try:
            x_s, w_s, across, across_sens, used, _ = _step(model, fold, x_f, w_f, short, sigma,
                                                           sensitivity, None, MAX_HALVINGS,
                                                           tried)
        except SolverError:
            continue
        return (fold - t + short,
                (x_s, w_s, wrench + across, across_sens @ sens, spent + used, None),
                (fold, 0.0))
    # The jump: the step of MAX_SNAP (from any of _step's starts), its solution followed
    # down in span, the decrement halved at each failure, to where it ends.  Not the
    # shortest span that converges from some start: those are scattered (measured at K =
    # 0.3, N = 8: 0.055-0.06, 0.1-0.11 and from 0.12 on), and the first one a search finds
    # changes with the chain's shape at random; nor a shorter span's branch, for the same
    # reason (K = 0.1, N = 10: the branch through 0.098 ends at 0.0925 when that span
    # converges, that through 0.196 at 0.155, the thrust 0.4 % apart).
    span = MAX_SNAP
    try:
        found = _step(model, fold, x_f, w_f, span, sigma, sensitivity, None, MAX_HALVINGS,
                      tried)
    except SolverError:
        raise SolverError(f'no balance of the chain within {MAX_SNAP:.3g} rad of a snap '
                          f'(t={fold!r})') from None
    spent += found[4]
    stages = (w_f, w_f) if found[5] is None else found[5]
    step = 0.25 * span
    before: tuple[float, Stages] | None = None  # the accepted span and stages before
    while step > tol:
        if deadline is not None:
            deadline.check()
        guess = stages
        if before is not None:
            # Newton's start on the secant through the last two solutions of the branch.
            ratio = step / (before[0] - span)
            guess = (stages[0] + ratio * (stages[0] - before[1][0]),
                     stages[1] + ratio * (stages[1] - before[1][1]))
        # A trial of more than REGULAR iterations is refused: Newton's method stops after one
        # more (a trial without a balance took NEWTON_MAX, 40: at N = 20 a tenth of the
        # orbit search's time), which refuses the same trials.
        trial, used = _radau(model, fold, x_f, span - step, sigma, sensitivity, guess, tried,
                             REGULAR + 1)
        spent += used
        if trial is None or used > REGULAR or span - step <= 0.0:
            step *= 0.5
        else:
            before = (span, stages)
            span, found, stages = span - step, trial, trial[5]
    x_s, w_s, _, jump_sens = found[:4]
    # The wrench over the jump as a backward Euler step's: the span times the wrench at its
    # end.  The quasi-static model has no path across a snap, and the Radau step's own
    # quadrature weighs its first stage, one root of a system with several: Newton's start
    # picked among them, and F moved by up to 2 % (K = 0.3, N = 4) while the jump's end
    # stayed within 1e-9.  The balance at the fold is not unique either.
    jump = span * totals(model.balance(fold + span, x_s, w_s, sigma)[3])
    return (fold - t + span, (x_s, w_s, wrench + jump, jump_sens @ sens, spent, None),
            (fold, span))


def _start_rates(model: ChainModel, t0: float, x0: np.ndarray, sigma: float = 1.0
                 ) -> np.ndarray:
    """
    Rates that balance the chain at a stroke's start, or a guess of them.

    Newton's method from rest; failing that (granular: from rest every link is nearly
    normal to its motion, where the torque is flat in ``w``), from the rate of link 0 alone
    as a rod on spring 0 (one dimension, where Newton's method with backtracking is safe).
    """
    kind, mu2, weight, inv_gamma, springs = model.kernel_args
    v0 = model.drive(t0, sigma)
    ok, w0, _ = ck.chain_solve(kind, mu2, weight, inv_gamma, springs, v0, x0,
                               np.zeros(x0.size))
    if ok or not model.strokes:
        return w0
    # The one-link core's bracketed solve: phi = sigma theta, its w = sigma dtheta/dy.
    rod = GranularModel(GranularMedium(model.ratio, model.gamma0), model.b, springs[0])
    try:
        w1 = sigma * rod.solve(t0, rod.admissible(sigma * x0[0]))[0]
    except SolverError:
        w1 = 0.0
    guess = np.full(x0.size, w1)
    if x0.size == 1:
        return guess
    ok, w0, _ = ck.chain_solve(kind, mu2, weight, inv_gamma, springs, v0, x0, guess)
    return w0 if ok else guess


def half_period(model: ChainModel, x0: Sequence[float] | np.ndarray, steps: Sequence[float],
                sensitivity: bool = False, warm: Warm | None = None,
                trace: ChainTrace | None = None, snap_tol: float = SNAP_TOL,
                deadline: Deadline | None = None
                ) -> tuple[np.ndarray, float, np.ndarray | None]:
    """
    Integrate half a period (granular: one stroke) from the joint angles ``x0``.

    :return: ``(x_end, F, dx_end/dx0)``, ``F = -(1/pi) int F_x dt`` over the half period,
        which at the periodic orbit is the mean thrust.
    """
    t0 = _start(model)
    start = np.asarray(x0, dtype=float)
    # The rates at the start only seed Newton's method in the first step: the implicit step
    # needs no balance at its start. A chain whose springs hold almost all the medium can
    # give (at the turning point, joint 0 of a stiff chain) may have none there: it then
    # swings across within the first step, as the L-stable step resolves.
    w0 = _start_rates(model, t0, start)
    if trace is not None:
        trace.append((t0, start.copy()))
    x, _, (fx, _, _), monodromy, _ = integrate(model, t0, start, w0, steps, 1.0, sensitivity,
                                               warm, trace, snap_tol, deadline)
    return x, -fx / math.pi, monodromy
