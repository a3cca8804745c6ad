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
The N-link flapper: N rigid links of length ``L/N`` joined by N torsional springs.

Spring ``i`` joins link ``i`` to link ``i - 1``; spring 0 joins link 0 to the driven end, as
the paper's one spring does, so ``links = 1`` is the paper's flapper exactly.  The medium acts
on every link with the paper's force densities (granular RFT, eqs. 2.5-2.6, or viscous RFT,
eq. 2.3); the balance of torque on each sub-chain about its joint (the model and its
Jacobian: :mod:`flapper_ros.core.chain_kernels`) gives the N joint rates.

Stiffness.  ``K`` is the dimensionless bending stiffness of the filament the chain stands
for, ``A / (C_par L^3)`` (granular) or ``A / (xi_perp omega L^4)`` (viscous); spring ``i`` is
``K_i = N K p_i`` with the profile ``p`` (default 1: the uniform ``kappa_i = A N / L``).  For
one link that is the paper's ``K_g = kappa / (C_par L^2)`` or ``K_v = kappa / (xi_perp L^3
omega)``, with ``kappa = A / L``; an SI configuration's ``stiffness`` is read the same way.

Dimensionless numbers (:func:`sperm_number`):

- viscous: the sperm number ``Sp = L (xi_perp omega / A)^(1/4) = K^(-1/4)``, the filament's
  length over the length on which bending and viscous drag balance (Wiggins & Goldstein
  1998);
- granular analogue: the drag does not depend on speed, so no frequency enters; bending
  torque ``A / l`` balances the granular torque ``C_par l^2`` on a length
  ``l_g = (A / C_par)^(1/3)``, and ``Sp_g = L / l_g = K^(-1/3)``.  Over one stroke the
  filament bends on that length; the amplitude ``b`` sets only how much of the stroke the
  turning points take (paper sec. IV B: at ``b >> 1`` the thrust depends on ``K`` alone).

Numerics as in the one-link core (:mod:`flapper_ros.core.dynamics`): an index-1 DAE
``theta' = rate(t) w``, ``R(theta, w) = 0``, integrated by the 2-stage Radau IIA method
(L-stable, order 3), Newton's method on the 2N stage rates with the exact Jacobian.  In
granular media ``w = dtheta/dy`` and ``R`` has no ``t``: a stroke is autonomous in the driven
end's travel.  The periodic orbit is the fixed point of the half-period map ``theta0 ->
-theta(t0 + pi)`` (the mirror symmetry of the one-link flapper holds link by link), found by
Broyden's method (the map contracts strongly: see :func:`_orbit`), and resolution is refined
until Richardson's estimate meets ``rtol``; granular strokes of N > 1 links on steps graded
at their start (:func:`start_steps`).  A soft granular chain's quasi-static path ends soon
after the turning point (a fold); it then snaps, which the model takes as one implicit step
from the fold to the end of a branch of balances (:func:`snap`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
import math
import threading
from typing import NamedTuple, Sequence

from flapper_ros.core import chain_kernels as ck
from flapper_ros.core.asymptotics import granular_large_k_f1
from flapper_ros.core.deadline import Deadline, deadline_of
from flapper_ros.core.dynamics import GranularModel, SolverError, stroke_sign
from flapper_ros.core.granular import GranularMedium
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import step_pieces, TWO_PI, UnphysicalState, Wrench
from flapper_ros.core.thrust import uniform_steps
import numpy as np

__all__ = ['ChainModel', 'ChainSteadyState', 'ChainStepper', 'LinkWrench', 'SolverError',
           'chain_model', 'large_stiffness_thrust', 'mean_thrust', 'sperm_number']

MEDIA = ('granular', 'viscous')
MAX_LINKS = 200
MAX_HALVINGS = 6
MAX_SNAP = math.pi / 4  # the longest snap (see snap)
SNAP_TOL = 1e-7  # the snap's ends found to this, in phase (see snap)
REGULAR = 12  # Newton iterations of a step in a snap's continuation (see snap)
# mean_thrust finds a snap's ends to this times rtol: F's error from the jump's end is
# about 0.15 tol relative (K = 0.3, N = 8; 0.03 tol at K = 0.1, N = 10), a bias that no
# refinement of the steps shows.
SNAP_RTOL = 1e-2

# The model as the kernels take it: kind, sin^2 gamma0, weight, 1/gamma, springs.
KernelArgs = tuple[int, float, float, float, np.ndarray]
# Stage rates ``(w1, w2)`` of one Radau step.
Stages = tuple[np.ndarray, np.ndarray]
# Stage rates by step number, from an earlier pass over the same steps (Newton's start);
# under SNAP_HINT, ``([fold, jump], [])`` of the pass's last snap (see snap), where the
# next level's steps are graded.
Warm = dict[int, Stages]
SNAP_HINT = -1
# ``(t, link angles)`` after each step of a pass.
Trace = list[tuple[float, np.ndarray]]
# One step of :func:`_step`: x, w, wrench integrals, dx/dx0, iterations, stage rates.
_StepResult = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, Stages | None]
# One Radau step's, as _StepResult's with its stage rates.
_RadauStep = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, Stages]


