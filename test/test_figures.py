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
``flapper figures --quick``: every file written, and its numbers against the paper's.

The links figure (chains of N links) against the filament theory and the rigid-chain limit.
"""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys

from flapper_ros.cli.figures import main
from flapper_ros.cli.main import main as flapper
from flapper_ros.core import asymptotics, filament, jit
from flapper_ros.studies.figure_data import Sizes, theta_from_rest
from flapper_ros.studies.figures import curve_optimum, links_data, read_csv, ridge, SHAPES
import numpy as np
import pytest

FIGURES = ('fig2_viscous', 'fig3_granular', 'fig4_theta', 'fig5_large_b', 'fig6_map',
           'fig7_waveforms')
TABLES = ('fig2_viscous', 'fig3a_granular_K', 'fig3b_granular_b', 'fig3a_insets_theta',
          'fig4_theta', 'fig5_large_b', 'fig6_map', 'fig6_ridge', 'fig7_waveforms',
          'key_numbers')


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp('figures')
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = flapper(['figures', '--out', str(out), '--quick', '--no-progress'])
    assert status == 0
    return out, printed.getvalue()


@pytest.fixture(scope='module')
def keys(run):
    return {r['name']: r['value'] for r in read_csv(run[0] / 'key_numbers.csv')}


def test_every_figure_and_table_is_written(run):
    out, printed = run
    for name in FIGURES:
        data = (out / f'{name}.png').read_bytes()
        assert data.startswith(b'\x89PNG\r\n\x1a\n') and len(data) > 20_000, name
    for name in TABLES:
        assert len(read_csv(out / f'{name}.csv')) > 1, name
    assert 'granular b=1 max F' in printed and '(paper: ~0.85)' in printed
    assert f'figures written to {out}/' in printed


def test_granular_maximum_at_b_1(run, keys):
    # Paper, sec. III B: 'maximum ... when K_g ~ 1.3 with F ~ 0.85'.  Located by the figure
    # run (to xatol 1e-3 in log K, rtol 1e-6), it is K_g = 1.333, F = 0.8543; a sampled
    # maximum on the --quick grid would be off by the grid step.
    assert keys['granular b=1 optimum K_g'] == pytest.approx(1.333, abs=0.01)
    assert keys['granular b=1 max F'] == pytest.approx(0.8543, abs=5e-4)
    table = read_csv(run[0] / 'fig3a_granular_K.csv')
    f = {r['K_g']: r['F'] for r in table}
    assert f[min(f)] < f[1.3] > f[max(f)]  # non-monotonic in K_g
    assert max(f.values()) <= keys['granular b=1 max F'] + 1e-6


def test_steady_limit_numbers(keys):
    # Sec. IV B: F_max ~ 1.427, Theta_opt ~ 64 deg, K_opt ~ 0.91, from the closed forms.
    assert keys['steady limit F_max'] == pytest.approx(1.4271, abs=1e-4)
    assert keys['steady limit Theta_opt [deg]'] == pytest.approx(63.97, abs=0.01)
    assert keys['steady limit K_opt'] == pytest.approx(0.9078, abs=1e-4)


def test_viscous_asymptotes_within_1_percent(run):
    # Sec. III A: the numerical F matches the large-K_v asymptote (error O(K_v^-3)) at
    # K_v = 10 and the small-K_v one (error O(K_v^2)) at K_v = 0.01, within 1 %.
    rows = {r['K_v']: r for r in read_csv(run[0] / 'fig2_viscous.csv')}
    assert rows[10.0]['F_numerical'] == pytest.approx(rows[10.0]['F_large_K'], rel=0.01)
    assert rows[0.01]['F_numerical'] == pytest.approx(rows[0.01]['F_small_K'], rel=0.01)


def test_theta_insets_smooth_at_soft_springs_square_at_stiff(keys, run):
    # Fraction of the period with |theta| within 5 % of its maximum: a sinusoid has
    # 2 acos(0.95) / pi = 0.20, a square wave 1.
    assert keys['theta plateau fraction K_g=0.1'] < 0.3
    assert keys['theta plateau fraction K_g=10'] > 0.75
    insets = read_csv(run[0] / 'fig3a_insets_theta.csv')
    stiff = np.array([r['theta'] for r in insets if r['K_g'] == 10.0])
    # The plateau, most of the period, is the stationary angle of the steady limit: the
    # spring against the medium with the rod translating.
    assert np.median(np.abs(stiff)) == pytest.approx(asymptotics.steady_angle(10.0),
                                                     rel=1e-6)


def test_theta_time_series_against_leading_order(run, keys):
    # Fig. 4, theta(0) = 0, second period: the granular plateau is theta1/K_g up to the
    # O(K_g^-3) correction theta3 (0.4 % at K_g = 10); viscous theta follows theta1/K_v up to
    # theta2/K_v^2 = b/(6 K_v^2) = 0.0017 (3 % of theta1/K_v = 0.05).
    theta1, theta3 = (asymptotics.granular_large_k_theta1(0.0),
                      asymptotics.granular_large_k_theta3(0.0))
    expected = 1.0 + theta3 / (theta1 * 100.0)
    assert keys['granular K=10 plateau theta / theta1'] == pytest.approx(expected, abs=2e-3)
    assert keys['viscous K=10 max|theta - theta1/K|'] < 1.1 / 600.0
    rows = read_csv(run[0] / 'fig4_theta.csv')
    assert {r['medium'] for r in rows} == {'granular', 'viscous'}
    assert all(r['theta_numerical'] == 0.0 for r in rows if r['t'] == 0.0)


def test_fig4_steps_resolve_theta_to_a_tenth_of_a_pixel():
    # Full size draws theta(t) at Sizes' steps a period: within 1e-4 rad of four times as
    # many (the figure's axis spans 0.42 rad in about 400 px: 0.1 px).
    steps = Sizes.of(False).theta_steps
    for medium in ('granular', 'viscous'):
        t, theta = theta_from_rest(medium, 1.0, 10.0, 2.0, steps)
        t_fine, theta_fine = theta_from_rest(medium, 1.0, 10.0, 2.0, 4 * steps)
        assert t == pytest.approx(t_fine[::4], abs=1e-9)
        assert np.max(np.abs(theta - theta_fine[::4])) < 1e-4


def test_b_10_lies_below_but_close_to_the_steady_limit(run):
    # Sec. IV B / fig. 5: numerical b = 10 below the b >> 1 limit over K_g in [0.3, 10], and
    # 'already yields close-to-maximum propulsive performance'; at large K_g both approach
    # the large-K_g asymptote F1/K_g (eq. 4.2).
    rows = read_csv(run[0] / 'fig5_large_b.csv')
    middle = [r for r in rows if 0.3 <= r['K_g'] <= 10.0]
    assert middle and all(0.8 < r['F_numerical'] / r['F_steady'] < 1.0 for r in middle)
    stiff = max(rows, key=lambda r: r['K_g'])
    assert stiff['F_numerical'] == pytest.approx(stiff['F_large_K'], rel=0.1)


def test_thrust_grows_with_amplitude_and_levels_off(run):
    # Fig. 3b: 'the propulsive force increases with the actuation amplitude monotonically
    # and levels off'; here from b = 0.1 (below it F changes sign, a tiny negative thrust
    # at b -> 0) up to b = 10, short of each K_g's steady limit.
    rows = read_csv(run[0] / 'fig3b_granular_b.csv')
    for k in {r['K_g'] for r in rows}:
        f = [r['F'] for r in sorted(rows, key=lambda r: r['b']) if r['K_g'] == k
             and r['b'] >= 0.1]
        assert all(a < b for a, b in zip(f, f[1:])), k
        assert f[-1] < asymptotics.steady_thrust(k)


def test_map_ridge_tends_to_the_steady_optimum(run, keys):
    ridge_rows = read_csv(run[0] / 'fig6_ridge.csv')
    b = np.array([r['b'] for r in ridge_rows])
    k = np.array([r['K_g_optimum'] for r in ridge_rows])
    f = np.array([r['F_optimum'] for r in ridge_rows])
    at_1 = int(np.argmin(np.abs(np.log(b))))
    # The --quick map's b nearest 1 is 1.58 (16 points over 0.1..100), and the ridge falls
    # with b: so below the paper's 1.3 but above K_opt.
    assert asymptotics.steady_optimum_stiffness() < k[at_1] < 1.5
    assert k[-1] == pytest.approx(asymptotics.steady_optimum_stiffness(), rel=0.03)
    assert np.all(np.diff(f[b >= 1.0]) > 0.0) and f[-1] < asymptotics.steady_max_thrust()
    assert keys['map ridge F*(b) / F_max at largest b'] > 0.95


def test_ridge_finds_a_parabola_vertex_between_grid_points():
    k = np.geomspace(0.1, 10.0, 21)
    f = 1.0 - (np.log(k) - math.log(1.3)) ** 2
    k_star, f_star = ridge(np.array([1.0]), k, f[None, :])
    assert k_star[0] == pytest.approx(1.3, rel=1e-9) and f_star[0] == pytest.approx(1.0)


def test_bad_workers_is_one_line_error(capsys):
    assert main(['--workers', '0']) == 2
    assert capsys.readouterr().err == 'flapper figures: error: --workers must be >= 1, got 0\n'


def test_waveform_figure_against_direct_integration(run, keys):
    # Fig. 7 comes from the stroke method; the core's time integration with each waveform's
    # velocity must give the same thrust, and the best shape must beat every curve drawn.
    from flapper_ros.core.thrust import mean_thrust
    from flapper_ros.core.waveform import Waveform

    table = read_csv(run[0] / 'fig7_waveforms.csv')
    for row in (table[0], table[len(table) // 2], table[-1]):
        for name, wave in (('sine', Waveform()), ('triangle', Waveform('triangle')),
                           ('tanh:8', Waveform('tanh', 8.0))):
            direct = mean_thrust('granular', 1.0, row['K_g'], rtol=1e-6, waveform=wave)
            assert row[f'F_{name}'] == pytest.approx(direct.mean_thrust, rel=1e-3), name
    for row in table:
        drawn = [v for k, v in row.items() if k.startswith('F_') and k not in ('F_best',
                                                                               'F_square')]
        assert row['F_best'] >= max(drawn) - 1e-9
        # The square wave bounds the tanh family, which tends to it as S grows.
        assert row['F_square'] > row['F_best']
    assert keys['waveform sine: max F (b=1)'] == pytest.approx(0.854, abs=2e-3)


def test_waveform_figure_says_when_the_best_shape_is_the_range_end(run):
    # F(S) still rises at the largest S computed: that is a bound, not an optimum, and the
    # table says which rows it is for.
    table = read_csv(run[0] / 'fig7_waveforms.csv')
    for row in table:
        assert row['best_at_range_end'] == int(row['best_tanh_shape'] == SHAPES[-1])
    assert any(row['best_at_range_end'] for row in table)


def test_waveform_curves_resolve_their_peaks(run):
    # Around the peaks the K_g grid is three times denser than elsewhere: no curve's maximum
    # is a corner between two points far apart.
    table = read_csv(run[0] / 'fig7_waveforms.csv')
    k = np.array([r['K_g'] for r in table])
    for name in ('sine', 'triangle', 'tanh:50'):
        f = np.array([r[f'F_{name}'] for r in table])
        j = int(np.argmax(f))
        assert 0 < j < len(f) - 1
        steps = np.diff(np.log10(k[j - 1:j + 2]))
        assert steps.max() < 0.5 * np.diff(np.log10(k[:2]))[0] + 1e-12, name


# --- the links figure: chains of N links against one spring ---------------------------------

def test_chain_tends_to_the_filament_theory_at_small_amplitude():
    # Viscous, b = 0.1 (the linear theory's regime): the uniform chain's first spring is N K,
    # so it tends to the clamped filament, with an error O(1/N) (the chain's discrete bending:
    # at large K exactly (1 + 1/N)^2 - 1).
    table = links_data([0.1, 1.0], (10, 20, 40), media=('viscous',), workers=1)
    small = {(r['links'], r['K']): r for r in table if r['b'] == 0.1}
    assert {r['status'] for r in table} == {'ok'}
    for k in (0.1, 1.0):
        errors = [abs(small[n, k]['F'] / filament.linear_thrust(0.1, k) - 1.0)
                  for n in (10, 20, 40)]
        assert errors[2] < 0.06, k
        if k == 1.0:  # away from the sign change of the error near the optimum
            assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.15)
            assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.15)
        assert small[40, k]['F_filament'] == filament.linear_thrust(0.1, k)


def test_every_chain_tends_to_its_rigid_limit_at_large_stiffness():
    table = links_data([30.0, 300.0], (1, 2, 3), small_b=None, workers=2)
    ratio = {(r['medium'], r['links'], r['K']): r['F'] / r['F_rigid'] for r in table}
    for n in (1, 2, 3):
        # Viscous: the limit's error is O(K^-2), so 10x the K is 1/100 of it.
        stiff, stiffer = (1.0 - ratio['viscous', n, k] for k in (30.0, 300.0))
        assert 0.0 < stiff < 1e-3 and stiff / stiffer == pytest.approx(100.0, rel=0.3)
        # Granular: from below and slowly (the turning points take a share of the stroke
        # that falls more slowly than 1/K).
        stiff, stiffer = (1.0 - ratio['granular', n, k] for k in (30.0, 300.0))
        assert 0.0 < stiffer < stiff < 0.1 and stiffer < 0.03
    # The limit itself: c_N times one link's, c_N = (1/N) sum_j (1 - j/N)^3.
    rigid = {(r['medium'], r['links']): r['F_rigid'] for r in table if r['K'] == 30.0}
    for medium in ('granular', 'viscous'):
        assert rigid[medium, 2] / rigid[medium, 1] == pytest.approx((1 + 1 / 8) / 2)
    assert rigid['viscous', 1] == asymptotics.viscous_large_k_thrust(1.0, 30.0)
    assert rigid['granular', 1] == asymptotics.granular_large_k_f1() / 30.0


def test_links_figure_is_drawn_with_its_numbers(tmp_path, capsys):
    status = flapper(['figures', 'links', '--quick', '--links', '1', '2', '--out',
                      str(tmp_path), '--no-progress', '--time-limit', '2'])
    assert status == 0
    data = (tmp_path / 'links.png').read_bytes()
    assert data.startswith(b'\x89PNG\r\n\x1a\n') and len(data) > 20_000
    table = read_csv(tmp_path / 'links.csv')
    keys = {r['name']: r['value'] for r in read_csv(tmp_path / 'links_key_numbers.csv')}
    assert not (tmp_path / 'key_numbers.csv').exists()  # the paper's figures were not made
    # One link is the paper's flapper: its F(K) peaks near K_g = 1.3 (a coarse grid here).
    assert 0.9 < keys['links granular N=1 optimum K'] < 1.8
    assert keys['links granular N=1 max F'] == pytest.approx(0.85, abs=0.06)
    k_f, f_f = keys['links viscous filament optimum K'], keys['links viscous filament max F']
    assert filament.linear_thrust(1.0, k_f) == pytest.approx(f_f, rel=1e-12)
    for factor in (0.9, 1.1):
        assert filament.linear_thrust(1.0, k_f * factor) < f_f
    failed = [r for r in table if r['status'] != 'ok']
    assert keys['links granular points without a result'] == len(failed)
    assert all(math.isnan(r['F']) for r in failed)
    err = capsys.readouterr().err
    assert err.count('has no result, left as a gap') == len(failed)
    # Each peak is resolved by points three times denser than the grid, so the optimum
    # located (a parabola through the best three) lies on the drawn line, within 2 %; on the
    # grid alone (half a decade here) it stood 5 to 8 % above it.
    for medium in ('granular', 'viscous'):
        for n in (1, 2):
            curve = sorted((r for r in table if (r['medium'], r['links'], r['b']) ==
                            (medium, n, 1.0)), key=lambda r: r['K'])
            k = np.array([r['K'] for r in curve])
            f = np.array([r['F'] for r in curve])
            k_star, f_star, located = curve_optimum(k, f)
            if not located:
                continue
            j = int(np.nanargmax(f))
            assert np.diff(np.log10(k[j - 1:j + 2])).max() < 0.5 / 3 + 1e-9, (medium, n)
            drawn = np.interp(math.log(k_star), np.log(k), f)
            assert abs(f_star / drawn - 1.0) < 0.02, (medium, n)


@pytest.mark.skipif(not jit.ENABLED, reason='numba is not installed or FLAPPER_NO_JIT is set')
def test_the_links_figure_loads_the_chain_kernels_before_its_pool_forks():
    # Loaded (on a cold cache: compiled, half a minute) in each worker instead, they counted
    # against a point's CPU time limit: a fresh install's first points of N = 20 were gaps.
    script = ('from flapper_ros.core import jit\n'
              'from flapper_ros.core.chain import kernels\n'
              'from flapper_ros.studies import figures\n'
              'names = ("chain_radau", "chain_solve")\n'
              'before = [jit.compiled(getattr(kernels, n)) for n in names]\n'
              "figures._preload(('links',))\n"
              'print(before, [jit.compiled(getattr(kernels, n)) for n in names])\n')
    done = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=600, check=True)
    assert done.stdout.split('\n')[-2] == '[False, False] [True, True]', done.stdout


def test_curve_optimum_takes_a_parabola_or_the_point_beside_a_gap():
    k = np.geomspace(0.1, 10.0, 21)
    f = 1.0 - (np.log(k) - math.log(1.3)) ** 2
    assert curve_optimum(k, f)[:2] == pytest.approx((1.3, 1.0))
    j = int(np.argmax(f))
    f[j + 1] = math.nan
    assert curve_optimum(k, f) == (k[j], f[j], False)
    assert curve_optimum(k, np.full(21, math.nan))[2] is False


def test_bad_figure_name_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(['maps'])
    assert exit_info.value.code == 2
    assert "invalid choice: 'maps'" in capsys.readouterr().err


# --- each PNG shows its CSV's numbers; the faster paths give today's numbers -----------------

def _drawn(name, out, keys):
    """Return the figure ``name`` drawn from the CSV files in ``out``, and its lines."""
    from flapper_ros.studies import figure_plots
    from matplotlib.axes import Axes

    fig = figure_plots.figure(name, out, keys)
    lines = [line for ax in fig.findobj(Axes)  # insets too; the legends' samples not
             for line in ax.get_lines() if len(line.get_xdata())]
    return fig, lines


def _numbers(out, name, keys):
    from flapper_ros.studies.figure_plots import DRAWINGS

    values = {0.0, 1.0}  # axhline/axvline span the axes: 0 to 1
    for table in DRAWINGS[name][1]:
        for row in read_csv(out / f'{table}.csv'):
            values.update(v for v in row.values() if isinstance(v, float))
    return values | set(keys.values())


@pytest.mark.parametrize('name', FIGURES)
def test_every_point_drawn_is_a_number_of_the_figures_csv(run, keys, name):
    # A PNG is drawn from its CSV files as read back (figure_plots.figure): every abscissa
    # of every line and marker is one of their numbers, or a key number.
    from matplotlib import pyplot

    out = run[0]
    fig, lines = _drawn(name, out, keys)
    numbers = _numbers(out, name, keys)
    assert len(lines) >= 3
    for line in lines:
        if str(line.get_label()).startswith('paper'):
            continue  # the paper's value, given in the legend
        x = np.asarray(line.get_xdata(), dtype=float)
        assert set(x[np.isfinite(x)].tolist()) <= numbers, (name, line.get_label())
    pyplot.close(fig)


def test_curves_and_optima_drawn_are_the_csvs(run, keys):
    from matplotlib import pyplot

    out = run[0]
    # Fig. 3a: the curve is the table, the located maximum the key number.
    fig, lines = _drawn('fig3_granular', out, keys)
    table = read_csv(out / 'fig3a_granular_K.csv')
    curve = next(line for line in lines if str(line.get_label()).startswith('numerical'))
    assert curve.get_xdata().tolist() == [r['K_g'] for r in table]
    assert curve.get_ydata().tolist() == [r['F'] for r in table]
    points = {tuple(line.get_xydata()[0]) for line in lines if len(line.get_xdata()) == 1}
    assert (keys['granular b=1 optimum K_g'], keys['granular b=1 max F']) in points
    pyplot.close(fig)
    # Fig. 7a: a star at each located optimum, on its drawn curve: a parabola's vertex
    # stands above the chord by about h^2 |F''| / 8, up to 6e-3 of F on the --quick grid
    # (12 points per decade at the peaks; the full size has 24, a quarter of that).
    fig, lines = _drawn('fig7_waveforms', out, keys)
    optima = read_csv(out / 'fig7_optima.csv')
    rows = read_csv(out / 'fig7_waveforms.csv')
    k = np.array([r['K_g'] for r in rows])
    stars = {tuple(line.get_xydata()[0]) for line in lines if line.get_marker() == '*'}
    for optimum in optima:
        assert optimum['located'] == 1
        star = (optimum['K_g_optimum'], optimum['F_optimum'])
        assert star in stars
        f = np.array([r[f"F_{optimum['waveform']}"] for r in rows])
        drawn = np.interp(math.log(star[0]), np.log(k), f)
        assert 0.0 <= star[1] / drawn - 1.0 < 1e-2, optimum['waveform']
        assert star[1] >= f.max()
    pyplot.close(fig)
    # Fig. 6: the ridge drawn is fig6_ridge.csv.
    fig, lines = _drawn('fig6_map', out, keys)
    ridge_rows = read_csv(out / 'fig6_ridge.csv')
    drawn = next(line for line in lines if 'ridge' in str(line.get_label()))
    assert drawn.get_ydata().tolist() == [r['K_g_optimum'] for r in ridge_rows]
    pyplot.close(fig)


def test_every_table_states_its_accuracy(run):
    # The rtol asked of each F is in its table (--quick: 1e-3 throughout).
    for name in ('fig2_viscous', 'fig3a_granular_K', 'fig3b_granular_b', 'fig5_large_b',
                 'fig6_map', 'fig7_waveforms'):
        assert {r['rtol'] for r in read_csv(run[0] / f'{name}.csv')} == {1e-3}, name


def test_waveforms_share_the_orbit_start_with_todays_numbers():
    # waveform_thrusts finds each table's orbit start once for all the waveforms; each
    # waveform on its own (stroke_thrust, the start found for it) gives the same F.
    from flapper_ros.core.stroke import stroke_thrust, waveform_thrusts
    from flapper_ros.core.waveform import Waveform

    waves = [Waveform(), Waveform('triangle'), Waveform('tanh', 8.0)]
    for k in (0.1, 1.3, 10.0):
        together = waveform_thrusts(k, 1.0, waves, rtol=1e-6)
        for wave, f in zip(waves, together):
            alone = stroke_thrust(k, [1.0], rtol=1e-6, waveform=wave)[0].mean_thrust
            assert f == pytest.approx(alone, rel=2e-6), (k, str(wave))


def test_links_rtol_is_within_its_stated_accuracy():
    # The links figure computes at rtol 1e-3 (0.4 px, Sizes); against 1e-5 its chains are
    # within that, and the error estimate the CSV holds bounds the difference.
    from flapper_ros.studies.figure_data import Sizes

    rtol = Sizes.of(False).links_rtol
    k_grid = [0.3, 3.0]
    # No CPU time limit: on a loaded machine a point's CPU time grows, and this is about F.
    rough = links_data(k_grid, (2, 5), small_b=None, rtol=rtol, workers=2, time_limit=None)
    fine = {(r['medium'], r['links'], r['K']): r['F'] for r in
            links_data(k_grid, (2, 5), small_b=None, rtol=1e-5, workers=2, time_limit=None)}
    for r in rough:
        if r['K'] not in k_grid:  # the points around each peak depend on the F found
            continue
        exact = fine[r['medium'], r['links'], r['K']]
        assert abs(r['F'] - exact) <= rtol * abs(exact), r
        assert abs(r['F'] - exact) <= 2.0 * r['error'] + 1e-5 * abs(exact), r


def test_links_on_a_pool_refine_each_dear_curve_as_its_points_come_in():
    # On an executor the dear curves (granular, N > 2) and the rest are swept side by side,
    # each curve's peak refined as soon as its own points are in: the rows are the same, in
    # the same order, as one sweep after another in this process.
    from flapper_ros.system.pool import process_pool

    args = ([0.5, 1.0, 2.0], (1, 5))
    kwargs = {'small_b': None, 'rtol': 1e-3, 'time_limit': None, 'dense': [0.7]}
    alone = links_data(*args, workers=1, **kwargs)
    pool = process_pool(2)
    try:
        pooled = links_data(*args, executor=pool, **kwargs)
    finally:
        pool.shutdown(wait=True)
    assert len(alone) > 3 * 5  # both media, both N, the peaks' points
    assert [(r['medium'], r['links'], r['b'], r['K']) for r in pooled] == [
        (r['medium'], r['links'], r['b'], r['K']) for r in alone]
    assert [r['F'] for r in pooled] == [r['F'] for r in alone]
