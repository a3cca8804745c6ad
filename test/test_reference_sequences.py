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
The one copy of the physics reproduces the sequences the steppers published before it.

``test/data/reference_sequences.json`` was written by ``test/data/make_reference_sequences.py
--commit af579dc``, the last commit with two copies of the arithmetic (Python models and
compiled ports, which a bit-for-bit test held together).  Each case here steps the same run and
compares every published value to 1e-12, relative to the value but at least absolute: on the
machine that wrote the file the match is exact (the kernels kept the operations and their
order), and the tolerance leaves room only for another libm's last bit in ``cos``, ``sin`` and
``asinh`` (and for ``FLAPPER_NO_JIT``), which a non-chaotic, damped integration carries forward
without growth.  Counters (steps, periods, Newton iterations) must match exactly.
"""

import json
import math
from pathlib import Path
import sys

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / 'data'))
from make_reference_sequences import CASES, REFERENCE, run_case, thrusts  # noqa: E402, I100

TOLERANCE = 1e-12
REFERENCE_DATA = json.loads(REFERENCE.read_text())


def close(found: float, expected: float) -> bool:
    return math.isclose(found, expected, rel_tol=TOLERANCE, abs_tol=TOLERANCE)


def assert_same_rows(found, expected, name):
    assert len(found) == len(expected), name
    for k, (row, want) in enumerate(zip(found, expected)):
        assert len(row) == len(want), (name, k)
        bad = [(i, a, b) for i, (a, b) in enumerate(zip(row, want)) if not close(a, b)]
        assert not bad, f'{name}: row {k} differs at (column, found, reference) {bad[:4]}'


@pytest.mark.parametrize('name', sorted(CASES))
def test_stepper_reproduces_the_reference_sequence(name):
    found, expected = run_case(*CASES[name]), REFERENCE_DATA['cases'][name]
    assert_same_rows(found['rows'], expected['rows'], name)
    for counter in ('periods', 'steps', 'solver_iterations'):
        assert found[counter] == expected[counter], (name, counter)
    assert expected['periods'] >= 1, 'each case runs at least a period'
    assert all(close(a, b) for a, b in zip(found['period_mean'], expected['period_mean']))


def test_mean_thrust_reproduces_the_reference():
    found_all = thrusts()
    for medium, (thrust, amplitude, error) in REFERENCE_DATA['thrust'].items():
        found = found_all[medium]
        assert close(found[0], thrust) and close(found[1], amplitude), medium
        assert close(found[2], error), medium


def test_the_reference_was_written_from_a_commit():
    assert len(REFERENCE_DATA['commit']) == 40
