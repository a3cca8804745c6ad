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
What :func:`~flapper_ros.analysis.periods.analyze` returns: periods, segments, the analysis.

:class:`Analysis` holds the segments and says where its numbers came from; it renders
itself as a table, JSON and CSV.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
import io
import json
import math
import statistics
from typing import Any, Iterable

from flapper_ros.analysis.runs import RunInfo
from flapper_ros.analysis.topics import Topics
from flapper_ros.core.medium import Medium
from flapper_ros.core.parameters import FlapperConfig, PARAMETERS
import numpy as np


# Noise band of the transient criterion, in standard deviations of the steady periods.
NOISE_SIGMAS = 5.0
MIN_PERIODS = 3
CRITERION = ('periods that begin before their segment are dropped; the transient then ends '
             'at the first period from which every later period mean lies within {tol:g} '
             '(relative) or {sigmas:g} standard deviations of the median of the last half of '
             'the segment; a segment needs {min_periods} steady periods to count as settled')


@dataclass(slots=True)
class Period:
    """
    One actuation period: ``[start, end]`` in s, its mean thrust [N] and extremes.

    ``mean_thrust`` is the one the analysis uses: ``reported`` (the simulator's own period
    mean) or ``sampled`` (from the instantaneous thrust), NaN where a source is missing.
    """

    start: float
    end: float
    mean_thrust: float
    sampled: float
    reported: float
    theta_min: float
    theta_max: float
    thrust_min: float
    thrust_max: float


@dataclass
class SignalSamples:
    """Raw samples ``(t [s], value)`` of one signal, for the figures."""

    t: np.ndarray
    value: np.ndarray

    @classmethod
    def of(cls, samples: Iterable[tuple[float, float]], start: float, end: float) -> SignalSamples:
        kept = [(t, v) for t, v in samples if start <= t <= end]
        array = np.array(kept, dtype=float).reshape(-1, 2)
        return cls(array[:, 0], array[:, 1])


@dataclass
class Segment:
    """
    A stretch of the run with constant physical parameters.

    :ivar periods: every period that ends in the segment; the first ``transient`` of them
        are not steady.
    :ivar model_mean_thrust: the core's ``F`` [N] for ``parameters``, or None (see
        ``model_error``).
    """

    index: int
    t_start: float
    t_end: float
    parameters: dict[str, Any]
    changed: dict[str, Any]
    periods: list[Period] = field(default_factory=list)
    transient: int = 0
    min_periods: int = MIN_PERIODS
    config: FlapperConfig | None = None
    model_mean_thrust: float | None = None
    model_error: str | None = None
    theta: SignalSamples | None = None
    thrust: SignalSamples | None = None
    # What the analysis found suspect in this segment (see :mod:`flapper_ros.analysis.periods`).
    warnings: list[str] = field(default_factory=list)

    # True if the segment starts where the period means jumped with no parameter change.
    unexplained: bool = False
    # The run of the simulator it belongs to (RunInfo.index), and that run's id if known.
    run: int = 0
    run_id: str | None = None

    @property
    def steady(self) -> list[Period]:
        return self.periods[self.transient:]

    @property
    def settled(self) -> bool:
        return len(self.steady) >= self.min_periods

    @property
    def mean_thrust(self) -> float | None:
        """Mean over the steady periods of the period-mean thrust [N]."""
        steady = self.steady
        return statistics.fmean(p.mean_thrust for p in steady) if steady else None

    @property
    def mean_thrust_std(self) -> float | None:
        """Sample standard deviation of the steady periods' means [N]."""
        steady = self.steady
        return statistics.stdev(p.mean_thrust for p in steady) if len(steady) > 1 else None

    @property
    def difference(self) -> float | None:
        if self.mean_thrust is None or self.model_mean_thrust is None:
            return None
        return self.mean_thrust - self.model_mean_thrust

    @property
    def relative_difference(self) -> float | None:
        if self.difference is None or not self.model_mean_thrust:  # None or 0
            return None
        return self.difference / abs(self.model_mean_thrust)

    @property
    def k_name(self) -> str:
        viscous = self.parameters.get('medium') == Medium.VISCOUS
        return (Medium.VISCOUS if viscous else Medium.GRANULAR).k_name

    def dimensionless(self, force: float | None) -> float | None:
        """Return ``force`` [N] in the paper's unit of force, if the parameters are known."""
        if force is None or self.config is None:
            return None
        return force / self.config.force_scale

    def to_dict(self, time_origin: float = 0.0) -> dict[str, Any]:
        """Return the segment as JSON-ready values; times [s] plus ``time_origin``."""
        config = self.config
        return {
            'index': self.index,
            'run': self.run,
            'run_id': self.run_id,
            't_start': self.t_start + time_origin,
            't_end': self.t_end + time_origin,
            'periods': len(self.steady),
            'transient_periods': self.transient,
            'settled': self.settled,
            'mean_thrust': _finite(self.mean_thrust),
            'mean_thrust_std': _finite(self.mean_thrust_std),
            'model_mean_thrust': _finite(self.model_mean_thrust),
            'difference': _finite(self.difference),
            'relative_difference': _finite(self.relative_difference),
            'model_error': self.model_error,
            'b': config.b if config else None,
            'K': config.K if config else None,
            'links': self.parameters.get('links', 1),
            'K_name': self.k_name,
            'force_scale': config.force_scale if config else None,
            'changed': dict(self.changed),
            'warnings': list(self.warnings),
            'parameters': dict(self.parameters),
        }