@dataclass(frozen=True)
class ChainModel:
    """
    Dimensionless N-link flapper (see the module docstring for ``K`` and ``springs``).

    :param springs: the joint stiffnesses ``K_i``, spring 0 at the driven end.
    """

    medium: str
    b: float
    K: float  # noqa: N815 (the paper's name)
    springs: tuple[float, ...]
    ratio: float = 1.82
    gamma0: float = math.radians(13.8)
    drag_ratio: float = 2.0
    _arrays: dict[str, KernelArgs] = field(default_factory=dict, compare=False, repr=False)

    @property
    def links(self) -> int:
        return len(self.springs)

    @property
    def strokes(self) -> bool:
        """Whether the dynamics run stroke by stroke (granular: the force reverses)."""
        return self.medium == 'granular'

    @property
    def kernel_args(self) -> KernelArgs:
        """Return the model as the kernels take it: kind, sin^2 g0, weight, 1/gamma, springs."""
        if not self._arrays:
            args: tuple[int, float, float, float]
            if self.medium == 'granular':
                medium = GranularMedium(self.ratio, self.gamma0)
                args = (ck.GRANULAR, medium.mu2, medium.weight, 0.0)
            else:
                args = (ck.VISCOUS, 0.0, 0.0, 1.0 / self.drag_ratio)
            self._arrays['args'] = args + (np.array(self.springs, dtype=float),)
        return self._arrays['args']

    def rate(self, t: float) -> float:
        return abs(self.b * math.cos(t)) if self.strokes else 1.0

    def drive(self, t: float, sigma: float) -> float:
        """Return ``v0``, the driven end's velocity per unit rate (``sigma``, or ``b cos t``)."""
        return sigma if self.strokes else self.b * math.cos(t)

    def balance(self, t: float, theta: np.ndarray, w: np.ndarray, sigma: float = 1.0,
                jacobian: bool = False) -> tuple[np.ndarray, ...]:
        """Return ``(R, dR/dtheta, dR/dw, links)`` of :func:`chain_balance`."""
        return ck.chain_balance(*self.kernel_args, self.drive(t, sigma),
                                np.asarray(theta, dtype=float), np.asarray(w, dtype=float),
                                jacobian)

    def solve(self, t: float, theta: np.ndarray, w: np.ndarray | None = None,
              sigma: float = 1.0) -> np.ndarray:
        """Return the joint rates ``w`` that balance the chain at ``theta``."""
        theta = np.asarray(theta, dtype=float)
        guess = np.zeros(theta.size) if w is None else np.asarray(w, dtype=float)
        ok, w, _ = ck.chain_solve(*self.kernel_args, self.drive(t, sigma), theta, guess)
        if not ok:
            raise SolverError(f'no balance of the chain at theta={theta!r}')
        return w


def chain_model(medium: str, b: float, K: float, links: int = 1,  # noqa: N803
                stiffness_profile: Sequence[float] | None = None, *, ratio: float = 1.82,
                gamma0: float = math.radians(13.8), drag_ratio: float = 2.0) -> ChainModel:
    """
    Build and validate a dimensionless chain: ``K_i = links K stiffness_profile[i]``.

    :param stiffness_profile: ``links`` numbers >= 0 (default all 1); spring 0 may be 0 (a
        free hinge at the driven end) in a viscous fluid.
    """
    b, K, ratio, gamma0, drag_ratio = map(float, (b, K, ratio, gamma0, drag_ratio))  # noqa: N806
    if medium not in MEDIA:
        raise ValueError(f"medium must be 'granular' or 'viscous', got {medium!r}")
    if not math.isfinite(b):
        raise ValueError(f'b must be finite, got {b!r}')
    if not (math.isfinite(K) and K > 0.0):
        raise ValueError(f'K must be finite and > 0, got {K!r}')
    if isinstance(links, bool) or not isinstance(links, int) or not 1 <= links <= MAX_LINKS:
        raise ValueError(f'links must be an integer in [1, {MAX_LINKS}], got {links!r}')
    if stiffness_profile is None:
        profile = [1.0] * links
    else:
        profile = [float(p) for p in stiffness_profile]
    if len(profile) != links:
        raise ValueError(f'stiffness_profile needs {links} values, got {len(profile)}')
    if not all(math.isfinite(p) and p >= 0.0 for p in profile) or (
            medium == 'granular' and not profile[0] > 0.0) or not all(
            p > 0.0 for p in profile[1:]):
        raise ValueError(f'stiffness_profile must be finite and > 0 (spring 0 may be 0 in '
                         f'a viscous fluid), got {profile!r}')
    if medium == 'granular':
        GranularMedium(ratio, gamma0)  # validates
    elif not (math.isfinite(drag_ratio) and drag_ratio > 0.0):
        raise ValueError(f'drag_ratio must be finite and > 0, got {drag_ratio!r}')
    springs = tuple(links * K * p for p in profile)
    return ChainModel(medium, b, K, springs, ratio, gamma0, drag_ratio)


