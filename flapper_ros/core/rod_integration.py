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
Passes of Radau steps of the one-link flapper within one stroke, with the wrench's integrals.

:func:`integrate` takes steps of given sizes from a state, each predicted from the one
before (:func:`~flapper_ros.core.rod_kernels.predict`), solved by
:func:`~flapper_ros.core.dynamics.radau_step` and halved on failure; the wrench is
integrated by the method's quadrature, or across ``phi = 0`` by :func:`_crossing_forces`.
"""

from __future__ import annotations

from typing import Iterable, NamedTuple

from flapper_ros.core.dynamics import Model, radau_step
from flapper_ros.core.errors import SolverError
from flapper_ros.core.quadrature import gauss_legendre
from flapper_ros.core.rod_kernels import C1, predict, step_integrals

__all__ = ['integrate', 'Pass']


# Halvings of a step whose Newton iteration fails before giving up.
MAX_HALVINGS = 10
# Gauss-Legendre rule on [0, 1] for the force integral across phi = 0 (see _crossing_forces).
_CROSS = gauss_legendre(10)

# The wrench integrated over time: (int F_x dt, int F_y dt, int torque dt).
Integrals = tuple[float, float, float]


# The (t, x) after each step of a pass, and the stage rates of a pass by step number.
RodTrace = list[tuple[float, float]]
Warm = dict[int, tuple[float, float]]

# What a step leaves for predicting the next: its size, start, stage-1 and end angles,
# dw/dx at its end, and its stage-1 rate.
History = tuple[float, float, float, float, float, float]


def _predict(model: Model, t0: float, x0: float, w: float, h: float,
             history: History | None) -> tuple[float, float]:
    """Predict the stage rates of a step of ``h`` from ``(t0, x0, w)``: :func:`predict`."""
    if history is None:
        return w, w
    hp, xa, xb, xc, g, _ = history
    return predict(*model.kernel_args[:5], t0, x0, w, h, hp, xa, xb, xc, g)


class Pass(NamedTuple):
    """Where a pass of steps ended, what it cost, and what it integrated on the way."""

    x: float
    w: float
    iterations: int  # Newton iterations
    integrals: Integrals  # zeros when forces were not asked for
    history: History | None  # for predicting the next step


def _step(model: Model, t0: float, x0: float, w: float, history: History | None, h: float,
          sigma: float, forces: bool, depth: int = 0, warm: tuple[float, float] | None = None
          ) -> Pass:
    """
    One Radau step, halved on failure; with ``forces``, the integrals of the wrench.

    ``warm``: stage rates to start Newton's method from instead of the prediction.
    """
    try:
        guess1, guess2 = warm or _predict(model, t0, x0, w, h, history)
        w1, w2, x1, x2, g2, used = radau_step(model, t0, x0, h, guess1, guess2)
    except SolverError:
        if depth >= MAX_HALVINGS:
            raise
        first = _step(model, t0, x0, w, None, h / 2, sigma, forces, depth + 1)
        second = _step(model, t0 + h / 2, first.x, first.w, first.history, h / 2, sigma,
                       forces, depth + 1)
        fa, fb = first.integrals, second.integrals
        return second._replace(iterations=first.iterations + second.iterations,
                               integrals=(fa[0] + fb[0], fa[1] + fb[1], fa[2] + fb[2]))
    history = (h, x0, x1, x2, g2, w1)
    if not forces:
        return Pass(x2, w2, used, (0.0, 0.0, 0.0), history)
    if model.strokes and x0 * x2 < 0.0:
        return Pass(x2, w2, used, _crossing_forces(model, t0, h, (x0, x1, x2), w1, sigma),
                    history)
    return Pass(x2, w2, used, step_integrals(*model.force_args, t0, h, x1, w1, x2, w2, sigma),
                history)


def _crossing_forces(model: Model, t0: float, h: float, xs: tuple[float, float, float],
                     w: float, sigma: float) -> Integrals:
    """
    Integrate the wrench over a step in which ``phi`` passes through 0.

    There the tangential granular force behaves like ``phi log|phi|`` (the point of zero
    velocity sweeps a rod parallel to the motion), which would cut the method's quadrature
    to order 2.  Instead: locate the crossing on the step's collocation polynomial (order 3
    accurate), and on each side substitute ``tau = tau* (1 - eta^2)``, which leaves a smooth
    enough integrand for a 10-point Gauss rule.
    """
    x0, x1, x2 = xs

    def u(tau: float) -> float:  # quadratic through (0, x0), (h/3, x1), (h, x2)
        s = tau / h
        return (x0 * (s - C1) * (s - 1.0) / C1 + x1 * s * (s - 1.0) / (C1 * (C1 - 1.0))
                + x2 * s * (s - C1) / (1.0 - C1))

    lo, hi = 0.0, h
    for _ in range(100):  # bisection: u changes sign once on the step
        mid = 0.5 * (lo + hi)
        if (u(mid) > 0.0) == (x0 > 0.0):
            lo = mid
        else:
            hi = mid
    root = 0.5 * (lo + hi)
    total = [0.0, 0.0, 0.0]
    for start, length in ((root, -root), (root, h - root)):
        for eta, weight in _CROSS:
            tau = start + length * eta * eta
            t = t0 + tau
            # Where the rod swings across within one step the quadratic can overshoot.
            x = model.admissible(u(tau))
            w, _ = model.solve(t, x, w)
            scale = weight * 2.0 * abs(length) * eta
            for k, f in enumerate(model.forces(t, x, w, sigma)):
                total[k] += scale * f
    return total[0], total[1], total[2]


def integrate(model: Model, t: float, x: float, w: float, steps: Iterable[float], sigma: float,
              forces: bool = True, trace: RodTrace | None = None, history: History | None = None,
              warm: Warm | None = None) -> Pass:
    """
    Take Radau steps of the given sizes from ``(t, x, w)`` within one stroke.

    :param trace: if given, ``(t, x)`` after each step is appended to it.
    :param history: what the step before left (see ``History``), to predict the first one.
    :param warm: stage rates by step number, from a pass over the same steps from a nearby
        start; used as Newton's starting point and updated (repeated passes converge in
        one or two iterations instead of three or four).
    :return: the end state, the Newton iterations, the wrench's integrals by the method's
        own quadrature (weights 3/4, 1/4 at its stages, order 3) and the history for the
        next call.
    """
    fx = fy = tq = 0.0
    iterations = 0
    for k, h in enumerate(steps):
        x, w, used, (a, b, c), history = _step(model, t, x, w, history, h, sigma, forces,
                                               warm=None if warm is None else warm.get(k))
        if warm is not None and history is not None:
            warm[k] = (history[5], w)
        t += h
        fx, fy, tq = fx + a, fy + b, tq + c
        iterations += used
        if trace is not None:
            trace.append((t, x))
    return Pass(x, w, iterations, (fx, fy, tq), history)
