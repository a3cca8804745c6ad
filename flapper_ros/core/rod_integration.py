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
integrated by :func:`~flapper_ros.core.rod_kernels.step_wrench`: the method's quadrature, or
across ``phi = 0`` :func:`~flapper_ros.core.rod_kernels.crossing_forces`.
"""

from __future__ import annotations

from typing import Iterable, NamedTuple

from flapper_ros.core.dynamics import GranularModel, Model, radau_step, step_error
from flapper_ros.core.errors import SolverError
from flapper_ros.core.rod_kernels import crossing_forces, predict, SOLVED, step_wrench

__all__ = ['integrate', 'Pass']


# Halvings of a step whose Newton iteration fails before giving up.
MAX_HALVINGS = 10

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
    status, f_x, f_y, torque, phi = step_wrench(*model.force_args, model.max_torque, t0, h, x0,
                                                x1, w1, x2, w2, sigma)
    if status != SOLVED:
        raise step_error(model, status, phi, t0, h, x0)
    return Pass(x2, w2, used, (f_x, f_y, torque), history)


def _crossing_forces(model: GranularModel, t0: float, h: float,
                     xs: tuple[float, float, float], w: float, sigma: float) -> Integrals:
    """Integrate the wrench over a step in which ``phi`` crosses 0: :func:`crossing_forces`."""
    medium = model.medium
    status, f_x, f_y, torque, phi = crossing_forces(model.K, medium.mu2, medium.weight,
                                                    medium.max_torque, h, *xs, w, sigma)
    if status != SOLVED:
        raise model.balance_error(status, phi)
    return f_x, f_y, torque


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