def sperm_number(medium: str, K: float) -> float:  # noqa: N803
    """``Sp = K^(-1/4)`` (viscous) or its granular analogue ``K^(-1/3)`` (module docstring)."""
    if medium not in MEDIA:
        raise ValueError(f"medium must be 'granular' or 'viscous', got {medium!r}")
    return float(K ** (-0.25 if medium == 'viscous' else -1.0 / 3.0))


def large_stiffness_thrust(links: int, K: float, ratio: float = 1.82,  # noqa: N803
                           gamma0: float = math.radians(13.8)) -> float:
    """
    Leading-order granular thrust of a uniform chain at ``K >> 1``: ``c_N F1 / K``.

    The paper's weakly flexible limit (sec. IV A) link by link: the chain translates almost
    straight and normal to itself, so each sub-chain's granular torque about its joint is
    ``(1 + weight)(1 - x_j)^2 / 2`` (``weight = (C_S/C_F) cos gamma0``), balanced by
    ``N K dtheta_j``; the thrust density is ``weight |theta(x)|``.  Hence
    ``c_N = (1/N) sum_j (1 - j/N)^3``: 1 for one link (the paper's ``F1 / K_g``), 1/4 for the
    filament.
    """
    c = sum((1.0 - j / links) ** 3 for j in range(links)) / links
    return c * granular_large_k_f1(ratio, gamma0) / K


# ---------------------------------------------------------------------------------------
# Integration over one stroke / half period
# ---------------------------------------------------------------------------------------

class _Pass(NamedTuple):
    x: np.ndarray
    thrust: float
    monodromy: np.ndarray | None
    trace: Trace


def _start(model: ChainModel) -> float:
    # Granular: one stroke of the driven end, from the turning point at -pi/2; viscous: any
    # half period.
    return -math.pi / 2 if model.strokes else 0.0


