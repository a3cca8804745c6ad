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
A stiffness search in a bag, and the model's ``F(K)`` around it: the numbers of its figure.

:func:`convergence` returns what ``convergence.png`` of ``flapper analyze --plot`` draws, or
None when the bag is not such a run.  It is one when it has at least two segments, all of
one run of the simulator (a restart begins another search, on another clock), every one
with parameters that make a flapper, equal in every physical parameter but ``stiffness``,
which takes at least two values.  A run of the ``optimizer`` node is one: each probe is a
change of the simulator's ``~/parameters``, so each is a segment (also a probe of the value in
force, which the simulator announces again and the analysis cuts at as it does at a reset); a
stiffness sweep made by hand is one too.  The optimizer's ``~/probe`` topic is not needed: it
carries no simulated time, and a bag of the simulator's topics alone lacks it.

The model's curve is :func:`flapper_ros.core.thrust.steady_mean_thrust` at the bag's
parameters (medium, ``b``, waveform, ...) with the stiffness replaced, on
:data:`CURVE_POINTS` log-spaced values spanning the stiffness values of the segments widened
by :data:`MARGIN` (to ``rtol`` :data:`CURVE_RTOL`: a plot needs no more); its maximum, where
the curve has one inside that span, is refined with scipy's bounded Brent search in
``log K`` between the grid points around the largest value.  No rclpy, no matplotlib.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from flapper_ros.analysis.results import Analysis, Segment
from flapper_ros.core.errors import FlapperError
from flapper_ros.core.parameters import FlapperConfig, K_MAX
from flapper_ros.core.thrust import steady_mean_thrust
import numpy as np
from scipy.optimize import minimize_scalar

TUNED = 'stiffness'
CURVE_POINTS = 80  # smooth at the peak, at about a millisecond a point
MARGIN = 1.5
CURVE_RTOL = 1e-5
# The optimum: rtol of the thrust, and the tolerance of Brent's search on log K.
OPTIMUM_RTOL, OPTIMUM_XATOL = 1e-8, 1e-5


@dataclass(frozen=True)
class Convergence:
    """
    The segments of a stiffness search and the model's ``F`` against the stiffness.

    Per segment, in order: ``t_start`` and ``t_end`` [s] (simulated time, as the analysis
    reports it), ``stiffness`` [N*m/rad] and ``mean_thrust`` [N] (the steady mean measured,
    NaN where the segment has no steady period).  The curve: ``curve_stiffness`` [N*m/rad],
    ``curve_thrust`` [N] (NaN where the model has no steady state).
    """

    t_start: np.ndarray
    t_end: np.ndarray
    stiffness: np.ndarray
    mean_thrust: np.ndarray
    curve_stiffness: np.ndarray
    curve_thrust: np.ndarray
    # The model's maximum (stiffness [N*m/rad], F [N]); None if it is not inside the curve.
    optimum: tuple[float, float] | None
    # The flapper of the first segment (the others differ in stiffness alone), and K's name.
    config: FlapperConfig
    k_name: str

    @property
    def torque_scale(self) -> float:
        """Return the stiffness per unit of the dimensionless ``K`` [N*m/rad]."""
        return self.config.torque_scale

    @property
    def best(self) -> int | None:
        """Return the index of the segment of most measured thrust (None if none has one)."""
        finite = np.isfinite(self.mean_thrust)
        return int(np.nanargmax(self.mean_thrust)) if finite.any() else None


def convergence(analysis: Analysis) -> Convergence | None:
    """Return the figure's numbers if ``analysis`` is a stiffness search, else None."""
    segments = analysis.segments
    if analysis.several_runs:
        return None
    config = _common_config(segments)
    if config is None:
        return None
    stiffness = np.array([s.parameters[TUNED] for s in segments], dtype=float)
    low = stiffness.min() / MARGIN
    high = min(stiffness.max() * MARGIN, K_MAX * config.torque_scale)
    curve = np.geomspace(low, high, CURVE_POINTS)
    thrust = np.array([_thrust(config, k, CURVE_RTOL) for k in curve])
    mean = np.array([math.nan if s.mean_thrust is None else s.mean_thrust for s in segments])
    origin = analysis.time_origin
    return Convergence(
        t_start=np.array([s.t_start for s in segments]) + origin,
        t_end=np.array([s.t_end for s in segments]) + origin,
        stiffness=stiffness, mean_thrust=mean, curve_stiffness=curve, curve_thrust=thrust,
        optimum=_optimum(config, curve, thrust), config=config, k_name=segments[0].k_name)


def _common_config(segments: list[Segment]) -> FlapperConfig | None:
    """Return the first segment's flapper if the segments differ in stiffness alone."""
    configs = [s.config for s in segments]
    if len(configs) < 2 or any(c is None for c in configs):
        return None
    first = configs[0]
    assert first is not None
    if any(c.replace(stiffness=first.stiffness) != first for c in configs if c is not None):
        return None
    if len({c.stiffness for c in configs if c is not None}) < 2:
        return None
    return first


def _thrust(config: FlapperConfig, stiffness: float, rtol: float) -> float:
    try:
        return steady_mean_thrust(config.replace(stiffness=stiffness), rtol=rtol)
    except (FlapperError, ValueError):  # ValueError: scipy's root finders
        return math.nan


def _optimum(config: FlapperConfig, curve: np.ndarray,
             thrust: np.ndarray) -> tuple[float, float] | None:
    if not np.isfinite(thrust).any():
        return None
    i = int(np.nanargmax(thrust))
    if not 0 < i < len(curve) - 1:
        return None  # the maximum is at an end: beyond the span, or none
    found = minimize_scalar(
        lambda u: -_thrust(config, math.exp(u), OPTIMUM_RTOL),
        bounds=(math.log(curve[i - 1]), math.log(curve[i + 1])), method='bounded',
        options={'xatol': OPTIMUM_XATOL})
    return math.exp(found.x), -float(found.fun)
