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
``convergence.png`` of ``flapper analyze --plot``: when it is drawn, and what it draws.

Bags of made-up runs (synthetic_bags.py) whose segments differ in stiffness alone, at
parameters other than the defaults, so that a curve computed at the wrong ones would show;
the model's curve and optimum are checked against the core computed here independently (a
finer tolerance, scipy's bracketing Brent instead of the bounded search).  The bag of a real
optimizer run is in test_optimizer_bag.py.
"""

from __future__ import annotations

import io
import math

from flapper_ros.analysis.convergence import convergence, MARGIN
from flapper_ros.analysis.period_detector import DETAIL_PERIODS
from flapper_ros.analysis.periods import analyze
from flapper_ros.analysis.report import (convergence_figure, CUT_FACTOR, html_report,
                                         index_ranges, label_groups, segment_figure)
from flapper_ros.cli.analyze import main
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import steady_mean_thrust
from matplotlib.image import imread
import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from synthetic_bags import run_messages, Stretch, write_bag

# b = 1.5 and the triangle drive: the figure must use them, not the table's defaults.
INITIAL = {'amplitude': 0.15, 'waveform': 'triangle'}
CONFIG = FlapperConfig(**INITIAL)
SCALE = CONFIG.torque_scale
# (K_g, made-up mean thrust [N]) of each segment after the first, at K_g = 1.3.
PROBES = [(0.5, 1.2), (0.9, 1.6), (2.0, 1.7), (3.5, 1.4), (1.6, 1.65)]


def stretches(extra: dict | None = None) -> list[Stretch]:
    return [Stretch(1.0, 6, 1.0)] + [
        Stretch(1.0, 5, f, {'stiffness': k * SCALE, **(extra or {})}) for k, f in PROBES]


@pytest.fixture(scope='module')
def search_bag(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp('bags') / 'search',
                     run_messages(stretches(), initial=INITIAL))


@pytest.fixture(scope='module')
def analysis(search_bag):
    return analyze(search_bag)


def core_optimum() -> tuple[float, float]:
    found = minimize_scalar(
        lambda u: -steady_mean_thrust(CONFIG.replace(stiffness=math.exp(u) * SCALE)),
        bracket=(math.log(0.5), math.log(1.3), math.log(3.0)), tol=1e-8)
    return math.exp(found.x) * SCALE, -found.fun


def test_the_numbers_are_the_segments_and_the_cores(analysis):
    assert CONFIG.b == pytest.approx(1.5)
    search = convergence(analysis)
    assert search is not None
    segments = analysis.segments
    assert len(segments) == 1 + len(PROBES)
    # (a): each segment's span, stiffness and measured mean, in order.
    assert list(search.t_start) == [s.t_start + analysis.time_origin for s in segments]
    assert list(search.t_end) == [s.t_end + analysis.time_origin for s in segments]
    assert list(search.stiffness) == [s.parameters['stiffness'] for s in segments]
    assert list(search.mean_thrust) == pytest.approx([1.0] + [f for _, f in PROBES],
                                                     rel=1e-9)
    assert search.best == 1 + PROBES.index((2.0, 1.7))
    # (b): the core's F at the bag's b and drive, over the probes' span widened by MARGIN.
    k = search.curve_stiffness
    assert k[0] == pytest.approx(0.5 * SCALE / MARGIN) and k[-1] == pytest.approx(
        3.5 * SCALE * MARGIN)
    assert np.all(np.diff(np.log(k)) > 0.0)
    for stiffness, thrust in list(zip(k, search.curve_thrust))[::4]:
        assert thrust == pytest.approx(
            steady_mean_thrust(CONFIG.replace(stiffness=stiffness)), rel=1e-4)
    assert search.config == CONFIG  # the first segment's, at the default K_g = 1.3
    # The optimum, located by the core, and not where the sine's would be.
    k_opt, f_opt = core_optimum()
    assert search.optimum is not None
    assert search.optimum[0] == pytest.approx(k_opt, rel=1e-4)
    assert search.optimum[1] == pytest.approx(f_opt, rel=1e-8)
    sine = steady_mean_thrust(CONFIG.replace(waveform='sine', stiffness=k_opt))
    assert abs(sine / f_opt - 1.0) > 1e-3


def test_it_is_a_png_of_both_panels_written_with_the_others(search_bag, tmp_path, capsys):
    assert main([str(search_bag), '--plot', str(tmp_path / 'plots')]) == 0
    names = sorted(p.name for p in (tmp_path / 'plots').iterdir())
    assert names == ['convergence.png', 'overview.png'] + [
        f'segment_{i}.png' for i in range(1 + len(PROBES))]
    image = imread(tmp_path / 'plots' / 'convergence.png')
    assert image.ndim == 3 and image.shape[0] > 500 and image.shape[1] > 500
    # Not blank: the curves and markers make many distinct colours.
    assert len(np.unique(image.reshape(-1, image.shape[2]), axis=0)) > 50
    assert 'wrote ' + str(tmp_path / 'plots' / 'convergence.png') in capsys.readouterr().err


def test_the_figure_draws_its_numbers(analysis):
    search = convergence(analysis)
    figure = convergence_figure(search)
    top, bottom = figure.axes[:2]  # then (a)'s thrust axis and (b)'s K axis
    assert top.get_yscale() == 'log' and bottom.get_xscale() == 'log'
    curve, points = bottom.lines[0], bottom.lines[1]
    assert list(curve.get_xdata()) == list(search.curve_stiffness)
    assert list(curve.get_ydata()) == list(search.curve_thrust)
    assert list(points.get_xdata()) == list(search.stiffness)
    assert list(points.get_ydata()) == list(search.mean_thrust)
    assert any(list(line.get_xdata()) == [search.optimum[0]] for line in bottom.lines)
    buffer = io.BytesIO()
    figure.savefig(buffer, format='png')
    assert buffer.getvalue().startswith(b'\x89PNG')


@pytest.mark.parametrize('case', ['one segment', 'frequency too', 'no stiffness change'])
def test_not_drawn_unless_the_stiffness_alone_changed(tmp_path, case):
    runs = {
        'one segment': [Stretch(1.0, 8, 1.0)],
        'frequency too': stretches({'frequency': 2.0}),
        'no stiffness change': [Stretch(1.0, 6, 1.0), Stretch(2.0, 6, 1.0, {'frequency': 2.0})],
    }
    bag = write_bag(tmp_path / 'bag', run_messages(runs[case], initial=INITIAL))
    analysis = analyze(bag)
    assert convergence(analysis) is None


def test_panel_a_shows_the_last_segment_whole_unless_it_is_far_longer(tmp_path):
    # A last probe up to CUT_FACTOR median segments long is drawn whole; a longer stretch
    # (the recording went on after the search) is cut, with a note saying where it ends.
    for periods, cut in ((2 * 5, False), (int(CUT_FACTOR * 5) + 10, True)):
        parts = stretches()
        parts[-1] = Stretch(1.0, periods, parts[-1].mean_thrust, parts[-1].parameters)
        path = write_bag(tmp_path / f'search_{periods}', run_messages(parts, initial=INITIAL))
        search = convergence(analyze(path))
        top = convergence_figure(search).axes[0]
        right = top.get_xlim()[1]
        notes = [t.get_text() for t in top.texts]
        if cut:
            assert right < search.t_end[-1]
            assert notes == [f'to {search.t_end[-1]:.4g} s \u2192']
        else:
            assert right == pytest.approx(search.t_end[-1])
            assert notes == []


def test_overlapping_points_share_one_label():
    # Probes converging on the optimum lie on top of each other in panel (b): one label
    # names them all, in ranges; points apart keep their own.
    stiffness = np.array([0.1, 1.0, 1.001, 1.002, 1.0015, 3.0])
    thrust = np.array([0.5, 1.7, 1.7, 1.7, 1.7, 1.0])
    groups = label_groups(stiffness, thrust)
    assert groups == [[0], [1, 2, 3, 4], [5]]
    assert index_ranges(groups[1]) == '1\u20134'
    assert index_ranges([0, 2, 3, 4, 7]) == '0, 2\u20134, 7'
    assert label_groups(stiffness, np.full(6, math.nan)) == []


def test_a_segments_detail_is_its_last_whole_periods(analysis):
    # The title counts the periods drawn; the trace stops at the last period boundary.
    segment = analysis.segments[2]
    assert len(segment.periods) > DETAIL_PERIODS
    figure = segment_figure(analysis, segment)
    assert figure.axes[0].get_title() == f'the last {DETAIL_PERIODS} periods of the segment'
    t = segment.theta.t
    whole = [p for p in segment.periods if p.start >= t[0] - 1e-9 and p.end <= t[-1] + 1e-9]
    assert len(whole) == DETAIL_PERIODS
    assert t[-1] - whole[-1].end < 1e-9 * max(1.0, t[-1]) + 0.011  # one sample at most


def test_the_reports_difference_keeps_its_digits(analysis):
    # A difference of 4e-4 % is no "-0.000".
    page = html_report(analysis, {})
    assert '-0.000<' not in page and '+0.000<' not in page
