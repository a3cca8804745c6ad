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
Period-averaged thrust from a recorded run, compared with the model; no rclpy.

:func:`analyze` reads a bag (a directory or an ``.mcap`` file, from our recorder or from
``ros2 bag record -s mcap``) in one streaming pass and returns an :class:`Analysis`.

- Time is the messages' ``header.stamp`` (the simulation clock), never the receive time.
- Periods: by default (``periods='auto'``) the actuation periods end where the simulator
  stamped its ``~/mean_thrust`` messages, i.e. where the actuation phase wraps to 0 (with
  ``drive_source`` command, at the drive's upward zero crossings of ``y``, the cycles of
  :mod:`flapper_ros.core.commanded`: the analysis is the same, with no model value); without
  that topic, at the upward zero crossings of the hinge angle theta in ``joint_states``
  (``hinge``; of an N-link flapper ``hinge_0``, the angle of the link at the driven end)
  (linear interpolation between samples, armed only once theta went below -10 % of the last
  period's amplitude, so noise cannot double-count).  Neither assumes a frequency, so a bag
  whose frequency changed mid-run is cut right.
- Mean thrust per period, with the paper's sign (``F = -<force.x>``): the simulator's own
  period mean from ``~/mean_thrust`` when the bag has it (integrated over every step), else
  the time average of the ``~/thrust`` samples over the period (trapezoid rule; at 100
  samples a period it is about 0.3 % off, because the granular force jumps at the turning
  points).  Both are kept per period when both topics are there.
- Segments: the run is split wherever a parameter of the simulator node that the motion
  depends on (:data:`~flapper_ros.core.parameters.MODEL_FIELDS`: the physical rows of
  :data:`~flapper_ros.core.parameters.PARAMETERS`, ``links`` and ``stiffness_profile``)
  changed, and at a reset (or a set of the values in force, which the simulator announces
  the same way: so a run of the ``optimizer`` gives one segment per probe).  First source:
  the simulator's ``~/parameters`` in the bag (every parameter, stamped with the simulated
  time from which it applies), so segments start exactly there, and the start and each
  reset also begin a period (the actuation phase is 0).  For bags without it,
  ``/parameter_events``: an event is placed in simulated time at the first data message
  (``joint_states``, ``~/thrust`` or ``~/mean_thrust``) sent after it (send times,
  MCAP ``publish_time``, come from one clock and one thread in the simulator; a bag without
  them falls back on receive times).  The parameters in force at the start then come from
  the recorder's snapshot in the bag, except those the events changed before the snapshot
  was taken (the snapshot holds their later values): those from the node's declaration
  event, or the table's defaults; else from ``new_parameters`` events, else the defaults
  (and the output says which).  A segment's ``parameters`` are those in force at its start.
- Runs: a bag that spans a restart of the simulator holds several runs, each with its own
  clock from 0 and its own parameters; :mod:`flapper_ros.analysis.runs` says which run each
  message belongs to (a new ``run_id`` in ``~/parameters``, or a topic's stamps going back),
  and each run is read on its own (its own parameters, reordering and periods), so no
  segment holds periods of two runs and each is labelled from its own run's set.  The
  table, the JSON and the CSV say which run each segment is of, and when there are several.
- Self-checks: within a segment, a steady level that the period means left for another with
  no parameter change behind it splits the segment there, with a warning; a transient
  longer than the model's own settling from rest (:func:`~flapper_ros.core.thrust.march`
  to ``settle_tol``, plus 2 periods) is a warning; chunks skipped for a bad CRC are
  warnings with the messages they cost.  Warnings are in the table and the JSON.
- Reading: only the topics needed, through the MCAP index, every chunk's CRC checked (see
  :mod:`flapper_ros.bag.reader`).  With ``~/mean_thrust`` and ``~/parameters`` the table
  needs neither ``joint_states`` nor ``~/thrust``; they are read for the figures
  (``samples=True``), and then also give the sampled means and the extremes.
- Transient criterion, per segment: periods that begin before the segment does (they hold the
  change) are dropped; of the rest, the transient ends at the first period from which every
  later period's mean lies within a tolerance of the reference, the median of the last half
  of the segment's periods.  The tolerance is ``settle_tol`` (default 1e-4) relative to the
  reference (or to a tenth of the largest instantaneous thrust if that is larger, so that a
  segment with no net thrust is judged too), or five standard deviations of the last half's
  period means (from their median absolute deviation) if the run is that noisy.  So each
  steady period, and their mean, is within the tolerance of the steady value.  A segment
  with fewer than ``min_periods`` steady periods is reported as not settled.
- Model: :func:`flapper_ros.core.thrust.steady_mean_thrust` for the parameters in force, or
  for ``links`` > 1 the chain's :func:`flapper_ros.core.chain.mean_thrust` (whose settling
  from rest is not modelled: no transient warning then).