def integrate(model: ChainModel, t: float, x: np.ndarray, w: np.ndarray, steps: Sequence[float],
              sigma: float, sensitivity: bool = False, warm: Warm | None = None,
              trace: Trace | None = None, snap_tol: float = SNAP_TOL,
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
        try:
            x_new, w, wrench, sens, used, stages = _step(model, t, x, w, h, sigma,
                                                         sensitivity, guess, 0)
        except SolverError:
            if not model.strokes:
                raise
            h, (x_new, w, wrench, sens, used, stages), where = snap(
                model, t, x, w, h, sigma, snap_tol, sensitivity, deadline)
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
    slope = (w2 - w1) / ((1.0 - ck.C1) * h0)
    return (w2 + slope * (t + ck.C1 * h - t0 - h0), w2 + slope * (t + h - t0 - h0))


def _turning(model: ChainModel, t: float) -> bool:
    """Whether ``t`` is a turning point of the driven end (granular only)."""
    return model.strokes and abs(math.cos(t)) < 1e-9


def _radau(model: ChainModel, t0: float, x0: np.ndarray, h: float, sigma: float,
           sensitivity: bool, guess: Stages) -> tuple[_RadauStep | None, int]:
    """One Radau step from Newton's start ``guess``: its result (None if none), iterations."""
    kind, mu2, weight, inv_gamma, springs = model.kernel_args
    ok, w1, w2, _, x2, used, links1, links2, sens, _ = ck.chain_radau(
        kind, mu2, weight, inv_gamma, springs, model.b, sigma, t0, h, x0, guess[0], guess[1],
        sensitivity)
    if not ok:
        return None, used
    wrench = h * (ck.A21 * _totals(links1) + ck.A22 * _totals(links2))
    return (x2, w2, wrench, sens, used, (w1, w2)), used


def _step(model: ChainModel, t0: float, x0: np.ndarray, w0: np.ndarray, h: float, sigma: float,
          sensitivity: bool, guess: Stages | None, depth: int) -> _StepResult:
    """
    One Radau step; on failure other starting points for Newton, then halved.

    :return: ``(x, w, wrench integrals, dx/dx0, iterations, stage rates)``; without
        ``sensitivity`` dx/dx0 is the identity (as the kernel's), and the stage rates are
        None for a halved step.
    """
    first = (w0, w0) if guess is None else guess
    result, used = _radau(model, t0, x0, h, sigma, sensitivity, first)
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
                    longer, spent = _radau(model, t0, x0, factor * h, sigma, False, first)
                    used += spent
                    if longer is not None:
                        trial = longer[5]
                        break
                else:
                    break
            result, spent = _radau(model, t0, x0, h, sigma, sensitivity, trial)
            used += spent
            if result is not None:
                break
    if result is not None:
        return result[:4] + (used, result[5])
    if depth >= MAX_HALVINGS or _turning(model, t0):
        raise SolverError(f'implicit step did not converge (t={t0!r}, h={h!r})')
    xa, wa, fa, sa, ia, _ = _step(model, t0, x0, w0, h / 2, sigma, sensitivity, None, depth + 1)
    xb, wb, fb, sb, ib, _ = _step(model, t0 + h / 2, xa, wa, h / 2, sigma, sensitivity, None,
                                  depth + 1)
    return xb, wb, fa + fb, (sb @ sa if sensitivity else np.eye(x0.size)), used + ia + ib, None


def snap(model: ChainModel, t: float, x: np.ndarray, w: np.ndarray, h: float, sigma: float,
         tol: float = SNAP_TOL, sensitivity: bool = False, deadline: Deadline | None = None
         ) -> tuple[float, _StepResult, tuple[float, float]]:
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
    :raises TimeLimitError: once ``deadline`` (checked at every trial step) has passed.
    """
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
        trial, used = _radau(model, fold, x_f, s, sigma, sensitivity, guess)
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
                                                           sensitivity, None, MAX_HALVINGS)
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
        found = _step(model, fold, x_f, w_f, span, sigma, sensitivity, None, MAX_HALVINGS)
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
        trial, used = _radau(model, fold, x_f, span - step, sigma, sensitivity, guess)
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
    jump = span * _totals(model.balance(fold + span, x_s, w_s, sigma)[3])
    return (fold - t + span, (x_s, w_s, wrench + jump, jump_sens @ sens, spent, None),
            (fold, span))


def _totals(links: np.ndarray) -> np.ndarray:
    """Total force ``(F_x, F_y)`` on the chain and its torque about the driven end."""
    return ck.totals(links)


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
                trace: Trace | None = None, snap_tol: float = SNAP_TOL,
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


def _orbit(model: ChainModel, steps: Sequence[float], x0: np.ndarray, warm: Warm,
           trace: Trace, jacobian: np.ndarray | None, xtol: float,
           snap_tol: float = SNAP_TOL, deadline: Deadline | None = None
           ) -> tuple[np.ndarray, float, np.ndarray]:
    """
    Return the fixed point of ``x0 -> -x_end``, F there, and the map's Jacobian estimate.

    Broyden's method on ``f = x0 + x_end``, from ``jacobian`` (the last level's, or the
    identity).  The map contracts strongly: the chain relaxes within a stroke, and of the
    half-period map's Jacobian only one or two eigenvalues are not negligible (measured: all
    below 1e-4 at K >= 1, 0.86 for K = 0.1 at N = 4), so rank-one updates of the identity
    capture it in a few passes and no sensitivity of the steps is needed.  A step that would
    raise the residual, or leads to a pass with no balance, is halved back towards the best
    point.
    """
    n = x0.size
    jac = np.eye(n) if jacobian is None else jacobian.copy()
    best: tuple[np.ndarray, np.ndarray, float] | None = None  # (x, residual, size)
    x = x0.copy()
    for _ in range(60):
        try:
            trace.clear()
            x_end, thrust, _ = half_period(model, x, steps, warm=warm, trace=trace,
                                           snap_tol=snap_tol, deadline=deadline)
        except SolverError:
            if best is None:
                # From the first guess: back towards the straight chain.
                x = 0.5 * x
                continue
            x = 0.5 * (x + best[0])
            continue
        f = x + x_end
        size = float(np.max(np.abs(f)))
        if best is not None and size > best[2]:
            x = 0.5 * (x + best[0])
            continue
        if best is not None:
            # Broyden's rank-one update from the last accepted step.
            dx, df = x - best[0], f - best[1]
            dx2 = float(dx @ dx)
            if dx2 > 0.0:
                jac += np.outer(df - jac @ dx, dx) / dx2
        best = (x, f, size)
        if size <= xtol * (1.0 + float(np.max(np.abs(x)))):
            return x, thrust, jac
        ok, lu, pivots = ck.lu_factor(jac)
        if not ok:
            jac = np.eye(n)
            ok, lu, pivots = ck.lu_factor(jac)
        x = x - ck.lu_solve(lu, pivots, f)
    raise SolverError('the periodic orbit of the chain was not found')


@dataclass(frozen=True)
class ChainSteadyState:
    """Periodic steady state of a chain, dimensionless."""

    medium: str
    b: float
    K: float  # noqa: N815
    links: int
    mean_thrust: float
    error: float  # estimate of |mean_thrust - exact|
    steps_per_period: int
    orbit_start: tuple[float, ...]  # link angles at the half period's start
    # (steps per period, F) of each level refined, the last the answer's.
    levels: tuple[tuple[int, float], ...] = ()


def crossing_steps(n: int, crossing: float) -> list[float]:
    """
    Return about ``n`` steps over a stroke, graded quadratically at ``crossing`` only.

    For one link: where it passes ``theta = 0`` the thrust density has a ``|t - t*| log|t -
    t*|`` point (as in the one-link core).  Unlike
    :func:`~flapper_ros.core.thrust.graded_steps` the steps are not refined at the turning
    point; the L-stable step takes the rod's swing there in its stride.
    """
    h = math.pi / n
    if not 0.0 < crossing < math.pi:
        return uniform_steps(n)
    first = math.ceil(2.0 * crossing / h)
    second = math.ceil(2.0 * (math.pi - crossing) / h)
    nodes = [crossing * (1.0 - (1.0 - j / first) ** 2) for j in range(first)]
    nodes += [crossing + (math.pi - crossing) * (j / second) ** 2 for j in range(second + 1)]
    return [b - a for a, b in zip(nodes, nodes[1:])]


def start_steps(n: int) -> list[float]:
    """
    Return ``2 n`` steps over a stroke, graded quadratically at its start (longest ``pi/n``).

    At a turning point each joint of a granular chain swings across on a travel ``dy ~
    1/lambda_j`` (its stiff rate), i.e. within ``dt ~ (lambda_j b)^(-1/2)``; uniform steps
    leave the swings of ever smaller scales unresolved, and the thrust then converges
    erratically.  Nodes ``pi (j / 2n)^2`` resolve scales down to ``~h^2``.  The crossings of
    ``theta = 0`` (N of them, one per link) are not graded: their errors, ``~h^2 log h``
    each, are measured to stay below 1e-5 relative from ``n = 64`` on.
    """
    m = 2 * n
    nodes = [math.pi * (j / m) ** 2 for j in range(m + 1)]
    return [b - a for a, b in zip(nodes, nodes[1:])]


def snap_steps(n: int, fold: float, jump: float = 0.0) -> list[float]:
    """
    Return steps over a stroke graded quadratically at its start, at a fold and after a jump.

    A soft chain's path ends at a fold ``fold`` after the stroke's start (see :func:`snap`),
    where its rates vary as the square root of the distance: steps of ``h`` there leave
    errors of ``h^1.5`` that depend on where the fold falls between two nodes.  Steps of
    ``h^2`` at the fold bring them to ``h^3``.  On ``[0, fold]`` the nodes ``fold g(j/m)``
    with ``g(u) = u^2 (3 - 2u)`` (graded at both ends, ``m`` to match :func:`start_steps`'s
    steps at the start); after it ``2 n`` steps graded at it as :func:`start_steps`'s at
    the start, of which the snap skips those it covers.  The path resumes ``jump`` after
    the fold, at a branch's end, where the steps are graded again (measured at K = 0.3, N =
    4: graded at the fold only, the levels' changes stalled at 5e-5 between two doublings;
    graded at the jump's end too, they fall at an order of about 2).
    """
    if not 0.0 < fold < math.pi / 2:
        return start_steps(n)
    m = max(2, math.ceil(2 * n * math.sqrt(3.0 * fold / math.pi)))
    nodes = [fold * u * u * (3.0 - 2.0 * u) for u in (j / m for j in range(m + 1))]
    after = [fold + (math.pi - fold) * (j / (2 * n)) ** 2 for j in range(1, 2 * n + 1)]
    if 0.0 < jump < math.pi - fold:
        # Short steps from the fold still, so the snap starts at it: a step across the jump
        # can converge, to a path of the chain the snap does not take.
        resume = fold + jump
        after = [a for a in after if a < resume] + [
            resume + (math.pi - resume) * (j / (2 * n)) ** 2 for j in range(2 * n + 1)]
    return [b - a for a, b in zip(nodes + after, (nodes + after)[1:])]


def _floor(model: ChainModel) -> float:
    if model.strokes:
        return 1e-3 * 0.5 * (1.0 + model.ratio * math.cos(model.gamma0))
    return 1e-3 * model.b * model.b / 8.0


def _crossing(trace: Trace, t0: float) -> float | None:
    """Offset from ``t0`` where link 0's angle turns negative (linear interpolation)."""
    for (ta, xa), (tb, xb) in zip(trace, trace[1:]):
        if xa[0] > 0.0 >= xb[0]:
            return float(ta + (tb - ta) * xa[0] / (xa[0] - xb[0]) - t0)
    return None


