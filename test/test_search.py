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

"""The search strategy on its own, against functions whose maximum is known in closed form."""

from __future__ import annotations

import math

from flapper_ros.studies.search import OptimumSearch
import numpy as np
import pytest


def bump(value: float, peak: float = 3.0) -> float:
    """Return a skewed bump like F(K): ~value when small, ~1/value when large, max at peak."""
    x = value / peak
    return 2.0 * x / (1.0 + x * x) + 0.1 * x / (1.0 + x ** 3)


def true_peak(f, low: float, high: float) -> float:
    grid = np.exp(np.linspace(math.log(low), math.log(high), 200001))
    return float(grid[np.argmax([f(v) for v in grid])])


def drive(search: OptimumSearch, f, budget: int = 60, noise: float = 0.0, seed: int = 0,
          periods: int = 1) -> int:
    rng = np.random.default_rng(seed)
    probes = 0
    while not search.converged and probes < budget:
        value = search.ask()
        samples = f(value) * (1.0 + noise * rng.standard_normal(periods))
        spread = float(np.std(samples, ddof=1)) if periods > 1 else math.nan
        search.tell(value, float(np.mean(samples)), periods, spread)
        probes += 1
    return probes


@pytest.mark.parametrize('start', [0.1, 100.0])
def test_noise_free_it_converges_to_the_maximum_within_the_tolerance(start):
    peak = true_peak(bump, 0.5, 20.0)
    search = OptimumSearch(start, minimum=0.0, maximum=1e9, tolerance=0.01)
    probes = drive(search, bump)
    assert search.converged, search.estimate
    assert search.log_scale
    assert search.estimate.value == pytest.approx(peak, rel=0.01)
    assert probes < 60
    assert search.estimate.mean == pytest.approx(bump(search.estimate.value), rel=1e-3)


def test_with_noise_it_averages_instead_of_comparing():
    peak = true_peak(bump, 0.5, 20.0)
    errors = []
    for seed in range(20):
        search = OptimumSearch(0.3, minimum=0.0, tolerance=0.01)
        drive(search, bump, budget=20, noise=0.01, seed=seed, periods=2)
        errors.append(abs(search.estimate.value / peak - 1.0))
    # 20 probes of two periods at 1 % noise; the curve falls by only 0.5 % at 10 % off.
    assert max(errors) < 0.08
    assert float(np.median(errors)) < 0.03


def test_a_maximum_at_the_bound_is_found_there():
    search = OptimumSearch(2.0, minimum=1.0, maximum=2.5, tolerance=0.01)
    drive(search, bump)
    assert search.converged
    assert search.estimate.value == 2.5
    with pytest.raises(RuntimeError, match='converged'):
        search.ask()


def test_linear_scale_for_a_range_through_zero():
    def f(x: float) -> float:
        return 1.0 - (x + 0.4) ** 2 + 0.1 * (x + 0.4) ** 3
    search = OptimumSearch(0.5, minimum=-1.0, maximum=1.0, tolerance=0.01)
    assert not search.log_scale
    drive(search, f)
    assert search.converged
    assert search.estimate.value == pytest.approx(true_peak(lambda v: f(v - 2.0), 1.0, 3.0)
                                                  - 2.0, abs=0.01)


@pytest.mark.parametrize('kwargs, match', [
    ({'initial': math.nan}, 'initial'),
    ({'initial': 5.0, 'maximum': 4.0}, 'initial'),
    ({'initial': 1.0, 'minimum': 2.0, 'maximum': 1.0}, 'minimum must be < maximum'),
    ({'initial': 1.0, 'tolerance': 0.0}, 'tolerance'),
    ({'initial': 1.0, 'step': -1.0}, 'step'),
])
def test_arguments_are_checked(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OptimumSearch(**kwargs)


def test_tell_refuses_a_non_finite_mean():
    search = OptimumSearch(1.0)
    with pytest.raises(ValueError, match='mean'):
        search.tell(search.ask(), math.nan)