Memory does not grow with the number of messages: what is kept is one small record per
period, a reordering window of :data:`REORDER_WINDOW` messages, and the samples of the last
:data:`DETAIL_PERIODS` periods for the figures.
"""

from __future__ import annotations

from collections import deque
import csv
import dataclasses
from dataclasses import dataclass, field
import heapq
import io
import json
import math
from pathlib import Path
import statistics
from typing import Any, Callable, Iterable

from flapper_ros.analysis.runs import RunInfo, RunSplitter
from flapper_ros.bag.format import BagError
from flapper_ros.bag.reader import (BadChunk, bag_summary, parameter_snapshots,
                                    read_messages)
from flapper_ros.core.errors import FlapperError
from flapper_ros.core.medium import Medium
from flapper_ros.core.parameters import (BY_NAME, CHAIN_FIELDS, CONFIG_FIELDS, FlapperConfig,
                                         MODEL_FIELDS, PARAMETERS, rod_config)
from flapper_ros.core.thrust import steady_mean_thrust
from mcap.exceptions import McapError
import numpy as np

NODE = 'flapper_sim'
JOINT = 'hinge'
JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'
PERIOD_SOURCES = ('auto', 'mean_thrust', 'joint')
SETTLE_TOL = 1e-4
# Noise band of the transient criterion, in standard deviations of the steady periods.
NOISE_SIGMAS = 5.0
MIN_PERIODS = 3
# Periods of raw samples kept per segment for the figures, and a cap on the samples.
DETAIL_PERIODS = 3
DETAIL_SAMPLES = 50_000
# Messages held back to put the topics in stamp order: enough for the receive order of one
# recorder to differ from the stamp order by this many messages.
REORDER_WINDOW = 4096
# Theta must go below -ARM times the last period's amplitude before a crossing counts.
ARM = 0.1
# A segment ends where any parameter the motion depends on changes.
SPLITTING = MODEL_FIELDS
CRITERION = ('periods that begin before their segment are dropped; the transient then ends '
             'at the first period from which every later period mean lies within {tol:g} '
             '(relative) or {sigmas:g} standard deviations of the median of the last half of '
             'the segment; a segment needs {min_periods} steady periods to count as settled')


class AnalysisError(FlapperError):
    """A bag cannot be analysed; the message names the bag and what is missing or wrong."""


@dataclass(frozen=True)
class Topics:
    """The bag's topics the analysis reads; ``None`` where the bag has none."""

    joint_states: str | None
    thrust: str | None
    mean_thrust: str | None
    parameter_events: str | None
    parameters: str | None = None

    def needs_samples(self) -> bool:
        """
        Tell whether the table needs the full-rate topics.

        For the periods without ``~/mean_thrust``, and to place ``/parameter_events`` at the
        step they took effect without ``~/parameters``.
        """
        return self.mean_thrust is None or (self.parameters is None
                                            and self.parameter_events is not None)

    def data(self) -> list[str]:
        """Return the stamped data topics the bag has (``header.stamp``)."""
        return [t for t in (self.joint_states, self.thrust, self.mean_thrust) if t is not None]

    def wanted(self, samples: bool = True) -> list[str]:
        """Return the topics to read; without ``samples``, not the full-rate ones."""
        data = ((self.joint_states, self.thrust) if samples or self.mean_thrust is None
                else ())
        return [t for t in (*data, self.mean_thrust, self.parameter_events, self.parameters)
                if t is not None]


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
class Trace:
    """Raw samples ``(t [s], value)`` of one signal, for the figures."""

    t: np.ndarray
    value: np.ndarray

    @classmethod
    def of(cls, samples: Iterable[tuple[float, float]], start: float, end: float) -> Trace:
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
    theta: Trace | None = None
    thrust: Trace | None = None
    # What the analysis found suspect in this segment (see the module docstring).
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


# --- reading -------------------------------------------------------------------------------

def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """
    Return ``{topic: (type, message count)}`` from the summaries of a bag's files.

    :raises AnalysisError: if the bag does not exist or a file has no summary (truncated, or
        its recorder is still writing or was killed).
    """
    try:
        return {t: (s.msgtype, s.count) for t, s in bag_summary(path).items()}
    except BagError as err:
        raise AnalysisError(str(err)) from err


