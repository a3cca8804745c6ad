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
A run's periods cut into segments of constant parameters, and each segment's transient.

The transient criterion is the one :mod:`flapper_ros.analysis.periods` describes; a steady
level that changed with no parameter change behind it splits a segment, with a warning.
"""

from __future__ import annotations

import math
import statistics
from typing import Any

from flapper_ros.analysis.model_check import check_settling, model_check
from flapper_ros.analysis.period_detector import PeriodDetector
from flapper_ros.analysis.results import NOISE_SIGMAS, Period, Segment, SignalSamples


def segments_of(run: PeriodDetector, settle_tol: float, min_periods: int) -> list[Segment]:
    """Cut the run's periods at the parameter changes and find each segment's transient."""
    assert run.first is not None and run.last is not None  # analyze() raised otherwise
    bounds: list[tuple[float, dict[str, Any], dict[str, Any]]] = [
        (run.first, run.initial, {})] + [
        (t, parameters, changed) for t, (parameters, changed) in run.changes]
    segments = []
    for index, (t_start, parameters, changed) in enumerate(bounds):
        t_end = bounds[index + 1][0] if index + 1 < len(bounds) else run.last
        segments.append(Segment(index, t_start, t_end, parameters, changed,
                                min_periods=min_periods))
    starts = [s.t_start for s in segments[1:]]
    for period in run.periods:
        segments[sum(1 for t in starts if period.end >= t)].periods.append(period)
    result = []
    for segment, (theta, thrust) in zip(segments, run.details):
        span = (segment.t_start, segment.t_end)
        segment.theta = SignalSamples.of(theta, *span) if theta else None
        segment.thrust = SignalSamples.of(thrust, *span) if thrust else None
        model_check(segment)
        result.extend(_split_unexplained(segment, settle_tol))
    for index, segment in enumerate(result):
        segment.index = index
        check_settling(segment, settle_tol)
    return result


def _split_unexplained(segment: Segment, settle_tol: float) -> list[Segment]:
    """
    Find the transient; split where the steady mean jumped with no parameter change.

    Such a jump shows as a "transient" that held a steady level of its own: the last
    ``min_periods`` periods before the transient's end agree among themselves (within the
    criterion's tolerance) on a level that differs from the segment's by more than it.  The
    segment is split after them, and each part is checked again.
    """
    _steady(segment, settle_tol)
    n = segment.min_periods
    straddling = sum(1 for p in segment.periods if p.start < segment.t_start)
    means = [p.mean_thrust for p in segment.periods]
    steady = means[segment.transient:]
    if len(steady) < n or segment.transient - straddling < n:
        return [segment]
    tolerance = _tolerance(steady, settle_tol, _floor(segment.periods))
    reference = statistics.median(steady[len(steady) // 2:])
    for end in range(segment.transient, straddling + n - 1, -1):
        window = means[end - n:end]
        level = statistics.median(window)
        if (all(abs(m - level) <= tolerance for m in window)
                and abs(level - reference) > tolerance):
            break
    else:
        return [segment]
    cut = segment.periods[end].start
    first = Segment(segment.index, segment.t_start, cut, segment.parameters, segment.changed,
                    periods=segment.periods[:end], min_periods=n, config=segment.config,
                    model_mean_thrust=segment.model_mean_thrust,
                    model_error=segment.model_error, theta=segment.theta,
                    thrust=segment.thrust, unexplained=segment.unexplained,
                    run=segment.run, run_id=segment.run_id)
    second = Segment(segment.index, cut, segment.t_end, segment.parameters, {},
                     periods=segment.periods[end:], min_periods=n, config=segment.config,
                     model_mean_thrust=segment.model_mean_thrust,
                     model_error=segment.model_error, theta=segment.theta,
                     thrust=segment.thrust, unexplained=True, run=segment.run,
                     run_id=segment.run_id)
    # Its periods keep their place in the criterion: those before the segment's transient
    # ended (the move to the new level) are still transient.
    second.transient = segment.transient - end
    second.warnings.append(
        f'the steady period mean changed from {level:.6g} N to {reference:.6g} N at '
        f't = {cut:.6g} s with no parameter change behind it (beyond the noise band '
        f'{tolerance:.2g} N); split there')
    return _split_unexplained(first, settle_tol) + [second]


def _floor(periods: list[Period]) -> float:
    return 0.1 * max((max(abs(p.thrust_min), abs(p.thrust_max)) for p in periods
                      if math.isfinite(p.thrust_min)), default=0.0)


def _steady(segment: Segment, settle_tol: float) -> None:
    """Apply the transient criterion: set ``segment.transient``."""
    periods = [p for p in segment.periods if math.isfinite(p.mean_thrust)]
    straddling = [p for p in periods if p.start < segment.t_start]
    periods = [p for p in periods if p.start >= segment.t_start]
    segment.periods = straddling + periods
    segment.transient = len(straddling) + settling_periods(
        [p.mean_thrust for p in periods], settle_tol, _floor(periods))


def _tolerance(means: list[float], settle_tol: float, floor: float = 0.0) -> float:
    """Return the criterion's tolerance for these period means (see :mod:`.periods`)."""
    tail = means[len(means) // 2:]
    reference = statistics.median(tail)
    # 1.4826 MAD estimates a standard deviation, unmoved by the transient's end in the tail.
    sigma = 1.4826 * statistics.median(abs(m - reference) for m in tail)
    return max(settle_tol * max(abs(reference), floor), NOISE_SIGMAS * sigma)


def settling_periods(means: list[float], settle_tol: float, floor: float = 0.0) -> int:
    """
    Return how many leading periods are transient (the criterion of :mod:`.periods`).

    :param means: the period means, in order.
    :param settle_tol: relative tolerance.
    :param floor: the smallest force the tolerance is relative to (same unit as ``means``).
    """
    if not means:
        return 0
    reference = statistics.median(means[len(means) // 2:])
    tolerance = _tolerance(means, settle_tol, floor)
    start = len(means)
    while start > 0 and abs(means[start - 1] - reference) <= tolerance:
        start -= 1
    return start
