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
Bags that span a restart of the simulator: each run its own segments, labelled by its own set.

Written with rosbags alone (:mod:`synthetic_bags`): run A at ``stiffness`` 0.26 with a mean
thrust of exactly 1.5 N, then run B, started after A stopped (or was killed in the middle of a
period), at 0.052 with exactly 0.7 N, each with its stamps from 0 (issue 25: A was labelled
with B's set, or one segment mixed both).  With and without the run id in ``~/parameters``
(bags of a simulator from before it), from ``/parameter_events`` alone, and with the table's
samples or without.
"""

from __future__ import annotations

import csv
import io
import json

from flapper_ros.analysis.periods import analyze
from flapper_ros.core.parameters import PARAMETERS
import pytest
from synthetic_bags import parameter_event, run_messages, Stretch, write_bag

NS = 1_000_000_000
NODE = '/flapper_sim'
SET = f'{NODE}/parameters'
A = {'stiffness': 0.26, 'run_id': '0123456789abcdef', 'run_started': '2026-12-23T20:00:00Z'}
B = {'stiffness': 0.052, 'run_id': 'fedcba9876543210', 'run_started': '2026-12-23T20:01:00Z'}
# Wall seconds between A's last message and B's first: a new process starting.
GAP = 2 * NS


def parameter_set(stamp: int, values: dict, ids: bool = True,
                  received: int | None = None) -> tuple:
    """Return ``(topic, received ns, set stamped stamp ns)``: received at its stamp if None."""
    full = {row.name: row.default for row in PARAMETERS}
    full.update({k: v for k, v in values.items() if ids or not k.startswith('run_')})
    return SET, stamp if received is None else received, parameter_event(stamp, NODE, new=full)


def run(values: dict, periods: int, mean: float, *, ids: bool = True,
        until: float | None = None, events: bool = False, late: float | None = None,
        changes: tuple[tuple[float, dict], ...] = ()) -> list[tuple]:
    """
    Return one run's ``(topic, received ns, message)``: its set at 0, then periods of 1 s.

    :param until: the run is killed at this stamp [s]: nothing after it.
    :param events: its parameters as ``/parameter_events`` (a declaration) instead.
    :param late: its set at 0 is received after the data up to this stamp [s].
    :param changes: sets (``stamp [s], values``) of the same run later on (a reset).
    """
    messages = list(run_messages([Stretch(1.0, periods, mean)], initial=(
        {**{row.name: row.default for row in PARAMETERS}, 'stiffness': values['stiffness']}
        if events else None)))
    if not events:
        at = 0 if late is None else next(k for k, (_, ns, _) in enumerate(messages)
                                         if ns > late * NS)
        messages.insert(at, parameter_set(0, values, ids, None if late is None
                                          else round(late * NS)))
    for stamp, more in changes:
        at = next(k for k, (_, ns, _) in enumerate(messages) if ns > stamp * NS)
        messages.insert(at, parameter_set(round(stamp * NS), {**values, **more}, ids))
    if until is not None:
        messages = [m for m in messages if m[1] <= until * NS]
    return messages


def restart(first: list[tuple], second: list[tuple]) -> list[tuple]:
    """Return both runs in one recording, received one after the other (wall time goes on)."""
    end = max(ns for _, ns, _ in first) + GAP
    return ([(*m, m[1]) for m in first] + [(*m, end + m[1]) for m in second])


def check_two_runs(analysis, *, ids: bool, a_end: float, a_periods: int = 7,
                   b_periods: int = 12) -> None:
    first, second = analysis.segments
    assert (first.run, second.run) == (0, 1)
    assert first.parameters['stiffness'] == 0.26 and second.parameters['stiffness'] == 0.052
    # Each run its own periods, at its own exact mean: nothing of the other run in them.
    assert len(first.periods) == a_periods and len(second.periods) == b_periods
    assert all(p.mean_thrust == pytest.approx(1.5, rel=1e-12) for p in first.periods)
    assert all(p.mean_thrust == pytest.approx(0.7, rel=1e-12) for p in second.periods)
    assert first.mean_thrust == pytest.approx(1.5) and second.mean_thrust == pytest.approx(0.7)
    # A killed run's segment ends at its last message; the next starts again from 0.
    assert (first.t_start, first.t_end) == (0.0, pytest.approx(a_end, abs=1e-9))
    assert (second.t_start, second.t_end) == (0.0, pytest.approx(12.0, abs=1e-9))
    assert analysis.several_runs and len(analysis.runs) == 2
    assert [r.segments for r in analysis.runs] == [[0], [1]]
    if ids:
        assert (first.run_id, second.run_id) == (A['run_id'], B['run_id'])
        assert analysis.runs[1].started == B['run_started']
    else:
        assert first.run_id is second.run_id is None
    table = analysis.table()
    assert 'runs: 2 runs of the simulator' in table
    assert 'segment 1 starts run 1: the simulator was started again' in table
    assert 'reset' not in table
    rows = [line.split() for line in table.splitlines() if line.startswith(('  0  ', '  1  '))]
    assert [row[:2] for row in rows] == [['0', '0'], ['1', '1']]
    document = json.loads(analysis.to_json())
    assert document['several_runs'] is True
    assert [r['run_id'] for r in document['runs']] == (
        [A['run_id'], B['run_id']] if ids else [None, None])
    assert [s['run'] for s in document['segments']] == [0, 1]
    csv_rows = list(csv.DictReader(io.StringIO(analysis.to_csv())))
    assert [r['run'] for r in csv_rows] == ['0', '1']


@pytest.mark.parametrize('ids', [True, False], ids=['run-ids', 'no-run-ids'])
@pytest.mark.parametrize('until', [None, 7.3], ids=['stopped', 'killed'])
@pytest.mark.parametrize('samples', [False, True], ids=['table', 'samples'])
def test_a_restart_gives_each_run_its_own_labelled_segments(tmp_path, ids, until, samples):
    first = run(A, 8 if until else 7, 1.5, ids=ids, until=until)
    bag = write_bag(tmp_path / 'bag', restart(first, run(B, 12, 0.7, ids=ids)))
    analysis = analyze(bag, samples=samples)
    # Killed in the middle of its eighth period: seven complete ones, and the segment ends
    # at the last message read (with the samples: joint_states at 7.3 s).
    a_end = 7.0 if until is None or not samples else until
    check_two_runs(analysis, ids=ids, a_end=a_end)
    assert not analysis.warnings
    # With ids the new set says it; without, the data's stamps going back (both sets are
    # stamped 0).
    assert analysis.runs[1].begins.startswith(
        f'a new run_id appeared on {SET}' if ids else 'the stamps of /')


def test_theta_crossings_alone_are_cut_at_the_restart_too(tmp_path):
    first = run(A, 8, 1.5, until=7.3)
    bag = write_bag(tmp_path / 'bag', restart(first, run(B, 12, 0.7)))
    analysis = analyze(bag, periods='joint')
    first, second = analysis.segments
    assert (first.run, second.run) == (0, 1)
    assert first.parameters['stiffness'] == 0.26 and second.parameters['stiffness'] == 0.052
    assert all(p.mean_thrust == pytest.approx(1.5, rel=1e-9) for p in first.periods)
    assert all(p.mean_thrust == pytest.approx(0.7, rel=1e-9) for p in second.periods)
    assert first.t_end == pytest.approx(7.3)


def test_a_reset_with_the_same_run_id_stays_in_the_run(tmp_path):
    messages = run(A, 10, 1.5, changes=((4.0, {}),))
    analysis = analyze(write_bag(tmp_path / 'bag', messages))
    assert not analysis.several_runs and [s.run for s in analysis.segments] == [0, 0]
    assert [s.t_start for s in analysis.segments] == [0.0, 4.0]
    table = analysis.table()
    assert 'runs:' not in table and f'run: id {A["run_id"]}, started' in table
    assert json.loads(analysis.to_json())['several_runs'] is False


def test_an_old_run_with_a_change_is_split_where_the_sets_stamps_go_back(tmp_path):
    # No run ids: A's last set is stamped 3 s, B's first 0 s: the set itself shows the restart
    # (and B's data going back then starts no third run).
    first = run(A, 7, 1.5, ids=False, changes=((3.0, {'stiffness': 0.26}),))
    bag = write_bag(tmp_path / 'bag', restart(first, run(B, 12, 0.7, ids=False)))
    analysis = analyze(bag)
    assert len(analysis.runs) == 2
    assert analysis.runs[1].begins.startswith(f'the stamps of {SET} went back from 3 s')
    assert [s.parameters['stiffness'] for s in analysis.segments] == [0.26, 0.26, 0.052]
    assert [s.run for s in analysis.segments] == [0, 0, 1]


def test_a_late_set_of_the_new_run_labels_it(tmp_path):
    # B's latched set received after its first 1.5 s of data (a recorder that matched it
    # late): B's data going back starts the run, and the set, with B's id, labels it.
    for ids in (True, False):
        messages = restart(run(A, 7, 1.5, ids=ids), run(B, 12, 0.7, ids=ids, late=1.5))
        analysis = analyze(write_bag(tmp_path / f'bag{ids}', messages))
        check_two_runs(analysis, ids=ids, a_end=7.0)


def test_runs_told_apart_by_parameter_events_alone(tmp_path):
    # No ~/parameters at all: each sim's declaration on /parameter_events labels its run.
    bag = write_bag(tmp_path / 'bag', restart(run(A, 8, 1.5, events=True, until=7.3),
                                              run(B, 12, 0.7, events=True)))
    analysis = analyze(bag)
    assert 'parameter events' in analysis.parameters_source
    # Without ~/parameters no set marks the start as a period's: the first begins at 1 s.
    check_two_runs(analysis, ids=False, a_end=7.3, a_periods=6, b_periods=11)


def test_a_run_without_a_period_is_said_so(tmp_path):
    # A sim killed 0.5 s after its start, then the next: no segment for the first run.
    bag = write_bag(tmp_path / 'bag', restart(run(A, 1, 1.5, until=0.5), run(B, 12, 0.7)))
    analysis = analyze(bag)
    (segment,) = analysis.segments
    assert segment.run == 1 and segment.parameters['stiffness'] == 0.052
    assert analysis.runs[0].segments == [] and analysis.several_runs
    assert any(w.startswith('run 0 (id 0123456789abcdef') and w.endswith('no segment')
               for w in analysis.warnings)
    assert 'segments none' in analysis.table()


def test_figures_and_report_of_several_runs(tmp_path):
    from flapper_ros.analysis import report
    from flapper_ros.analysis.convergence import convergence

    bag = write_bag(tmp_path / 'bag', restart(run(A, 8, 1.5, until=7.3), run(B, 12, 0.7)))
    analysis = analyze(bag, samples=True)
    # Two runs that differ in stiffness alone are no stiffness search: two clocks.
    assert convergence(analysis) is None
    pngs = report.figures(analysis)
    assert sorted(pngs) == ['overview.png', 'segment_0.png', 'segment_1.png']
    # The overview draws the second run after the first: from A's end (7.3 s) on.
    assert report._shifts(analysis) == {0: 0.0, 1: pytest.approx(7.3)}
    page = report.html_report(analysis, pngs)
    assert '<th>run</th>' in page and 'runs: 2 runs of the simulator' in page


def test_two_sims_at_once_are_a_warning(tmp_path):
    # The same run id again after the stamps went back (two sims of one name publishing at
    # once, or a bag out of order): kept apart, and said.
    messages = restart(run(A, 7, 1.5), run(A, 12, 0.7, late=1.5))
    analysis = analyze(write_bag(tmp_path / 'bag', messages))
    assert [r.run_id for r in analysis.runs] == [A['run_id']] * 2
    assert [s.run for s in analysis.segments] == [0, 1]
    assert any('has the id of run 0' in w for w in analysis.warnings)