def find_topics(types: dict[str, str], node: str = NODE, *,
                periods: str = 'auto') -> Topics:
    """
    Pick the topics to read from ``{topic: type}``; the node's own names come first.

    :param node: the simulator node's name: topics ``/NODE/thrust``, ``/NODE/mean_thrust``.
    :param periods: ``auto``, ``mean_thrust`` or ``joint`` (see the module docstring).
    :raises AnalysisError: naming the topics that are missing.
    """
    node = node.strip('/')

    def pick(kind: str, preferred: str, suffix: str) -> str | None:
        if types.get(preferred) == kind:
            return preferred
        found = sorted(t for t, k in types.items() if k == kind and t.endswith(suffix))
        return found[0] if len(found) == 1 else None

    joint = pick(JOINT_STATE, '/joint_states', 'joint_states')
    thrust = pick(WRENCH_STAMPED, f'/{node}/thrust', '/thrust')
    mean = pick(WRENCH_STAMPED, f'/{node}/mean_thrust', '/mean_thrust')
    events = '/parameter_events' if types.get('/parameter_events') == PARAMETER_EVENT else None
    parameters = (f'/{node}/parameters' if types.get(f'/{node}/parameters') == PARAMETER_EVENT
                  else None)
    if periods == 'joint':
        mean = None
    want_joint = f'/joint_states ({JOINT_STATE})'
    want_thrust = f'/{node}/thrust ({WRENCH_STAMPED})'
    want_mean = f'/{node}/mean_thrust ({WRENCH_STAMPED})'
    missing = []
    if periods == 'mean_thrust' and mean is None:
        missing = [want_mean]
    elif mean is None and (joint is None or thrust is None):
        missing = [t for t, have in ((want_joint, joint), (want_thrust, thrust)) if not have]
        if periods == 'auto':
            missing = [f'{want_mean}, or {" and ".join(missing)}']
    if missing:
        has = ', '.join(f'{t} ({k})' for t, k in sorted(types.items())) or 'no topics'
        raise AnalysisError(f'the bag lacks {"; ".join(missing)}; it has {has}')
    return Topics(joint, thrust, mean, events, parameters)


def _stamp(message: Any) -> int:
    stamp = message.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _parameter_value(value: Any) -> Any:
    """Return the Python value of an ``rcl_interfaces/ParameterValue`` (None if unset)."""
    kind = value.type
    if kind == 1:
        return bool(value.bool_value)
    if kind == 2:
        return int(value.integer_value)
    if kind == 3:
        return float(value.double_value)
    if kind == 4:
        return str(value.string_value)
    arrays = {5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
              8: 'double_array_value', 9: 'string_array_value'}
    if kind in arrays:
        # A reader may give a numpy array: Python numbers, so that values compare as lists.
        items = getattr(value, arrays[kind])
        return list(items.tolist() if hasattr(items, 'tolist') else items)
    return None


def _node_snapshot(snapshots: dict[str, tuple[int | None, dict[str, Any]]],
                   node: str) -> tuple[int | None, dict[str, Any]] | None:
    for name, snapshot in snapshots.items():
        if name.strip('/') == node or name.strip('/').split('/')[-1] == node:
            return snapshot
    return None


# --- the streaming pass --------------------------------------------------------------------

class _ReorderWindow:
    """Release items in stamp order, holding back :data:`REORDER_WINDOW` of them."""

    def __init__(self, size: int, sink: Callable[[float, int, Any], None]) -> None:
        self._heap: list = []
        self._size = size
        self._count = 0
        self._sink = sink
        self.released = -math.inf

    def push(self, t: float, priority: int, item: Any) -> None:
        self._count += 1
        heapq.heappush(self._heap, (t, priority, self._count, item))
        if len(self._heap) > self._size:
            self._release()

    def drain(self) -> None:
        while self._heap:
            self._release()

    def _release(self) -> None:
        t, priority, _, item = heapq.heappop(self._heap)
        # An item older than one already released (beyond the window) is taken as late.
        self.released = max(self.released, t)
        self._sink(self.released, priority, item)


class _ChangeLocator:
    """
    Place parameter events in simulated time: at the first data message sent after them.

    Messages are compared by send time (MCAP ``publish_time``) when the bag has it, else by
    receive time; the last :data:`REORDER_WINDOW` data messages are kept to look back.
    """

    def __init__(self) -> None:
        self._recent: deque[tuple[int, float]] = deque(maxlen=REORDER_WINDOW)
        self._pending: list[tuple[int, Any]] = []

    def data(self, sent: int, t: float) -> list[tuple[float, Any]]:
        self._recent.append((sent, t))
        if not self._pending:
            return []
        placed = [(t, item) for when, item in self._pending if sent > when]
        self._pending = [(when, item) for when, item in self._pending if sent <= when]
        return placed

    def event(self, sent: int, item: Any) -> list[tuple[float, Any]]:
        later = [t for when, t in self._recent if when > sent]
        if later:
            return [(min(later), item)]
        self._pending.append((sent, item))
        return []


