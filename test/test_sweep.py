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

"""Sweeps: the grid, the stroke method against the core, pools and executors, resuming."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import csv
import math
import subprocess
import sys
import textwrap

from flapper_ros.cli.options import values
from flapper_ros.cli.sweep import main
from flapper_ros.core import asymptotics
from flapper_ros.core.dynamics import SolverError
from flapper_ros.core.parameters import MAX_LINKS
from flapper_ros.core.stroke import stroke_thrust
from flapper_ros.core.thrust import mean_thrust
from flapper_ros.studies import sweep as sweep_module
from flapper_ros.studies.sweep import COLUMNS, grid, plan, Point, sweep
import numpy as np
import pytest

J_MAX = 0.5 * (1.0 + 1.82 * math.cos(math.radians(13.8)))
FLOOR = 1e-3 * J_MAX  # mean_thrust's: rtol is relative to max(|F|, FLOOR)


def test_grid_is_the_product_without_repeats_or_foreign_coefficients():
    points = grid(['granular', 'viscous'], [0.5, 1.0], [1.0, 2.0, 2.0], ratio=[1.82, 2.0],
                  drag_ratio=[2.0, 3.0])
    granular = [p for p in points if p.medium == 'granular']
    viscous = [p for p in points if p.medium == 'viscous']
    assert len(granular) == 2 * 2 * 2 and len(viscous) == 2 * 2 * 2
    assert all(p.drag_ratio is None for p in granular)
    assert all(p.ratio is None and p.gamma0 is None for p in viscous)
    assert Point('granular', 1, 2).ratio == 1.82
    assert Point('granular', 1, 2).b == 1.0 and isinstance(Point('granular', 1, 2).b, float)


@pytest.mark.parametrize('kwargs, name', [
    ({'K': -1.0}, 'K'), ({'K': math.nan}, 'K'), ({'b': math.inf}, 'b'),
    ({'medium': 'sand'}, 'medium'), ({'gamma0': 2.0}, 'gamma0'), ({'ratio': -1.0}, 'ratio'),
    ({'medium': 'viscous', 'drag_ratio': 0.0}, 'drag_ratio'),
])
def test_bad_points_raise_value_error_naming_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        grid(**kwargs)


def test_bad_sweep_arguments_raise_before_computing(tmp_path):
    points = grid('granular', 1.0, 1.0)
    with pytest.raises(ValueError, match='rtol'):
        sweep(points, rtol=0.0)
    with pytest.raises(ValueError, match='workers'):
        sweep(points, workers=0)
    with pytest.raises(ValueError, match='method'):
        sweep(points, method='fast')
    with pytest.raises(ValueError, match='stroke applies to granular'):
        sweep(grid('viscous', 1.0, 1.0), method='stroke')
    with pytest.raises(ValueError, match='.csv or .parquet'):
        sweep(points, output=tmp_path / 'out.txt')


# --- the stroke method -------------------------------------------------------------------

@pytest.fixture(scope='module')
def references():
    # The core at rtol 1e-7: its own error is then far below the tolerance below.
    cases = [(b, k) for k in (0.1, 1.3, 10.0) for b in (0.05, 1.0, 10.0)]
    return {case: mean_thrust('granular', *case, rtol=1e-7) for case in cases}


def test_stroke_method_agrees_with_the_core(references):
    # Asked for rtol 1e-5, the stroke tables must land within 1e-5 of the core's F, relative
    # to max(|F|, 1e-3 J_max) as mean_thrust defines rtol.  Its doubling test is
    # conservative (it converges like n^-4), so the real agreement is usually ~1e-7.
    for k in (0.1, 1.3, 10.0):
        bs = [b for b, kk in references if kk == k]
        states = stroke_thrust(k, bs, rtol=1e-5)
        for b, state in zip(bs, states):
            ref = references[(b, k)]
            scale = max(abs(ref.mean_thrust), FLOOR)
            assert abs(state.mean_thrust - ref.mean_thrust) <= 1e-5 * scale, (b, k)
            assert state.error <= 1e-5 * max(abs(state.mean_thrust), FLOOR)
            # The orbit's angle at the turning point: both come from the same torque
            # balance, so they agree to the accuracy of the two integrations.
            assert state.theta_amplitude == pytest.approx(ref.theta_amplitude, rel=1e-4)


def test_stroke_method_symmetries_and_the_large_b_limit():
    k = 1.3
    plus, minus, zero = stroke_thrust(k, [2.0, -2.0, 0.0], rtol=1e-6)
    assert minus.mean_thrust == plus.mean_thrust  # F(-b) = F(b): the same orbit mirrored
    assert zero.mean_thrust == 0.0 and zero.theta_amplitude == 0.0
    # b >> 1 tends to the steady limit (sec. IV B) from below.  The rod spends a time
    # ~ sqrt(s/b) reorienting after each turning point (the driven end moves like b t^2/2
    # there), so the deficit falls like b^-1/2: check the limit and that rate.
    bs = [100.0, 400.0, 1600.0]
    states = stroke_thrust(k, bs, rtol=1e-6)
    steady = asymptotics.steady_thrust(k)
    deficits = [steady - s.mean_thrust for s in states]
    assert all(d > 0.0 for d in deficits)
    assert deficits[-1] < 0.02 * steady
    for wide, narrow in zip(deficits, deficits[1:]):
        assert wide / narrow == pytest.approx(2.0, rel=0.15)  # 4x the b, half the deficit
    # The orbit's amplitude tends to the stationary angle Theta.
    assert states[-1].theta_amplitude == pytest.approx(asymptotics.steady_angle(k), rel=1e-6)


def test_stroke_method_small_b_amplitude_is_sqrt2_b():
    # W(0) = -sqrt(2) for every K_g (the rod at phi = 0 turns about a point at 1/sqrt 2 of
    # its length), so a tiny stroke sweeps phi from +sqrt(2) b to -sqrt(2) b.
    state, = stroke_thrust(5.0, [1e-3], rtol=1e-6)
    assert state.theta_amplitude == pytest.approx(math.sqrt(2.0) * 1e-3, rel=1e-3)


def test_stroke_thrust_rejects_bad_arguments():
    with pytest.raises(ValueError, match='rtol'):
        stroke_thrust(1.0, [1.0], rtol=-1.0)
    with pytest.raises(ValueError, match='K'):
        stroke_thrust(0.0, [1.0])
    with pytest.raises(ValueError, match='b must be finite'):
        stroke_thrust(1.0, [math.nan])


# --- planning and running ------------------------------------------------------------------

def test_plan_groups_b_sweeps_for_the_stroke_method_and_starts_dear_tasks_first():
    points = grid('granular', [0.5, 1.0, 2.0, 4.0], [1.0]) + grid('granular', 1.0, [0.1, 20.0])
    points += grid('viscous', 1.0, [0.1, 1.0])
    tasks = plan(points, 'auto')
    strokes = [t for t in tasks if t[0] is sweep_module.stroke_task]
    assert len(strokes) == 1 and {p.b for p in strokes[0][1]} == {0.5, 1.0, 2.0, 4.0}
    cores = [t[1][0] for t in tasks if t[0] is sweep_module.core_task]
    assert {p.K for p in cores if p.medium == 'granular'} == {0.1, 20.0}
    assert cores[-1].medium == 'viscous'  # cheapest last
    assert all(t[0] is sweep_module.core_task for t in plan(points, 'core'))
    assert sum(len(t[1]) for t in plan(points, 'core', chunk=3)) == len(points)


def rows_by_point(rows):
    return {(r['medium'], r['b'], r['K']): r for r in rows}


def test_process_pool_gives_the_serial_results(tmp_path):
    points = grid('granular', [0.5, 1.0], [0.5, 2.0]) + grid('viscous', 1.0, [0.3, 3.0])
    serial = sweep(points, rtol=1e-4, method='core', workers=1, progress=False)
    pooled = sweep(points, rtol=1e-4, method='core', workers=2, progress=False)
    assert [r['mean_thrust'] for r in pooled] == [r['mean_thrust'] for r in serial]
    assert [(r['medium'], r['b'], r['K']) for r in pooled] == [
        (p.medium, p.b, p.K) for p in points]
    assert all(r['status'] == 'ok' and r['method'] == 'core' for r in pooled)


# In a process of its own: this one runs threads (xdist's), so its pools use forkserver.
FORKED_POOL = textwrap.dedent("""
    import gc
    from flapper_ros.system.pool import process_pool
    pool = process_pool(2)
    frozen = gc.get_freeze_count()
    in_worker = pool.submit(gc.get_freeze_count).result(timeout=120)
    method = pool._mp_context.get_start_method()
    pool.shutdown()
    print(method, frozen, in_worker, gc.get_freeze_count())
    """)


def test_a_forked_pool_keeps_the_heap_it_shares_frozen_until_shut_down():
    done = subprocess.run([sys.executable, '-c', FORKED_POOL], capture_output=True,
                          text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    method, frozen, in_worker, after = done.stdout.split()
    # The workers' collector leaves the inherited heap alone, and so does this process's
    # while they run; afterwards it is this process's to collect again.
    assert method == 'fork' and int(frozen) > 0, done.stdout
    assert int(in_worker) > int(frozen) // 2 and after == '0', done.stdout


class CountingExecutor(ThreadPoolExecutor):
    """Any Executor will do; this one also counts the points it was given."""

    def __init__(self):
        super().__init__(max_workers=2)
        self.points = 0

    def submit(self, fn, /, *args, **kwargs):
        self.points += len(args[0])
        return super().submit(fn, *args, **kwargs)


def test_csv_output_resumes_where_it_stopped(tmp_path):
    out = tmp_path / 'sweep.csv'
    points = grid('granular', [0.5, 1.0, 2.0], [0.5, 1.0, 2.0])
    with CountingExecutor() as executor:
        first = sweep(points, rtol=1e-3, method='core', executor=executor, output=out,
                      progress=False)
        assert executor.points == 9
    lines = out.read_text().splitlines()
    assert tuple(lines[0].split(',')) == COLUMNS and len(lines) == 10
    # A sweep killed mid-write: four rows kept, the fifth cut short.
    out.write_text('\n'.join(lines[:5]) + '\n' + lines[5][:20])
    with CountingExecutor() as executor:
        again = sweep(points, rtol=1e-3, method='core', executor=executor, output=out,
                      progress=False)
        assert executor.points == 5
    assert [r['mean_thrust'] for r in again] == [r['mean_thrust'] for r in first]
    with open(out, newline='') as f:
        assert len(list(csv.DictReader(f))) == 9
    # Another rtol is another point.
    with CountingExecutor() as executor:
        sweep(points[:2], rtol=1e-4, method='core', executor=executor, output=out,
              progress=False)
        assert executor.points == 2


def test_parquet_output_resumes_through_its_journal(tmp_path):
    pq = pytest.importorskip('pyarrow.parquet')
    out = tmp_path / 'sweep.parquet'
    points = grid('granular', [0.5, 1.0, 2.0, 4.0], 1.0)
    rows = sweep(points[:2], rtol=1e-3, output=out, workers=1, progress=False)
    assert not (tmp_path / 'sweep.parquet.partial.csv').exists()
    assert pq.read_table(out).num_rows == 2
    with CountingExecutor() as executor:
        more = sweep(points, rtol=1e-3, output=out, executor=executor, progress=False)
        assert executor.points == 2
    table = pq.read_table(out)
    assert table.column_names == list(COLUMNS) and table.num_rows == 4
    assert [r['mean_thrust'] for r in more[:2]] == [r['mean_thrust'] for r in rows]


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(monkeypatch):
    real = sweep_module.mean_thrust

    def flaky(medium, b, K, **kwargs):  # noqa: N803
        if K == 2.0:
            raise SolverError('did not converge')
        return real(medium, b, K, **kwargs)

    monkeypatch.setattr(sweep_module, 'mean_thrust', flaky)
    rows = sweep(grid('granular', 1.0, [1.0, 2.0]), rtol=1e-3, method='core', workers=1,
                 progress=False)
    assert rows[0]['status'] == 'ok'
    assert math.isnan(rows[1]['mean_thrust'])
    assert rows[1]['status'] == 'failed: SolverError: did not converge'


def test_dask_local_cluster_runs_the_same_sweep_unchanged():
    distributed = pytest.importorskip('distributed')
    points = grid('granular', [0.5, 1.0, 2.0, 4.0], [1.0]) + grid('granular', 1.0, [3.0])
    serial = sweep(points, rtol=1e-4, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        rows = sweep(points, rtol=1e-4, executor=client.get_executor(), progress=False)
    assert [r['mean_thrust'] for r in rows] == [r['mean_thrust'] for r in serial]
    assert {r['method'] for r in rows} == {'stroke', 'core'}


# --- command line --------------------------------------------------------------------------

def test_values_parse_numbers_and_ranges():
    assert values('2.5') == [2.5]
    assert values('0:1:3') == [0.0, 0.5, 1.0]
    assert values('1:100:3:log') == pytest.approx([1.0, 10.0, 100.0])
    for bad in ('1:2', 'a', '1:2:0', '0:1:3:log', '1:2:3:cubic'):
        with pytest.raises(ValueError, match='START:STOP:COUNT'):
            values(bad)


def test_cli_writes_csv_and_resumes(tmp_path, capsys):
    out = tmp_path / 'grid.csv'
    argv = ['-b', '0.5:2:4', '-K', '1', '2', '--out', str(out), '--no-progress',
            '--workers', '1']
    assert main(argv) == 0
    assert '8 points' in capsys.readouterr().out
    rows = list(csv.DictReader(open(out, newline='')))
    assert len(rows) == 8 and {r['method'] for r in rows} == {'stroke'}
    assert main(argv) == 0
    assert len(list(csv.DictReader(open(out, newline='')))) == 8


def test_cli_prints_csv_without_out_and_reports_errors_in_one_line(capsys):
    assert main(['--medium', 'viscous', '-b', '1', '-K', '10', '--no-progress']) == 0
    captured = capsys.readouterr()
    rows = list(csv.DictReader(captured.out.splitlines()))
    f = float(rows[0]['mean_thrust'])
    assert f == pytest.approx(asymptotics.viscous_large_k_thrust(1.0, 10.0), rel=0.01)
    assert main(['-b', '1', '-K', '-1', '--no-progress']) == 2
    err = capsys.readouterr().err
    assert err == 'flapper sweep: error: K must be finite and > 0, got -1.0\n'


def test_map_sized_grid_is_consistent_with_the_core_at_b_1():
    # A (b, K_g) grid through the stroke method, checked where the paper has numbers: its
    # b = 1 row peaks near K_g = 1.33 with F = 0.854.
    ks = np.geomspace(0.9, 2.0, 9)
    rows = sweep(grid('granular', [0.5, 1.0, 2.0, 5.0], ks), rtol=1e-4, workers=2,
                 progress=False)
    at_1 = [r for r in rows if r['b'] == 1.0]
    best = max(at_1, key=lambda r: r['mean_thrust'])
    assert 1.2 < best['K'] < 1.45
    assert best['mean_thrust'] == pytest.approx(0.854, abs=0.003)
    assert all(r['method'] == 'stroke' for r in rows)


# --- chains: links as an axis ----------------------------------------------------------------

def test_a_sweep_over_links_gives_the_cores_numbers(tmp_path):
    from flapper_ros.core import chain

    points = grid(['granular', 'viscous'], 1.0, [1.0, 3.0], links=[1, 2, 3])
    rows = sweep(points, rtol=1e-4, workers=2, progress=False)
    assert [(r['medium'], r['links'], r['K']) for r in rows] == [
        (p.medium, p.links, p.K) for p in points]
    for row in rows:
        if row['links'] == 1:
            direct = mean_thrust(row['medium'], 1.0, row['K'], rtol=1e-4).mean_thrust
            assert row['method'] == 'core'
        else:
            model = chain.chain_model(row['medium'], 1.0, row['K'], row['links'])
            assert row['method'] == 'chain'
            if row['status'] != 'ok':  # a known limit of the granular orbit search
                assert row['status'].startswith('failed: SolverError: ')
                with pytest.raises(SolverError):
                    chain.chain_mean_thrust(model, rtol=1e-4)
                continue
            direct = chain.chain_mean_thrust(model, rtol=1e-4).mean_thrust
            assert math.isnan(row['theta_amplitude'])
        assert row['status'] == 'ok' and row['mean_thrust'] == direct
    assert sum(r['status'] == 'ok' for r in rows) >= 10


def test_cli_sweeps_links_and_writes_them(tmp_path, capsys):
    out = tmp_path / 'chains.csv'
    assert main(['--medium', 'viscous', '-b', '1', '-K', '0.3', '--links', '1', '4',
                 '--out', str(out), '--no-progress', '--workers', '2']) == 0
    assert 'largest F' in capsys.readouterr().out
    rows = list(csv.DictReader(open(out, newline='')))
    # Rows are written as the workers finish them.
    assert sorted((r['links'], r['method']) for r in rows) == [('1', 'core'), ('4', 'chain')]
    assert main(['-b', '1', '-K', '1', '--links', '0', '--no-progress']) == 2
    assert capsys.readouterr().err == ('flapper sweep: error: links must be an integer in '
                                       f'[1, {MAX_LINKS}], got 0\n')


@pytest.mark.parametrize('kwargs, message', [
    ({'links': 2.5}, 'links must be an integer'), ({'links': 0}, 'links must be an integer in'),
    ({'links': 2, 'waveform': 'triangle'}, 'sine drive only'),
])
def test_bad_chain_points_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        grid('granular', 1.0, 1.0, **kwargs)


def test_the_stroke_method_is_for_one_link():
    with pytest.raises(ValueError, match='one link only, got a 2-link granular point'):
        plan(grid('granular', [0.5, 1.0], 1.0, links=2), 'stroke')
    tasks = plan(grid('granular', [0.5, 1.0, 2.0, 4.0], 1.0, links=[1, 2]), 'auto')
    assert {(t[0].__name__, p.links) for t in tasks for p in t[1]} == {
        ('stroke_task', 1), ('core_task', 2)}


def test_a_point_over_its_cpu_time_is_recorded_and_the_sweep_goes_on():
    import signal

    points = grid('granular', 1.0, 1.0, links=[5]) + grid('viscous', 1.0, 1.0)
    rows = sweep(points, rtol=1e-6, workers=1, progress=False, time_limit=1e-3)
    assert rows[0]['status'] == 'failed: TimeLimitError: no result within 0.001 s of CPU time'
    assert math.isnan(rows[0]['mean_thrust']) and rows[0]['method'] == 'chain'
    assert signal.getitimer(signal.ITIMER_VIRTUAL) == (0.0, 0.0)
    assert signal.getsignal(signal.SIGVTALRM) == signal.SIG_DFL
    generous = sweep(points, rtol=1e-6, workers=1, progress=False, time_limit=600.0)
    assert [r['status'] for r in generous] == ['ok', 'ok']
    with pytest.raises(ValueError, match='time_limit'):
        sweep(points, time_limit=0.0)