def _first_guess(model: ChainModel) -> np.ndarray:
    """
    Start of the orbit search: granular, half the weakly flexible chain's shape.

    At the turning point the chain holds the shape of the stroke before: each sub-chain
    translating normal to itself carries the torque ``J_max (1 - x_j)^2`` about its joint
    (see :func:`large_stiffness_thrust`), against spring ``j``.  Half of it stays clear of
    the angles the medium cannot hold, and of 0 (a link normal to its motion and not
    turning is where the granular torque is flat in ``w``: Newton has no slope there).
    """
    if not model.strokes:
        return np.zeros(model.links)
    capacity = 0.5 * (1.0 + model.ratio * math.cos(model.gamma0))
    n = model.links
    bends = [0.5 * capacity * (1.0 - j / n) ** 2 / k for j, k in enumerate(model.springs)]
    return np.asarray(np.minimum(np.cumsum(bends), 1.2), dtype=float)


def mean_thrust(model: ChainModel, rtol: float = 1e-6, max_steps: int = 1 << 13, *,
                time_limit: float | None = None, deadline: Deadline | None = None
                ) -> ChainSteadyState:
    """
    Return the chain's periodic steady state and its mean propulsive force ``F``.

    Levels of ``n`` steps per half period, doubled until the Richardson estimate of the
    error (observed order, at most 3) is below ``rtol`` relative (absolute below a floor of
    ``1e-3`` of the medium's capacity, granular, or ``1e-3 b^2 / 8``, viscous).  Granular
    steps are graded at the stroke's start (:func:`start_steps`), for one link where it
    crosses ``theta = 0`` (:func:`crossing_steps`).

    Soft granular chains (measured at ``K <= 0.3``, N >= 4) snap soon after the turning
    point (:func:`snap`, found on the continuous travel to ``SNAP_RTOL * rtol`` in phase);
    their later levels are graded at the last level's fold and jump (:func:`snap_steps`)
    and converge at a measured order of 2 to 3, often alternating in sign, which the error
    estimate assumes; it takes two changes at least.  Measured against rtol = 1e-6 at K =
    0.1 and 0.3, N = 4 to 16: at rtol = 1e-3 and 1e-4 every error within the estimate, the
    largest 0.74 of it.  Some 10-100 times slower than ``K >= 1``.

    :param time_limit: seconds of CPU time allowed (this thread's; None: no limit), checked
        between the steps (:mod:`flapper_ros.core.deadline`).
    :param deadline: a :class:`~flapper_ros.core.deadline.Deadline` to keep instead (one a
        caller can cancel, or shares between computations).
    :raises SolverError: if ``rtol`` is not reached within ``max_steps``, or no orbit found.
    :raises TimeLimitError: if the time runs out (or the deadline is cancelled) first.
    """
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ValueError(f'rtol must be finite and > 0, got {rtol!r}')
    limit = deadline_of(time_limit, deadline)
    n_links = model.links
    if model.b == 0.0:
        return ChainSteadyState(model.medium, model.b, model.K, n_links, 0.0, 0.0, 0,
                                (0.0,) * n_links)
    floor = _floor(model)
    x0 = _first_guess(model)
    previous: float | None = None
    change: float | None = None
    crossing: float | None = None
    jacobian: np.ndarray | None = None
    trace: Trace = []
    warm: Warm = {}
    levels: list[tuple[int, float]] = []
    n = 8
    if not 8.0 * abs(model.b) <= max_steps:
        # (A b beyond the floats' range would double n forever.)
        raise SolverError(f'b = {model.b:g} needs more than {max_steps} steps a half period '
                          "(8 |b| to resolve the driven end's travel)")
    while n < 8.0 * abs(model.b):
        n *= 2
    while n <= max_steps:
        if limit is not None:
            limit.check()
        if model.strokes and n_links > 1:
            # Graded at the fold and the jump's end of the last level's snap, if it had one.
            hint = warm.get(SNAP_HINT)
            steps = (start_steps(n) if hint is None else
                     snap_steps(n, float(hint[0][0]) - _start(model), float(hint[0][1])))
        else:
            steps = uniform_steps(n) if crossing is None else crossing_steps(n, crossing)
        # The stage rates do not carry over to another grid; the last snap's hint does.
        warm = {k: v for k, v in warm.items() if k == SNAP_HINT}
        try:
            x0, thrust, jacobian = _orbit(model, steps, x0, warm, trace, jacobian,
                                          1e-3 * rtol, max(SNAP_RTOL * rtol, 1e-12), limit)
        except SolverError:
            jacobian = None
            if previous is not None:
                raise
            n *= 2
            x0 = _first_guess(model)
            continue
        if model.strokes and n_links == 1:
            crossing = _crossing(trace, _start(model))
        levels.append((2 * len(steps), thrust))
        if previous is not None:
            last, change = change, thrust - previous
            # A snapping chain's levels converge at a measured order of 2 to 3 (the steps
            # into its fold), the others' at up to 3.
            snapping = SNAP_HINT in warm
            top = 2.0 if snapping else 3.0
            if last is None:
                # One change: a snapping chain's first levels can agree by accident
                # (measured at K = 0.1, N = 10: 1.7e-4 apart, 6.8e-4 from the answer).
                error = math.inf if snapping else abs(change)
            elif change and abs(change) <= abs(last) / 4.0 and change * last >= 0.0:
                # Settled: Richardson's estimate at the observed order, and no faster than
                # that order from the last change (a change small by accident is not taken
                # for the error).
                order = min(top, math.log2(abs(last / change)))
                error = max(abs(change) / (2.0 ** order - 1.0), abs(last) / 4.0 ** top)
            elif abs(change) <= abs(last) / 2.0 and change * last < 0.0:
                # Falling and alternating in sign: F lies between the last two levels.
                error = abs(change)
            else:
                # Not settled: the levels may still swing as far as they last did.
                error = max(abs(change), abs(last))
            resolved = crossing is None or 1.5 * crossing * n / math.pi >= 16.0
            if resolved and error <= rtol * max(abs(thrust), floor):
                return ChainSteadyState(model.medium, model.b, model.K, n_links, thrust,
                                        error, 2 * len(steps), tuple(float(v) for v in x0),
                                        tuple(levels))
        previous = thrust
        n *= 2
    raise SolverError(f'mean thrust did not reach rtol={rtol:g} within {max_steps} steps')


