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

"""The analysis on bags written with rosbags alone, whose mean thrust is known exactly."""

from __future__ import annotations

import math
import statistics

from flapper_ros.analysis.errors import AnalysisError
from flapper_ros.analysis.periods import analyze
from flapper_ros.analysis.segmentation import settling_periods
from flapper_ros.core import chain
from flapper_ros.core.parameters import FlapperConfig, PARAMETERS
from flapper_ros.core.thrust import steady_mean_thrust
import numpy as np
import pytest
from synthetic_bags import parameter_event, run_messages, Stretch, write_bag

# One change in the middle, of stiffness and of frequency (so the periods halve).
RUN = [Stretch(1.0, 10, 1.5), Stretch(2.0, 12, 1.0, {'stiffness': 0.52, 'frequency': 2.0})]
INITIAL = {'stiffness': 0.26, 'frequency': 1.0}


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp('bags') / 'run', run_messages(RUN, initial=INITIAL))


@pytest.fixture(scope='module')
def no_mean_bag(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp('bags') / 'run',
                     run_messages(RUN, initial=INITIAL, mean_thrust=False))


def check_exact(analysis, rel: float) -> None:
    first, second = analysis.segments
    assert first.mean_thrust == pytest.approx(1.5, rel=rel)
    assert second.mean_thrust == pytest.approx(1.0, rel=rel)
    assert first.mean_thrust_std < rel and second.mean_thrust_std < rel
    # Periods of 1 s, then of 0.5 s: cut where theta or the actuation phase says.
    assert all(p.end - p.start == pytest.approx(1.0, abs=1e-9) for p in first.steady)
    assert all(p.end - p.start == pytest.approx(0.5, abs=1e-9) for p in second.steady)


def test_mean_thrust_from_the_simulators_period_means(bag):
    analysis = analyze(bag)
    assert 'mean_thrust stamps' in analysis.period_source
    check_exact(analysis, 1e-12)
    first, second = analysis.segments
    # The change is placed at the first message after it: the 10 ms... 5 ms sample.
    assert second.t_start == pytest.approx(10.005)
    assert second.changed == {'stiffness': 0.52, 'frequency': 2.0}
    assert second.parameters['stiffness'] == 0.52
    # The first period of the new segment holds the change and is dropped; no transient.
    assert (first.transient, len(first.steady)) == (0, 9)
    assert (second.transient, len(second.steady)) == (1, 11)
    assert second.periods[0].start < second.t_start
    assert analysis.parameters_source.startswith("the node's parameter events")


def test_mean_thrust_from_theta_crossings_and_thrust_samples(no_mean_bag, bag):
    for analysis in (analyze(no_mean_bag), analyze(bag, periods='joint')):
        assert 'zero crossings of theta' in analysis.period_source
        assert 'samples' in analysis.thrust_source
        check_exact(analysis, 1e-9)


def test_theta_crossings_between_samples(tmp_path):
    # Crossings between samples: the thrust sample after a crossing comes after the theta
    # sample that shows it, so the thrust integral at the boundary is taken later.
    bag = write_bag(tmp_path / 'run', run_messages(RUN, theta_lag=0.3, mean_thrust=False))
    analysis = analyze(bag)
    check_exact(analysis, 1e-9)
    first = analysis.segments[0].periods[0].start
    assert first == pytest.approx(0.3 / (2 * math.pi), abs=1e-3)  # theta = 0 going up


def test_mcap_file_and_directory_agree(tmp_path):
    mcap = write_bag(tmp_path / 'run', run_messages(RUN[:1]), mcap_file=True)
    assert mcap.suffix == '.mcap'
    assert analyze(mcap).to_dict()['segments'] == analyze(mcap.parent).to_dict()['segments']


def test_model_for_the_parameters_in_force(bag):
    first, second = analyze(bag).segments
    default = FlapperConfig()
    assert first.model_mean_thrust == pytest.approx(steady_mean_thrust(default), rel=1e-12)
    changed = default.replace(stiffness=0.52, frequency=2.0)
    assert second.config == changed
    assert second.model_mean_thrust == pytest.approx(steady_mean_thrust(changed), rel=1e-12)
    assert second.difference == pytest.approx(1.0 - second.model_mean_thrust, rel=1e-9)
    assert first.dimensionless(first.model_mean_thrust) == pytest.approx(0.8538, abs=1e-4)


def test_transient_is_dropped_by_the_stated_criterion(tmp_path):
    # A decay e^(-s / 0.5 s) of 0.3 N on 1.5 N: period k (from 0) starts at 0.3 e^(-2k) N.
    run = [Stretch(1.0, 14, 1.5, transient=0.3, decay=0.5)]
    segment = analyze(write_bag(tmp_path / 'run', run_messages(run)), periods='joint',
                      settle_tol=1e-3).segments[0]
    means = [p.mean_thrust for p in segment.periods]
    tolerance = 1e-3 * 1.5
    assert segment.transient == settling_periods(means, 1e-3, 0.0) > 0
    assert all(abs(m - 1.5) > 0.5 * tolerance for m in means[:segment.transient])
    assert all(abs(m - 1.5) < 2 * tolerance for m in means[segment.transient:])
    assert segment.mean_thrust == pytest.approx(1.5, rel=2e-3)