class _Run:
    """
    The stamp-ordered stream of one run, cut into periods as it goes.

    Fed by :class:`_ReorderWindow` with ``theta``, ``thrust`` (propulsive, ``-force.x``),
    ``reported`` (the simulator's period mean) and ``change`` items.
    """

    def __init__(self, *, boundaries_from_reported: bool, has_thrust: bool) -> None:
        self.from_reported = boundaries_from_reported
        self.has_thrust = has_thrust
        self.periods: list[Period] = []
        self.initial: dict[str, Any] = {}
        # (time, (parameters after, those that changed)), in time order.
        self.changes: list[tuple[float, tuple[dict[str, Any], dict[str, Any]]]] = []
        self.details: list[tuple[list, list]] = []
        self.first: float | None = None
        self.last: float | None = None
        # Period being filled: its start, the thrust integral there, and the extremes.
        self._start: float | None = None
        self._boundary_integral = math.nan  # at the last boundary whose integral is known
        self._extremes = [math.inf, -math.inf, math.inf, -math.inf]
        self._pending: list[tuple[float, Period | None]] = []  # boundaries, integral unknown
        # Thrust: recent (t, f, integral up to t), to integrate up to a boundary found late.
        self._history: deque[tuple[float, float, float]] = deque(maxlen=256)
        # Theta crossing detector.
        self._previous: tuple[float, float] | None = None
        self._armed = False
        self._amplitude = 0.0
        self._period_amplitude = 0.0
        # Raw samples of the last DETAIL_PERIODS periods.
        self._theta: deque[tuple[float, float]] = deque(maxlen=DETAIL_SAMPLES)
        self._thrust: deque[tuple[float, float]] = deque(maxlen=DETAIL_SAMPLES)
        self._ends: deque[float] = deque(maxlen=DETAIL_PERIODS + 1)

    def __call__(self, t: float, priority: int, item: Any) -> None:
        kind, value = item
        if kind == 'change':
            self._change(t, *value)
            return
        if kind == 'phase0':
            # The simulator started or was reset here: the run, and a period, begin.
            if self.first is None:
                self.first = self.last = t
            if self.from_reported:
                self._boundary(t, math.nan)
            return
        if self.first is None:
            self.first = t
        self.last = t if self.last is None else max(self.last, t)
        if kind == 'theta':
            self._on_theta(t, value)
        elif kind == 'thrust':
            self._on_thrust(t, value)
        elif self.from_reported:
            self._boundary(t, value)

    def _change(self, t: float, parameters: dict[str, Any], changed: dict[str, Any]) -> None:
        if self.changes and t <= self.changes[-1][0]:
            # Two changes between the same two messages: one change.
            t0, (_, earlier) = self.changes[-1]
            self.changes[-1] = (t0, (parameters, {**earlier, **changed}))
        elif self.first is None or t <= self.first:
            self.initial = parameters
        else:
            self._snapshot(t)
            self.changes.append((t, (parameters, changed)))

    def finish(self) -> None:
        for _, period in self._pending:
            if period is not None:
                self._choose(period)  # sampled stays NaN: no thrust sample after its end
        self._pending.clear()
        self._snapshot(math.inf)

    def _on_theta(self, t: float, theta: float) -> None:
        ext = self._extremes
        ext[0], ext[1] = min(ext[0], theta), max(ext[1], theta)
        self._theta.append((t, theta))
        self._period_amplitude = max(self._period_amplitude, abs(theta))
        reference = self._amplitude or self._period_amplitude
        if theta < -ARM * reference:
            self._armed = True
        previous, self._previous = self._previous, (t, theta)
        if self.from_reported or previous is None or not self._armed:
            return
        t0, theta0 = previous
        if theta0 < 0.0 <= theta and t > t0:
            self._armed = False
            self._amplitude, self._period_amplitude = self._period_amplitude, abs(theta)
            self._boundary(t0 + (t - t0) * -theta0 / (theta - theta0), math.nan,
                           extreme=theta)

    def _on_thrust(self, t: float, thrust: float) -> None:
        history = self._history
        if history:
            t0, f0, integral0 = history[-1]
            if t <= t0:
                return  # a repeated stamp adds no time
            history.append((t, thrust, integral0 + 0.5 * (f0 + thrust) * (t - t0)))
        else:
            history.append((t, thrust, 0.0))
        self._thrust.append((t, thrust))
        self._resolve_known()
        ext = self._extremes
        ext[2], ext[3] = min(ext[2], thrust), max(ext[3], thrust)

    def _integral(self, t: float) -> float:
        """Return the thrust integral from the first sample to ``t``; NaN before it."""
        history = self._history
        if not history or t < history[0][0]:
            return math.nan
        for (t0, f0, i0), (t1, f1, _) in zip(reversed(list(history)[:-1]),
                                             reversed(history)):
            if t0 <= t <= t1:
                f = f0 + (f1 - f0) * (t - t0) / (t1 - t0)
                return i0 + 0.5 * (f0 + f) * (t - t0)
        return history[-1][2] if t == history[-1][0] else math.nan

    def _boundary(self, t: float, reported: float, extreme: float | None = None) -> None:
        """End the open period, if any, at ``t`` and start the next one there."""
        period = None
        if self._start is not None and t > self._start:
            period = Period(self._start, t, math.nan, math.nan, reported, *self._extremes)
            self.periods.append(period)
        if self.has_thrust:
            # The thrust integral up to t may not be known yet: the thrust samples around t
            # can come after the sample of theta that showed the crossing.
            self._pending.append((t, period))
            self._resolve_known()
        elif period is not None:
            self._choose(period)
        self._start = t
        self._extremes = [math.inf, -math.inf, math.inf, -math.inf]
        if extreme is not None:
            self._extremes[0:2] = [extreme, extreme]
        self._ends.append(t)
        self._trim()

    def _resolve_known(self) -> None:
        """Take the thrust integral at each boundary the thrust samples have passed."""
        history = self._history
        while self._pending and history and self._pending[0][0] <= history[-1][0]:
            t, period = self._pending.pop(0)
            integral = self._integral(t)
            if period is not None:
                period.sampled = (integral - self._boundary_integral) / (t - period.start)
                self._choose(period)
            self._boundary_integral = integral

    def _choose(self, period: Period) -> None:
        period.mean_thrust = period.reported if self.from_reported else period.sampled

    def _trim(self) -> None:
        if len(self._ends) == self._ends.maxlen:
            oldest = self._ends[0]
            for samples in (self._theta, self._thrust):
                while samples and samples[0][0] < oldest:
                    samples.popleft()

    def _snapshot(self, end: float) -> None:
        """
        Keep the last whole periods' raw samples before ``end``, for the segment ending there.

        The samples after the last boundary before ``end`` belong to a partial period: they
        are left out, so that the figure shows whole periods only.
        """
        bounds = [t for t in self._ends if t <= end]
        last = bounds[-1] if len(bounds) > 1 else end
        self.details.append(([s for s in self._theta if s[0] < end and s[0] <= last],
                             [s for s in self._thrust if s[0] < end and s[0] <= last]))