# ---------------------------------------------------------------------------------------
# SI stepper
# ---------------------------------------------------------------------------------------

# The orbits start_orbit found last, by chain, and the lock of that cache (nodes search
# orbits in worker threads).
ORBITS_KEPT = 16
_orbits: OrderedDict[ChainModel, ChainSteadyState] = OrderedDict()
_orbits_lock = threading.Lock()


def start_orbit(model: ChainModel, *, deadline: Deadline | None = None) -> ChainSteadyState:
    """
    Return ``mean_thrust(model, rtol=1e-3)``, the orbit a granular chain's stepper starts on.

    Kept for the :data:`ORBITS_KEPT` chains last asked for: a soft chain takes seconds (2.4 s
    at ``K = 0.1``, N = 10), and a node resets the same chain again and again (see
    :meth:`ChainStepper.reset`).  So a node finds it first, within ``deadline`` and outside
    its executor's thread; building the stepper then finds it kept.

    :raises TimeLimitError: if ``deadline`` passes (or is cancelled) first; nothing is kept.
    """
    with _orbits_lock:
        if model in _orbits:
            _orbits.move_to_end(model)
            return _orbits[model]
    found = mean_thrust(model, rtol=1e-3, deadline=deadline)
    with _orbits_lock:
        _orbits[model] = found
        while len(_orbits) > ORBITS_KEPT:
            _orbits.popitem(last=False)
    return found


