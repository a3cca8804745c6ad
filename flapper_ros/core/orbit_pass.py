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
Half a period of the one-link flapper in one compiled call, for the orbit solve of thrust.

:func:`compiled_pass` is :func:`flapper_ros.core.rod_integration.integrate` from
:func:`flapper_ros.core.thrust.half_period`'s start in one kernel: the loop over steps
around the kernels the Python path calls too (:mod:`~flapper_ros.core.rod_kernels`:
``predict``, ``rod_step``, ``step_wrench``), so its numbers are the Python path's to the
bit (test_fast_paths compares them).  It covers the steps that need no halving; at the
first that does (neither Newton iteration converges) it reports failure, and the caller
runs the pass in Python instead.  One call in place of a Python loop over steps makes a
point of :func:`~flapper_ros.core.thrust.mean_thrust` about six times faster, and
:func:`crossing_offset` replaces the Python bisection that locates ``phi = 0`` for the
next level's grid.

A change to ``integrate``'s loop (warm starts, prediction, sums) must be made here too.
"""

from __future__ import annotations

import math

from flapper_ros.core.jit import kernel
from flapper_ros.core.rod_kernels import (_residual, balance_rate, drive, GRANULAR, predict,
                                          rate_slope, rod_step, SOLVED, stage_forces,
                                          step_wrench, viscous_rate)
import numpy as np

__all__ = ['compiled_pass', 'crossing_offset', 'stroke_nodes']


@kernel
def _solve(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
           mu2: float, weight: float, max_torque: float, t: float, x: float, w: float
           ) -> tuple[bool, float]:
    """``Model.solve``: ``(solved, w)``; granular: :func:`~rod_kernels.balance_rate`."""
    if kind != GRANULAR:
        return True, viscous_rate(K, drive(wave, shape, b, t), x)
    status, w, _ = balance_rate(K, mu2, weight, max_torque, x, w)
    return status == SOLVED, w


@kernel
def _force_x(kind: int, wave: int, shape: float, b: float, drag_ratio: float, t: float,
             x: float, w: float, mu2: float, weight: float) -> float:
    """``Model.forces(t, x, w, 1.0)[0]``."""
    return stage_forces(kind, wave, shape, b, 0.0, mu2, weight, drag_ratio, t, x, w, 1.0)[0]


@kernel
def crossing_offset(path: np.ndarray, t0: float) -> float:
    """
    Return the offset from ``t0`` where the traced ``x`` turns negative, or NaN.

    ``path``: ``(t, x)`` rows of a pass from its start.  Bisection on the cubic through the
    four traced points around the sign change.
    """
    for k in range(1, path.shape[0]):
        if path[k - 1, 1] > 0.0 >= path[k, 1]:
            first, last = max(0, k - 2), min(path.shape[0], k + 2)
            lo, hi = float(path[k - 1, 0]), float(path[k, 0])
            for _ in range(100):  # bisection on the interpolating polynomial
                mid = 0.5 * (lo + hi)
                value = 0.0
                for i in range(first, last):
                    t = path[i, 0]
                    product = 1.0
                    for j in range(first, last):
                        u = path[j, 0]
                        if u != t:
                            product *= (mid - u) / (t - u)
                    value += path[i, 1] * product
                if value > 0.0:
                    lo = mid
                else:
                    hi = mid
            return 0.5 * (lo + hi) - t0
    return math.nan


@kernel
def compiled_pass(kind: int, wave: int, shape: float, b: float, K: float,  # noqa: N803
                  mu2: float, weight: float, drag_ratio: float, max_torque: float,
                  t0: float, x0: float, steps: np.ndarray, forces: bool,
                  warm: np.ndarray, trace: np.ndarray) -> tuple[bool, float, float, float,
                                                                float]:
    """
    Return ``(ok, x_end, int F_x dt, w_start, w_end)`` of half a period from ``(t0, x0)``.

    ``warm``: ``(len(steps), 3)``, per step a flag and the stage rates of the last pass
    (``rod_integration.Warm``), read and updated; ``trace``: ``(len(steps), 2)``, gets ``(t, x)``
    after each step.  Not ``ok``: a step needs the Python path's fallbacks (or the balance
    has no solution); ``warm`` is then partly updated and the caller restores it.
    """
    solved, w = _solve(kind, wave, shape, b, K, mu2, weight, max_torque, t0, x0, 0.0)
    if not solved:
        return False, x0, 0.0, 0.0, 0.0
    w_start = w
    t, x = t0, x0
    fx = 0.0
    have_history = False
    hp = xa = xb = xc = g = 0.0
    for k in range(steps.shape[0]):
        h = steps[k]
        if warm[k, 0] != 0.0:
            guess1, guess2 = warm[k, 1], warm[k, 2]
        elif not have_history:
            guess1, guess2 = w, w
        else:
            guess1, guess2 = predict(kind, wave, shape, b, K, t, x, w, h, hp, xa, xb, xc, g)
        status, w1, w2, x1, x2, g2, _, _ = rod_step(kind, wave, shape, b, K, mu2, weight,
                                                    max_torque, t, x, h, guess1, guess2)
        if status != SOLVED:
            return False, x, fx, w_start, w
        a = 0.0
        if forces:
            status, a, _, _, _ = step_wrench(kind, wave, shape, b, K, mu2, weight, drag_ratio,
                                             max_torque, t, h, x, x1, w1, x2, w2, 1.0)
            if status != SOLVED:
                return False, x, fx, w_start, w
        hp, xa, xb, xc, g = h, x, x1, x2, g2
        have_history = True
        x, w = x2, w2
        warm[k, 0], warm[k, 1], warm[k, 2] = 1.0, w1, w
        t += h
        fx = fx + a
        trace[k, 0], trace[k, 1] = t, x
    return True, x, fx, w_start, w


@kernel
def stroke_nodes(K: float, mu2: float, weight: float, max_torque: float,  # noqa: N803
                 phis: np.ndarray, guesses: np.ndarray, guessed: bool, w: float
                 ) -> tuple[bool, np.ndarray, float, float]:
    """
    Return the stroke table's nodes: ``(ok, nodes, phi, w)``, nodes ``W``, ``dW/dphi``, ``F_x``.

    From ``guesses`` if ``guessed``, else from ``w`` extrapolated along the path.  Not
    ``ok``: the balance has no solution at ``phi`` from the guess ``w`` (the caller asks
    ``GranularModel.solve`` there, once, for the reason).
    """
    out = np.empty((3, phis.shape[0]))
    w_phi = 0.0
    for i in range(phis.shape[0]):
        phi = phis[i]
        if guessed:
            w = guesses[i]
        elif i > 0:
            w += w_phi * (phi - phis[i - 1])
        guess = w
        solved, w = _solve(GRANULAR, 0, 0.0, 1.0, K, mu2, weight, max_torque, 0.0, phi, w)
        if not solved:
            return False, out, phi, guess
        _, r_x, r_w = _residual(GRANULAR, 0, 0.0, 1.0, K, mu2, weight, 0.0, phi, w, True)
        w_phi = rate_slope(r_x, r_w)
        out[0, i], out[1, i] = w, w_phi
        out[2, i] = _force_x(GRANULAR, 0, 0.0, 1.0, 1.0, 0.0, phi, w, mu2, weight)
    return True, out, 0.0, 0.0