class _TimeOrigin:
    """The stamp [ns] that times are counted from, shared by the runs of a bag."""

    def __init__(self) -> None:
        self.origin: int | None = None

    def seconds(self, stamp: int) -> float:
        if self.origin is None:
            self.origin = _origin(stamp)
        return (stamp - self.origin) * 1e-9


class _Pass:
    """
    One run's messages, in the bag's order, into its :class:`_Run` through a reorder window.

    Each run of the simulator in a bag (:mod:`flapper_ros.analysis.runs`) has a pass of its
    own: its parameters, its reordering and its periods never meet another run's.
    """

    def __init__(self, topics: Topics, samples: bool, events_topic: str | None,
                 event_node: str, joint: str, path: str | Path, origin: _TimeOrigin,
                 parameters: dict[str, Any]) -> None:
        self.topics = topics
        self.run = _Run(boundaries_from_reported=topics.mean_thrust is not None,
                        has_thrust=topics.thrust is not None and samples)
        self.window = _ReorderWindow(REORDER_WINDOW, self.run)
        self.locator = _ChangeLocator()
        self.parameters = dict(parameters)
        self._events_topic = events_topic
        self._event_node = event_node
        self._joint = joint
        self._path = path
        self._origin = origin
        self._joint_index: dict[tuple, int] = {}
        self._sets = 0  # ~/parameters messages of the node in this run
        self.seen_data = False
        self.from_events = False

    @property
    def has_parameters(self) -> bool:
        """Tell whether the run had a parameter set of its own (else: the defaults)."""
        return self._sets > 0 or self.from_events

    def finish(self) -> None:
        self.window.drain()
        self.run.finish()

    def feed(self, message: Any) -> None:
        topics, window, parameters = self.topics, self.window, self.parameters
        topic, msg = message.topic, message.message
        sent = message.publish_time or message.log_time
        if topic == topics.parameters:
            if msg.node.rstrip('/') != self._event_node:
                return
            self._sets += 1
            t = self._origin.seconds(msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec)
            values = {p.name: _parameter_value(p.value) for p in msg.new_parameters}
            values = {k: v for k, v in values.items() if k in BY_NAME and v is not None}
            changed = {k: v for k, v in values.items() if v != parameters.get(k)}
            parameters.update(values)
            # A change of a physical parameter, or a reset (the same set again), starts a
            # segment at the stamp: the first step under this set follows it.  The first set
            # goes through the window too: received after data (a recorder that matched late
            # gets each topic's history in no set order), it still labels what it precedes.
            first = self._sets == 1
            if first or not changed or any(n in SPLITTING for n in changed):
                window.push(t, 0, ('change', (dict(parameters), changed)))
            if first or not changed:
                # The start and a reset put the actuation phase at 0: a period starts here.
                window.push(t, 0, ('phase0', None))
            return
        if topic == self._events_topic:
            if msg.node.rstrip('/') != self._event_node:
                return
            changed = {}
            for p in (*msg.new_parameters, *msg.changed_parameters):
                value = _parameter_value(p.value)
                if p.name in BY_NAME and value is not None and value != parameters[p.name]:
                    changed[p.name] = value
            if not self.seen_data and msg.new_parameters:
                self.from_events = True
            if not changed:
                return
            parameters.update(changed)
            if not self.seen_data:
                # The node declaring its parameters, or set before any data: no split.
                return
            if any(name in SPLITTING for name in changed):
                for t, item in self.locator.event(sent, (dict(parameters), changed)):
                    window.push(t, 0, ('change', item))
            return
        if topic == topics.parameter_events:
            return  # ~/parameters is in the bag: the events are not needed
        t = self._origin.seconds(_stamp(msg))
        if not self.seen_data:
            self.seen_data = True
            if not self.run.initial:
                self.run.initial = dict(parameters)
        for placed, item in self.locator.data(sent, t):
            window.push(placed, 0, ('change', item))
        if topic == topics.mean_thrust:
            window.push(t, 1, ('reported', -float(msg.wrench.force.x)))
        elif topic == topics.thrust:
            window.push(t, 1, ('thrust', -float(msg.wrench.force.x)))
        else:
            index = self._joint_of(tuple(msg.name))
            if index < len(msg.position):
                window.push(t, 1, ('theta', float(msg.position[index])))

    def _joint_of(self, names: tuple) -> int:
        """Return the index of theta's joint in ``names``."""
        joint = self._joint
        if names not in self._joint_index:
            if joint in names:
                self._joint_index[names] = names.index(joint)
            elif joint == JOINT and f'{JOINT}_0' in names:
                self._joint_index[names] = names.index(f'{JOINT}_0')  # an N-link flapper's
            elif len(names) == 1:
                self._joint_index[names] = 0
            else:
                raise AnalysisError(
                    f'{self._path}: {self.topics.joint_states} has no joint {self._joint!r} '
                    f'(it has {", ".join(names) or "none"})')
        return self._joint_index[names]