def kept_orbit(model: ChainModel) -> bool:
    """Whether :func:`start_orbit` has the orbit of ``model`` kept (returns at once)."""
    with _orbits_lock:
        return model in _orbits


class LinkWrench(NamedTuple):
    """Force of the medium on one link [N] and its torque about the link's joint [N m]."""

    force_x: float
    force_y: float
    torque: float


def config_chain(config: FlapperConfig, links: int = 1,
                 stiffness_profile: Sequence[float] | None = None) -> ChainModel:
    """
    Return the dimensionless chain of an SI configuration.

    ``config.stiffness`` is read as ``A / L`` (the one spring of the paper's flapper), so
    ``config.K`` is the filament's ``K`` and joint ``i`` has ``kappa_i = N p_i stiffness``.
    """
    return chain_model(config.medium, config.b, config.K, links, stiffness_profile,
                       ratio=config.C_S / config.C_F, gamma0=config.gamma0,
                       drag_ratio=config.drag_ratio)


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


class ChainStepper:
    """
    Integrate the N-link flapper in SI units with fixed steps, for a timer-driven node.

    As :class:`flapper_ros.core.stepper.Stepper` for one link: steps split at the driven
    end's turning points and at period ends, the per-period mean wrench, counters (steps,
    Newton iterations, failures, and the snaps of soft chains, see
    :meth:`step`), the state bound (:meth:`check_state`).  State per joint (``hinge_0 ...
    hinge_{N-1}``): angle, rate and spring torque; per link: the medium's wrench.
    """

    def __init__(self, config: FlapperConfig, links: int = 1,
                 stiffness_profile: Sequence[float] | None = None) -> None:
        self.steps = 0
        self.solver_iterations = 0  # Newton iterations of the steps taken
        self.failures = 0
        self.snaps = 0  # snaps begun (see step)
        self._config = config
        self._model = config_chain(config, links, stiffness_profile)
        self.reset()

    # Read-only views of the state: property accessors, the same shape as any class's.
    @property
    def config(self) -> FlapperConfig:
        return self._config

    @property
    def model(self) -> ChainModel:
        return self._model

    @property
    def links(self) -> int:
        return self._model.links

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
        self.time = 0.0
        self.phase = 0.0
        self.periods = 0
        self.period_mean: Wrench | None = None
        self._sums = np.zeros(3)
        self._period_time = 0.0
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

    def reconfigure(self, config: FlapperConfig, links: int | None = None,
                    stiffness_profile: Sequence[float] | None = None) -> None:
        """Use ``config`` from the next step on; the link angles are kept if N is."""
        links = self.links if links is None else links
        model = config_chain(config, links, stiffness_profile)
        if links != self.links:
            self._x = np.full(links, float(np.mean(self._x)))
        # The stroke goes on (at a turning point stroke_sign could not tell which it is).
        sigma = self._sigma if self._model.strokes else stroke_sign(self.phase)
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
        fx, fy, tq = _totals(self._links())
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

    def _snapped(self, start: float, h: float, x: np.ndarray, w: np.ndarray, sigma: float
                 ) -> tuple[_Snap, int]:
        """
        Resolve a snap where the piece ``(start, h)`` failed, as :func:`snap` does.

        The snap must end short of the next turning point or period end: its sums belong to
        one stroke and one period.
        :return: ``(snap, iterations)``.
        """
        boundary = next(b for b in (0.5 * math.pi, 1.5 * math.pi, TWO_PI) if b > start)
        span, (x1, w1, integrals, _, used, _), _ = snap(self._model, start, x, w, h, sigma)
        if start + span >= boundary:
            raise SolverError(f'a snap of the chain from phase {start!r} does not end before '
                              f'phase {boundary!r}')
        config = self._config
        scale = np.array([config.force_scale] * 2 + [config.torque_scale]) / config.omega
        return _Snap(start, span, x, w, x1, w1, np.array(integrals) * scale), used

    def step(self, dt: float) -> None:
        """
        Advance ``dt`` seconds.

        A granular step that fails within a stroke (a soft chain snapping near the stroke's
        start: no balance of the new stroke holds its shape) is taken as :func:`snap`
        resolves it, on the continuous travel whatever ``dt``; while it lasts, the calls
        report the state interpolated linearly in phase between its ends, and the period
        sums take its integrals in proportion.  Steps go on from its end.  :meth:`reset`
        and :meth:`reconfigure` drop the rest of a snap.

        :raises SolverError: if the balance fails, or (:class:`UnphysicalState`) the step
            ends out of the model (:meth:`check_state`); the state is then left unchanged.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        config, model = self._config, self._model
        omega = config.omega
        scale = np.array([config.force_scale, config.force_scale, config.torque_scale]) / omega
        phase, x, w, sigma = self.phase, self._x, self._w, self._sigma
        sums, period_time = self._sums.copy(), self._period_time
        periods, period_mean = self.periods, self.period_mean
        snap_ = self._snap
        iterations, started = 0, 0
        remaining = omega * dt
        try:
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
                sums += current.integrals * (h / current.span)
                period_time += h / omega
            for start, h, phase, boundary in step_pieces(phase, remaining):
                try:
                    x, w, integrals, _, used, _ = _step(model, start, x, w, h, sigma, False,
                                                        None, 0)
                    sums += integrals * scale
                except SolverError:
                    if not model.strokes:
                        raise
                    snap_, used = self._snapped(start, h, x, w, sigma)
                    started += 1
                    if snap_.span < h:
                        # It ends within the piece: the rest of the piece from its end.
                        sums += snap_.integrals
                        rest = h - snap_.span
                        x, w, integrals, _, more, _ = _step(model, start + snap_.span, snap_.x1,
                                                            snap_.w1, rest, sigma, False, None,
                                                            0)
                        sums += integrals * scale
                        used += more
                        snap_ = None
                    else:
                        sums += snap_.integrals * (h / snap_.span)
                        x, w = snap_.at(h / snap_.span)
                iterations += used
                period_time += h / omega
                if boundary is None:
                    continue
                if boundary == TWO_PI:
                    periods += 1
                    period_mean = Wrench(*(float(v) / period_time for v in sums))
                    sums, period_time = np.zeros(3), 0.0
                if model.strokes and boundary != TWO_PI:
                    # The driven end turns: the rates jump; solve them for the new stroke.
                    sigma = -sigma
                    w = _start_rates(model, phase, x, sigma)
            self.check_state(x, w, sums)
        except SolverError:
            self.failures += 1
            raise
        self.phase, self._x, self._w, self._sigma = phase, x, w, sigma
        self._sums, self._period_time = sums, period_time
        self.periods, self.period_mean = periods, period_mean
        self._snap = snap_
        self.time += dt
        self.steps += 1
        self.solver_iterations += iterations
        self.snaps += started
