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
Time-averaged propulsive force ``F`` at periodic steady state (paper eq. 2.2).

The periodic motion is symmetric: half a period later the flapper is the mirror image of
itself (``theta(t + pi) = -theta(t)``, the force along ``x`` unchanged).  So the periodic orbit
is the fixed point of a half-period map ``x0 -> -x(t0 + pi)``, found by root finding on
``x0 + x(t0 + pi)``, which is strictly increasing in ``x0``: the orbit is unique and its
residual is a convergence test in itself.  Resolution is then refined until two successive
step counts agree to ``rtol`` (the method is of order 3, so halving the step divides the
error by about 8).  :func:`march` reaches the same orbit the long way, period after period, as
an independent check.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from flapper_ros.dynamics import GranularModel, integrate, Model, SolverError, ViscousModel
from flapper_ros.granular import GranularMedium
from flapper_ros.parameters import FlapperConfig
from scipy.optimize import brentq

MEDIA = ('granular', 'viscous')


@dataclass(frozen=True)
class SteadyState:
    """Periodic steady state of a flapper, dimensionless."""

    medium: str
    b: float
    K: float  # noqa: N815 (the paper's name)
    mean_thrust: float
    theta_amplitude: float
    error: float  # estimate of |mean_thrust - exact|
    steps_per_period: int


def make_model(medium: str, b: float, K: float, *, ratio: float = 1.82,  # noqa: N803
               gamma0: float = math.radians(13.8), drag_ratio: float = 2.0) -> Model:
    """Build the dimensionless model, validating every argument."""
    for name, value in (('b', b), ('K', K), ('drag_ratio', drag_ratio)):
        if not math.isfinite(value):
            raise ValueError(f'{name} must be finite, got {value!r}')
    if not K > 0.0:
        raise ValueError(f'K must be finite and > 0, got {K!r}')
    if medium == 'granular':
        return GranularModel(GranularMedium(ratio, gamma0), b, K)
    if medium == 'viscous':
        if not drag_ratio > 0.0:
            raise ValueError(f'drag_ratio must be finite and > 0, got {drag_ratio!r}')
        return ViscousModel(b, K, drag_ratio)
    raise ValueError(f"medium must be 'granular' or 'viscous', got {medium!r}")


def config_model(config: FlapperConfig) -> Model:
    """Return the dimensionless model of an SI configuration."""
    return make_model(config.medium, config.b, config.K, ratio=config.C_S / config.C_F,
                      gamma0=config.gamma0, drag_ratio=config.drag_ratio)


def _start(model: Model) -> float:
    # The half period integrated: one stroke of the driven end for granular media, from the
    # turning point at -pi/2 (phi = theta there); any half period for viscous fluids.
    return -math.pi / 2 if model.strokes else 0.0


def half_period(model: Model, x0: float, n: int) -> tuple[float, float]:
    """
    Integrate half a period in ``n`` steps from ``x0``; return ``(x_end, F)``.

    ``F = -(1/pi) int F_x dt`` over that half period, which at the periodic orbit is the
    mean propulsive force.
    """
    t0 = _start(model)
    w, _ = model.solve(t0, x0)
    x, _, _, (fx, _, _) = integrate(model, t0, x0, w, math.pi / n, n, 1.0)
    return x, -fx / math.pi


def _orbit_bracket(model: Model) -> tuple[float, float]:
    if not model.strokes:
        return -math.pi / 2, math.pi / 2
    # Granular: the orbit lies between 0 and the stationary angle of the steady limit.
    from flapper_ros.asymptotics import steady_angle

    # At large K_g the orbit is the stationary angle to rounding; widen a little past it,
    # short of the angle the medium can no longer hold, so the bracket's sign change survives.
    medium = model.medium
    theta = steady_angle(model.K, ratio=medium.ratio, gamma0=medium.gamma0)
    return 0.0, min(1.01 * theta, 0.5 * (theta + medium.max_torque / model.K))


def mean_thrust(medium: str, b: float, K: float, *, ratio: float = 1.82,  # noqa: N803
                gamma0: float = math.radians(13.8), drag_ratio: float = 2.0,
                rtol: float = 1e-6, max_steps: int = 1 << 14) -> SteadyState:
    """
    Return the periodic steady state and its mean propulsive force ``F``.

    :param rtol: accuracy wanted on ``F``, relative to ``max(|F|, 1e-3 J_max)`` for granular
        media (so that ``F`` near 0 at large ``K_g`` needs no absurd resolution) and to ``|F|``
        for viscous fluids.
    :raises ValueError: for a non-finite or out-of-domain argument.
    :raises SolverError: if the requested accuracy is not reached within ``max_steps``.
    """
    if not (math.isfinite(rtol) and rtol > 0.0):
        raise ValueError(f'rtol must be finite and > 0, got {rtol!r}')
    model = make_model(medium, b, K, ratio=ratio, gamma0=gamma0, drag_ratio=drag_ratio)
    if b == 0.0:
        return SteadyState(medium, b, K, 0.0, 0.0, 0.0, 0)
    lo, hi = _orbit_bracket(model)
    previous = None
    n = 16
    while n <= max_steps:
        x0 = brentq(lambda x: x + half_period(model, x, n)[0], lo, hi, xtol=1e-14, rtol=1e-15)
        _, thrust = half_period(model, x0, n)
        if previous is not None:
            error = abs(thrust - previous) / 7.0  # Richardson: error(h) ~ 8 error(h/2)
            if error <= rtol * max(abs(thrust), 1e-3 * model.medium.max_torque
                                   if model.strokes else abs(thrust)) or error == 0.0:
                return SteadyState(medium, b, K, thrust, _amplitude(model, x0, n), error,
                                   2 * n)
        previous = thrust
        n *= 2
    raise SolverError(f'mean thrust did not reach rtol={rtol:g} within {max_steps} steps')


def _amplitude(model: Model, x0: float, n: int) -> float:
    if model.strokes:
        return abs(x0)  # phi falls monotonically from phi_s to -phi_s over the stroke
    t0 = _start(model)
    w, _ = model.solve(t0, x0)
    peak, x = abs(x0), x0
    for k in range(n):
        x, w, _, _ = integrate(model, t0 + k * math.pi / n, x, w, math.pi / n, 1, 1.0)
        peak = max(peak, abs(x))
    return peak


def steady_mean_thrust(config: FlapperConfig, rtol: float = 1e-8) -> float:
    """Return the paper's ``F`` for an SI configuration, in newtons (positive: propulsive)."""
    state = mean_thrust(config.medium, config.b, config.K, ratio=config.C_S / config.C_F,
                        gamma0=config.gamma0, drag_ratio=config.drag_ratio, rtol=rtol)
    return state.mean_thrust * config.force_scale