def test_settling_periods():
    assert settling_periods([], 0.01) == 0
    assert settling_periods([3.0, 2.0, 1.0, 1.0, 1.0, 1.0], 0.01) == 2
    assert settling_periods([1.0, 1.0, 1.0], 0.01) == 0
    # Relative to the floor when the thrust itself is near zero.
    assert settling_periods([0.5, 1e-3, -1e-3, 0.0, 0.0], 0.01, floor=1.0) == 1
    assert settling_periods([0.5, 1e-3, -1e-3, 0.0, 0.0], 0.01) == 3


def test_noise_widens_the_tolerance():
    # Noise of 1e-3 on a decay of 0.1 e^(-k): the transient ends where the decay sinks into
    # the noise (k of about 3), not at the last period that happens to stray.
    rng = np.random.default_rng(5)
    means = [1.0 + 0.1 * math.exp(-k) + e for k, e in enumerate(rng.normal(0, 1e-3, 200))]
    transient = settling_periods(means, 1e-4)
    assert 2 <= transient <= 6
    assert statistics.fmean(means[transient:]) == pytest.approx(1.0, abs=3e-4)


def test_short_segment_is_not_settled(tmp_path):
    run = [Stretch(1.0, 6, 1.5), Stretch(1.0, 2, 1.0, {'stiffness': 0.52})]
    analysis = analyze(write_bag(tmp_path / 'run', run_messages(run)))
    assert [s.settled for s in analysis.segments] == [True, False]
    assert '*' in analysis.table()


def test_events_of_other_nodes_and_equal_values_do_not_split(tmp_path):
    messages = list(run_messages([Stretch(1.0, 6, 1.5)], initial=INITIAL))
    messages.insert(300, ('/parameter_events', 2_000_000_000,
                          parameter_event(0, '/other_node', changed={'stiffness': 9.0})))
    messages.insert(400, ('/parameter_events', 3_000_000_000,
                          parameter_event(0, '/flapper_sim', changed={'stiffness': 0.26})))
    messages.insert(500, ('/parameter_events', 4_000_000_000,
                          parameter_event(0, '/flapper_sim', changed={'publish_rate': 50.0})))
    analysis = analyze(write_bag(tmp_path / 'run', iter(sorted(messages, key=lambda m: m[1]))))
    # publish_rate does not enter the physics: no split; parameters are those at the start.
    assert len(analysis.segments) == 1
    assert analysis.segments[0].parameters['publish_rate'] == 100.0


def test_bad_arguments(bag):
    with pytest.raises(ValueError, match='periods must be one of'):
        analyze(bag, periods='guess')
    with pytest.raises(ValueError, match='settle_tol must be finite and > 0'):
        analyze(bag, settle_tol=math.nan)


def test_json_holds_the_documented_fields(bag):
    document = analyze(bag).to_dict()
    segment = document['segments'][1]
    for key in ('t_start', 't_end', 'periods', 'mean_thrust', 'mean_thrust_std',
                'model_mean_thrust', 'parameters'):
        assert key in segment
    assert segment['periods'] == 11 and segment['parameters']['frequency'] == 2.0


def test_missing_thrust_topics(tmp_path):
    bag = write_bag(tmp_path / 'run', run_messages(RUN[:1], thrust=False, mean_thrust=False))
    with pytest.raises(AnalysisError, match=r'lacks /flapper_sim/mean_thrust .*, or '
                                            r'/flapper_sim/thrust .*; it has /joint_states'):
        analyze(bag)


def test_a_parameter_set_logged_after_the_first_data_still_labels_the_run(tmp_path):
    # The latched ~/parameters may come in the file after data it applies to (a recorder
    # matching it late, or writing topics in batches): the set stamped 0 is then read after
    # the first period's mean; by its stamp it is the run's start (issue 14: the table's
    # defaults, links = 1, were taken instead, and a chain's run labelled a rod's).
    values = {row.name: row.default for row in PARAMETERS}
    values.update(medium='viscous', links=3, stiffness_profile=[1.0, 2.0, 3.0])
    messages = list(run_messages([Stretch(1.0, 6, 0.5)]))
    late = next(k for k, (_, ns, _) in enumerate(messages) if ns >= 1_500_000_000)
    messages.insert(late, ('/flapper_sim/parameters', 1_500_000_000,
                           parameter_event(0, '/flapper_sim', new=values)))
    (segment,) = analyze(write_bag(tmp_path / 'bag', messages)).segments
    assert segment.t_start == 0.0
    assert (segment.parameters['links'], segment.parameters['stiffness_profile']) == (
        3, [1.0, 2.0, 3.0])
    shape = segment.config.replace(links=3, stiffness_profile=(1.0, 2.0, 3.0))
    assert segment.model_mean_thrust == pytest.approx(chain.chain_mean_thrust(chain.config_chain(
        shape)).mean_thrust * segment.config.force_scale)