def analyze(path: str | Path, *, node: str = NODE, joint: str = JOINT,
            periods: str = 'auto', settle_tol: float = SETTLE_TOL,
            min_periods: int = MIN_PERIODS, samples: bool | None = None,
            skip_bad_chunks: bool = False,
            progress: Callable[[int], None] | None = None) -> Analysis:
    """
    Analyse a bag: per-segment steady mean thrust and its spread, against the model.

    :param path: a bag directory or an ``.mcap`` file.
    :param node: the simulator node's name (its topics and parameter events).
    :param joint: the joint in ``joint_states`` whose position is theta.
    :param periods: ``auto``, ``mean_thrust`` or ``joint``: where periods come from.
    :param settle_tol: the transient criterion's relative tolerance.
    :param min_periods: steady periods a segment needs to count as settled.
    :param samples: also read the full-rate ``joint_states`` and ``~/thrust`` (for the
        figures, the sampled means and the extremes); None: only if the periods or the
        placement of parameter events need them.
    :param skip_bad_chunks: skip chunks whose CRC fails (counted in ``skipped``) instead of
        refusing the bag.
    :param progress: called with the number of messages read, now and then.
    :raises AnalysisError: if the bag is missing, truncated, empty, corrupt or lacks a topic
        needed.
    """
    if periods not in PERIOD_SOURCES:
        raise ValueError(f'periods must be one of {", ".join(PERIOD_SOURCES)}, got {periods!r}')
    if not (math.isfinite(settle_tol) and settle_tol > 0.0):
        raise ValueError(f'settle_tol must be finite and > 0, got {settle_tol!r}')
    if min_periods < 1:
        raise ValueError(f'min_periods must be >= 1, got {min_periods!r}')
    node = node.strip('/')
    summary = bag_topics(path)
    topics = find_topics({t: k for t, (k, _) in summary.items()}, node, periods=periods)
    if topics.parameters is not None and not summary[topics.parameters][1]:
        # Listed without a message (a recorder subscribed, nothing was published): the
        # parameters must come from elsewhere.
        topics = dataclasses.replace(topics, parameters=None)
    if samples is None:
        samples = topics.needs_samples()
    wanted = topics.wanted(samples)
    event_node = '/' + node
    skipped: list[BadChunk] = []
    on_bad_chunk = skipped.append if skip_bad_chunks else None

    def messages(names: list[str]):
        return read_messages(path, names, on_bad_chunk=on_bad_chunk)

    parameters = {row.name: row.default for row in PARAMETERS}
    source = 'defaults of the parameter table (the bag records none: the model assumes them)'
    if topics.parameters is not None:
        # The simulator said which set applies from when: nothing else is needed.
        source = f"the simulator's {topics.parameters} in the bag"
        events_topic = None
    else:
        events_topic = topics.parameter_events
        try:
            snapshot = _node_snapshot(parameter_snapshots(path), node)
        except (BagError, McapError, OSError) as err:
            raise AnalysisError(f'{path}: cannot read the recorded parameters: {err}') from err
        if snapshot is not None:
            source = 'recorded in the bag by the recorder'
            snapshot_time, values = snapshot
            values = {k: v for k, v in values.items() if k in BY_NAME}
            if events_topic is not None and snapshot_time is not None:
                # The snapshot may have been taken after changes already made: it then
                # tells the later values, not the first ones.
                early = _early_changes(_read(messages, [events_topic], path), event_node,
                                       snapshot_time)
                for name in early:
                    values[name] = early[name]
            parameters.update(values)

    counts = dict.fromkeys(wanted, 0)
    runs = RunSplitter([t for t in wanted if t in topics.data()], topics.parameters,
                       events_topic, event_node)
    origin = _TimeOrigin()
    passes: list[_Pass] = []

    def feed(routed: list[tuple[int, Any]]) -> None:
        for index, message in routed:
            while len(passes) <= index:
                # A later run starts from the table's defaults: the recorder's snapshot
                # and the early events are the first run's.
                passes.append(_Pass(topics, samples, events_topic, event_node, joint, path,
                                    origin, parameters if not passes else
                                    {row.name: row.default for row in PARAMETERS}))
            passes[index].feed(message)

    read = 0
    for message in _read(messages, wanted, path):
        read += 1
        if progress is not None and read % 10_000 == 0:
            progress(read)
        counts[message.topic] += 1
        feed(runs.route(message))
    feed(runs.flush())
    for each in passes:
        each.finish()
    if topics.parameters is None and source.startswith('defaults') and passes and (
            passes[0].from_events):
        source = "the node's parameter events in the bag"
    data = {t: n for t, n in counts.items()
            if t not in (topics.parameter_events, topics.parameters)}
    with_data = [p.run for p in passes if p.run.first is not None and p.run.last is not None]
    if not with_data:
        raise AnalysisError(f'{path} holds no messages on {", ".join(data)}')
    if not any(run.periods for run in with_data):
        span = max(run.last - run.first for run in with_data)  # type: ignore[operator]
        raise AnalysisError(
            f'{path}: no complete actuation period found in {span:.6g} s of '
            f'{topics.mean_thrust or topics.joint_states}')
    segments: list[Segment] = []
    notes: list[str] = []
    first_of: dict[str, int] = {}
    for info in runs.runs[:len(passes)]:
        if info.run_id is None:
            continue
        if info.run_id in first_of:
            # A sim's stamps went back: two sims of this name at once, or a reordered bag.
            notes.append(f'{info.label()} has the id of run {first_of[info.run_id]}: the '
                         "stamps went back within one sim's run (two simulators of this name "
                         'at once?); analysed apart')
        else:
            first_of[info.run_id] = info.index
    for info, each in zip(runs.runs, passes):
        run = each.run
        info.t_start, info.t_end = run.first, run.last
        if run.first is None or run.last is None or not run.periods:
            if len(runs.runs) > 1:
                held = ('no data message' if run.first is None or run.last is None else
                        f'no complete actuation period in {run.last - run.first:.6g} s')
                notes.append(f'{info.label()} holds {held}: no segment')
            continue
        if not each.has_parameters and info.index > 0:
            notes.append(f'{info.label()}: no parameter set of its own in the bag; '
                         "the table's defaults are assumed")
        for segment in _segments(run, settle_tol, min_periods):
            segment.index, segment.run, segment.run_id = len(segments), info.index, info.run_id
            info.segments.append(segment.index)
            segments.append(segment)
    from_reported = topics.mean_thrust is not None
    return Analysis(str(path), topics, segments,
                    period_source=(f'{topics.mean_thrust} stamps (where the actuation phase '
                                   'wraps)' if from_reported else
                                   f'upward zero crossings of theta in {topics.joint_states}'),
                    thrust_source=(f"{topics.mean_thrust} (the simulator's period means)"
                                   if from_reported else
                                   f'{topics.thrust} samples, averaged over each period'),
                    parameters_source=source, settle_tol=settle_tol, min_periods=min_periods,
                    time_origin=(origin.origin or 0) * 1e-9, messages=counts,
                    skipped=[str(b) for b in skipped],
                    skipped_messages=sum(b.messages for b in skipped),
                    runs=runs.runs[:len(passes)], run_warnings=notes)


