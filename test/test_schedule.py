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

"""The suite's order (schedule.py): longest first on each worker, equal counts and time."""

from __future__ import annotations

from types import SimpleNamespace

import schedule


def fixture(scope: str, baseid: str) -> SimpleNamespace:
    return SimpleNamespace(scope=scope, baseid=baseid)


def item(nodeid: str, *shared: SimpleNamespace) -> SimpleNamespace:
    return SimpleNamespace(nodeid=nodeid, _fixtureinfo=SimpleNamespace(
        name2fixturedefs={f'f{k}': [f] for k, f in enumerate(shared)}))


def test_each_worker_gets_its_count_longest_first_and_about_half_the_time():
    known = {f'test_a.py::t{k}': float(k) for k in range(40)}
    items = [item(nodeid) for nodeid in known] + [item(f'test_b.py::u{k}') for k in range(9)]
    ordered = schedule.order(items, known, workers=2)
    assert sorted(i.nodeid for i in ordered) == sorted(i.nodeid for i in items)
    first, second = ordered[:len(items) // 2], ordered[len(items) // 2:]

    def seconds(queue):
        return [known.get(i.nodeid, schedule.UNKNOWN) for i in queue]
    for queue in (first, second):
        assert seconds(queue) == sorted(seconds(queue), reverse=True)
    assert {first[0].nodeid, second[0].nodeid} == {'test_a.py::t39', 'test_a.py::t38'}
    assert abs(sum(seconds(first)) - sum(seconds(second))) <= 39.0


def test_a_module_with_a_module_fixture_stays_in_one_piece_and_unknowns_take_its_mean():
    bag = fixture('module', 'test_m.py')
    known = {'test_m.py::a': 10.0, 'test_m.py::b': 20.0, 'test_x.py::x': 12.0}
    items = [item('test_m.py::a', bag), item('test_x.py::x'), item('test_m.py::b', bag),
             item('test_m.py::c', bag), item('test_x.py::y', fixture('module', 'test_m.py'))]
    ordered = [i.nodeid for i in schedule.order(items, known, workers=1)]
    # test_m: 10 + 20 + 15 (c, unknown: the module's mean); test_x.py::y uses another
    # module's fixture: a test of its own, of its module's mean (x's 12 s).
    assert ordered == ['test_m.py::a', 'test_m.py::b', 'test_m.py::c', 'test_x.py::x',
                       'test_x.py::y']


def test_a_test_of_a_module_never_timed_is_judged_by_its_fixtures():
    ros, plain = item('test_new.py::ros'), item('test_new.py::plain')
    ros.fixturenames, plain.fixturenames = ['spawn', 'tmp_path'], ['tmp_path']
    ordered = schedule.order([plain, ros], {}, workers=1)
    assert [i.nodeid for i in ordered] == ['test_new.py::ros', 'test_new.py::plain']
