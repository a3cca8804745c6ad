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
  for ``links`` > 1 the chain's :func:`flapper_ros.core.chain.chain_mean_thrust` (whose settling
  from rest is not modelled: no transient warning then).

Memory does not grow with the number of messages: what is kept is one small record per
period, a reordering window of :data:`~flapper_ros.analysis.period_detector.REORDER_WINDOW`
messages, and the samples of the last
:data:`~flapper_ros.analysis.period_detector.DETAIL_PERIODS` periods for the figures.

This module is the front end; the parts are :mod:`~flapper_ros.analysis.topics` (which
topics), :mod:`~flapper_ros.analysis.run_pass` (one run's messages, in order),
:mod:`~flapper_ros.analysis.change_location` (parameter events placed in simulated time),
:mod:`~flapper_ros.analysis.period_detector` (periods cut as the samples come),
:mod:`~flapper_ros.analysis.segmentation` (segments and transients),
:mod:`~flapper_ros.analysis.model_check` (the model's prediction) and
:mod:`~flapper_ros.analysis.results` (what is returned).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable, Iterable

from flapper_ros.analysis.change_location import early_changes, node_snapshot
from flapper_ros.analysis.errors import AnalysisError
from flapper_ros.analysis.results import Analysis, MIN_PERIODS, Segment
from flapper_ros.analysis.run_pass import RunPass, TimeOrigin
from flapper_ros.analysis.runs import RunSplitter
from flapper_ros.analysis.segmentation import segments_of
from flapper_ros.analysis.topics import bag_topics, find_topics, JOINT, NODE, PERIOD_SOURCES
from flapper_ros.bag.format import BagError
from flapper_ros.bag.reader import BadChunk, parameter_snapshots, read_messages
from flapper_ros.core.errors import ConfigurationError
from flapper_ros.core.parameters import BY_NAME, PARAMETERS
from mcap.exceptions import McapError

SETTLE_TOL = 1e-4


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
        raise ConfigurationError(
            f'periods must be one of {", ".join(PERIOD_SOURCES)}, got {periods!r}')
    if not (math.isfinite(settle_tol) and settle_tol > 0.0):
        raise ConfigurationError(f'settle_tol must be finite and > 0, got {settle_tol!r}')
    if min_periods < 1:
        raise ConfigurationError(f'min_periods must be >= 1, got {min_periods!r}')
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
            snapshot = node_snapshot(parameter_snapshots(path), node)
        except (BagError, McapError, OSError) as err:
            raise AnalysisError(f'{path}: cannot read the recorded parameters: {err}') from err
        if snapshot is not None:
            source = 'recorded in the bag by the recorder'
            snapshot_time, values = snapshot
            values = {k: v for k, v in values.items() if k in BY_NAME}
            if events_topic is not None and snapshot_time is not None:
                # The snapshot may have been taken after changes already made: it then
                # tells the later values, not the first ones.
                early = early_changes(_read(messages, [events_topic], path), event_node,
                                      snapshot_time)
                for name in early:
                    values[name] = early[name]
            parameters.update(values)

    counts = dict.fromkeys(wanted, 0)
    runs = RunSplitter([t for t in wanted if t in topics.data()], topics.parameters,
                       events_topic, event_node)
    origin = TimeOrigin()
    passes: list[RunPass] = []

    def feed(routed: list[tuple[int, Any]]) -> None:
        for index, message in routed:
            while len(passes) <= index:
                # A later run starts from the table's defaults: the recorder's snapshot
                # and the early events are the first run's.
                passes.append(RunPass(topics, samples, events_topic, event_node, joint, path,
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
        for segment in segments_of(run, settle_tol, min_periods):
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