def _read(messages: Callable[[list[str]], Iterable[Any]], names: list[str],
          path: str | Path) -> Iterable[Any]:
    """Yield the messages of ``names``; a bad chunk or a read error is an AnalysisError."""
    try:
        yield from messages(names)
    except BadChunk as err:
        hint = '`flapper analyze --skip-bad-chunks` analyses the rest'
        raise AnalysisError(f'{err}; {hint}') from err
    except BagError as err:
        raise AnalysisError(str(err)) from err
    except McapError as err:
        raise AnalysisError(f'{path} cannot be read to the end: {err}') from err


def _origin(stamp: int) -> int:
    # Simulated time starts near 0 and is kept as it is; wall-clock stamps are counted from
    # their first whole second so that float seconds stay exact.
    return 0 if stamp < 10**18 else stamp - stamp % 1_000_000_000


def _early_changes(events: Iterable[Any], node: str, before: int) -> dict[str, Any]:
    """
    Return the first values of the parameters the node changed before time ``before``.

    ``{name: value before the first change}``: from the node's declaration event if the bag
    has it, else the table's default.  A snapshot taken after such a change holds the later
    value, which must not be taken as the value the run started with.
    """
    declared: dict[str, Any] = {}
    early: dict[str, Any] = {}
    for message in events:
        msg = message.message
        if msg.node.rstrip('/') != node or message.log_time >= before:
            continue
        for p in msg.new_parameters:
            if p.name in BY_NAME:
                declared.setdefault(p.name, _parameter_value(p.value))
        for p in msg.changed_parameters:
            if p.name in BY_NAME and p.name not in early:
                early[p.name] = declared.get(p.name, BY_NAME[p.name].default)
    return early