@dataclass
class Analysis:
    """Everything :func:`analyze` found in a bag."""

    bag: str
    topics: Topics
    segments: list[Segment]
    period_source: str
    thrust_source: str
    parameters_source: str
    settle_tol: float
    min_periods: int
    time_origin: float
    messages: dict[str, int]
    # Chunks skipped for a bad CRC (each described), and the messages read lost with them.
    skipped: list[str] = field(default_factory=list)
    skipped_messages: int = 0
    # The runs of the simulator in the bag (one unless it was restarted while recording),
    # and what the analysis says of them (a run that gave no segment, or no parameters).
    runs: list[RunInfo] = field(default_factory=lambda: [RunInfo(0)])
    run_warnings: list[str] = field(default_factory=list)

    @property
    def warnings(self) -> list[str]:
        """Return what the analysis found suspect: skipped data, unexplained changes."""
        found = [f'skipped a corrupt chunk: {s}' for s in self.skipped]
        if self.skipped:
            found.append(f'{self.skipped_messages} messages of the topics read were in the '
                         'skipped chunks')
        found.extend(self.run_warnings)
        for segment in self.segments:
            found.extend(f'segment {segment.index}: {w}' for w in segment.warnings)
        return found

    @property
    def several_runs(self) -> bool:
        """Tell whether the bag holds more than one run of the simulator (a restart)."""
        return len(self.runs) > 1

    @property
    def criterion(self) -> str:
        return CRITERION.format(tol=self.settle_tol, sigmas=NOISE_SIGMAS,
                                min_periods=self.min_periods)

    @property
    def periods(self) -> list[Period]:
        return [p for segment in self.segments for p in segment.periods]

    def to_dict(self) -> dict[str, Any]:
        return {
            'bag': self.bag,
            'units': {'time': 's', 'thrust': 'N'},
            'sign': 'propulsive: mean_thrust = -<force.x>',
            'period_source': self.period_source,
            'thrust_source': self.thrust_source,
            'parameters_source': self.parameters_source,
            'transient_criterion': self.criterion,
            'messages': dict(self.messages),
            'skipped_chunks': list(self.skipped),
            'skipped_messages': self.skipped_messages,
            'warnings': self.warnings,
            'several_runs': self.several_runs,
            'runs': [r.to_dict(self.time_origin) for r in self.runs],
            'segments': [s.to_dict(self.time_origin) for s in self.segments],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + '\n'

    def to_csv(self) -> str:
        """Return one CSV row per segment; the parameters in force as the last columns."""
        columns = ['index', 'run', 'run_id', 't_start', 't_end', 'periods', 'transient_periods',
                   'settled', 'mean_thrust', 'mean_thrust_std', 'model_mean_thrust', 'difference',
                   'relative_difference', 'b', 'K', 'K_name', 'force_scale']
        names = [row.name for row in PARAMETERS]
        out = io.StringIO()
        writer = csv.writer(out, lineterminator='\n')
        writer.writerow(columns + names)
        for segment in self.segments:
            row = segment.to_dict(self.time_origin)
            writer.writerow([_cell(row[c]) for c in columns]
                            + [_cell(segment.parameters.get(n)) for n in names])
        return out.getvalue()

    def run_lines(self) -> list[str]:
        """Say which run of the simulator the bag holds, or that it holds several."""
        if not self.several_runs:
            run = self.runs[0]
            return [] if run.run_id is None else [
                f'run: id {run.run_id}, started {run.started or "?"}']
        lines = [f'runs: {len(self.runs)} runs of the simulator (it was restarted while '
                 'recording); no segment joins two']
        for run in self.runs:
            segments = (', '.join(str(i) for i in run.segments) if run.segments else 'none')
            span = ('' if run.t_start is None or run.t_end is None else
                    f', t = {run.t_start + self.time_origin:.3f}-'
                    f'{run.t_end + self.time_origin:.3f} s')
            begins = '' if run.index == 0 else f'; it begins where {run.begins}'
            lines.append(f'  {run.label()}: segments {segments}{span}{begins}')
        return lines

    def table(self) -> str:
        """Return the human-readable summary: sources, one line per segment, notes."""
        lines = [
            f'bag: {self.bag}',
            f'periods from {self.period_source}; mean thrust from {self.thrust_source}',
            f'parameters: {self.parameters_source}',
            *self.run_lines(),
            '',
            f'{"run  " if self.several_runs else ""}'
            f'{"seg":>3}  {"t [s]":>17}  {"periods":>7}  {"b":>6}  {"K":>10}  '
            f'{"F bag [N]":>20}  {"F model [N]":>11}  {"diff":>9}  {"F bag / F_scale":>15}',
        ]
        for s in self.segments:
            config = s.config
            span = f'{s.t_start + self.time_origin:.3f}-{s.t_end + self.time_origin:.3f}'
            bag = '-' if s.mean_thrust is None else (
                f'{s.mean_thrust:.6g} ± {s.mean_thrust_std or 0.0:.1e}'
                + ('' if s.settled else '*'))
            diff = _percent(s.relative_difference)
            lines.append(
                (f'{s.run:>3}  ' if self.several_runs else '') +
                f'{s.index:>3}  {span:>17}  {len(s.steady):>3}/{len(s.periods):<3}  '
                f'{_fmt(config.b if config else None, ".4g"):>6}  '
                f'{s.k_name + "=" + _fmt(config.K if config else None, ".4g"):>10}  '
                f'{bag:>20}  '
                f'{_fmt(s.model_mean_thrust, ".6g"):>11}  '
                f'{diff:>9}  '
                f'{_fmt(s.dimensionless(s.mean_thrust), ".4f"):>15}')
        lines.append('')
        # The first segment of each run after the first.
        starts = {run.segments[0] for run in self.runs[1:] if run.segments}
        for s in self.segments:
            if s.index in starts:
                lines.append(f'segment {s.index} starts run {s.run}: the simulator was '
                             'started again')
            elif s.changed:
                changes = ', '.join(f'{k} = {v!r}' for k, v in s.changed.items())
                lines.append(f'segment {s.index} starts with {changes}')
            elif s.index > 0 and not s.unexplained:
                lines.append(f'segment {s.index} starts where the simulator was reset (or its '
                             'parameters set to the same values)')
            if s.model_error:
                lines.append(f'segment {s.index}: no model prediction: {s.model_error}')
            if s.mean_thrust is None:
                lines.append(f'segment {s.index}: no steady period')
        for warning in self.warnings:
            lines.append(f'warning: {warning}')
        if any(s.mean_thrust is not None and not s.settled for s in self.segments):
            lines.append(f'* fewer than {self.min_periods} steady periods: not settled')
        lines.append(f'periods: steady/all; transient criterion: {self.criterion}')
        lines.append("F_scale: the paper's unit of force (C_par L granular, "
                     'xi_perp L^2 omega viscous)')
        return '\n'.join(lines) + '\n'


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _cell(value: Any) -> Any:
    return '' if value is None else value


def _percent(ratio: float | None) -> str:
    """Return a relative difference in percent, with its leading digits even when tiny."""
    if ratio is None:
        return '-'
    percent = 100.0 * ratio
    return f'{percent:+.3f} %' if abs(percent) >= 0.01 or percent == 0.0 else f'{percent:+.1e} %'


def _fmt(value: float | None, spec: str) -> str:
    return '-' if value is None else format(value, spec)