def _segments(run: _Run, settle_tol: float, min_periods: int) -> list[Segment]:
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
        segment.theta = Trace.of(theta, segment.t_start, segment.t_end) if theta else None
        segment.thrust = Trace.of(thrust, segment.t_start, segment.t_end) if thrust else None
        _model(segment)
        result.extend(_split_unexplained(segment, settle_tol))
    for index, segment in enumerate(result):
        segment.index = index
        _check_settling(segment, settle_tol)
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


def _check_settling(segment: Segment, settle_tol: float) -> None:
    """Warn if the transient outlasted the model's own settling from rest (plus 2 periods)."""
    if segment.config is None or segment.unexplained or segment.parameters.get('links', 1) > 1:
        return  # the chain's settling from rest is not modelled
    if segment.parameters.get('drive_source', 'waveform') == 'command':
        return  # nor a commanded drive's
    straddling = sum(1 for p in segment.periods if p.start < segment.t_start)
    transient = segment.transient - straddling
    settling = _model_settling(segment.config, settle_tol)
    if settling is not None and transient > settling + 2:
        segment.warnings.append(
            f'the transient took {transient} periods, longer than the model needs from rest '
            f'for these parameters ({settling} periods to {settle_tol:g})')


_SETTLING_CACHE: dict[tuple[FlapperConfig, float], int | None] = {}


def _model_settling(config: FlapperConfig, settle_tol: float) -> int | None:
    """Return the periods the model takes from rest until successive means agree to tol."""
    key = (config, settle_tol)
    if key not in _SETTLING_CACHE:
        from flapper_ros.core.thrust import config_model, march

        try:
            _SETTLING_CACHE[key] = march(config_model(config), rtol=settle_tol,
                                         max_periods=1000)[1]
        except (ValueError, RuntimeError):
            _SETTLING_CACHE[key] = None
    return _SETTLING_CACHE[key]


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
    """Return the criterion's tolerance for these period means (module docstring)."""
    tail = means[len(means) // 2:]
    reference = statistics.median(tail)
    # 1.4826 MAD estimates a standard deviation, unmoved by the transient's end in the tail.
    sigma = 1.4826 * statistics.median(abs(m - reference) for m in tail)
    return max(settle_tol * max(abs(reference), floor), NOISE_SIGMAS * sigma)


def settling_periods(means: list[float], settle_tol: float, floor: float = 0.0) -> int:
    """
    Return how many leading periods are transient (the module docstring's criterion).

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


_MODEL_CACHE: dict[tuple[FlapperConfig, int, tuple[float, ...]], float] = {}


def _model(segment: Segment) -> None:
    """Set the segment's configuration and the core's prediction for it."""
    try:
        values = {name: BY_NAME[name].check(segment.parameters[name])
                  for name in CONFIG_FIELDS}
        # A bag from before the chain has neither: one link.
        chain = {name: BY_NAME[name].check(segment.parameters.get(name, BY_NAME[name].default))
                 for name in CHAIN_FIELDS}
        links, profile = chain['links'], chain['stiffness_profile']
        config = FlapperConfig(**values)
        if profile and len(profile) != links:
            raise ValueError(f'stiffness_profile has {len(profile)} values for {links} links')
        if links == 1:
            config = rod_config(config, profile)
    except (KeyError, ValueError) as err:
        segment.model_error = f'the parameters do not make a flapper: {err}'
        return
    segment.config = config
    if segment.parameters.get('drive_source', 'waveform') == 'command':
        # The drive followed commands: the core's waveform prediction is not for that motion.
        segment.model_error = ('a commanded drive (drive_source command): the model predicts '
                               'the waveform run, not the commanded motion')
        return
    key = (config, links, profile if links > 1 else ())
    if key not in _MODEL_CACHE:
        try:
            _MODEL_CACHE[key] = _predict(config, links, profile)
        except (FlapperError, ValueError) as err:  # ValueError: scipy's root finders
            segment.model_error = f'the model has no periodic steady state: {err}'
            return
    segment.model_mean_thrust = _MODEL_CACHE[key]


def _predict(config: FlapperConfig, links: int, profile: tuple[float, ...]) -> float:
    """Return the model's steady mean thrust [N]: the rod's, or the chain's for N > 1."""
    if links == 1:
        return steady_mean_thrust(config)
    from flapper_ros.core.chain import config_chain, mean_thrust

    model = config_chain(config, links, profile or None)
    return mean_thrust(model).mean_thrust * config.force_scale
