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
A batch of parameters that breaks a rule between them: who is at fault, what each is told.

Through the running sim's services as ``ros2 param load`` (one ``SetParameters`` request)
and a ``SetParametersAtomically`` call send them, and the judgement alone
(:func:`flapper_ros.core.parameter_batch.judge_batch`) on a rule of its own.
"""

from __future__ import annotations

from pathlib import Path

from flapper_ros.core.parameter_batch import judge_batch
from probes import FAST, load_file, NODE, start
import pytest
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter

PUBLISH_RULE = ('publish_rate must be <= 1 / time_step (at most one message per step), got '
                'publish_rate=100.0 and time_step=0.05')


def write(path: Path, **values: float) -> Path:
    path.write_text('/flapper_sim:\n  ros__parameters:\n' + ''.join(
        f'    {name}: {value!r}\n' for name, value in values.items()))
    return path


@pytest.mark.parametrize('order', [('length', 'radius', 'time_step'),
                                   ('time_step', 'radius', 'length')])
def test_a_refused_load_names_the_value_at_fault(spawn, probe, tmp_path, order):
    sim = start(spawn, probe, '--paused', '--ros-args', *FAST)
    before = probe.get('length', 'radius', 'time_step', 'publish_rate')
    values = {'length': 0.01, 'radius': 0.005, 'time_step': 0.05}
    results = load_file(probe, write(tmp_path / 'bad.yaml', **{n: values[n] for n in order}))
    reasons = {name: r.reason for name, r in zip(order, results) if not r.successful}
    # Refused as a whole, whatever the order: time_step breaks the rule (without it the
    # rest would do), the other two are refused with it and say so.
    assert set(reasons) == set(order), reasons
    assert reasons['time_step'] == f'{PUBLISH_RULE}: change time_step'
    assert reasons['length'] == reasons['radius'] == f'refused with time_step: {PUBLISH_RULE}'
    assert probe.get(*before) == before
    # One line in the log says which value to change.
    others = ' and '.join(n for n in order if n != 'time_step')
    line = (f'set_parameters refused {", ".join(order[:2])} and {order[2]}: {PUBLISH_RULE}: '
            f'change time_step ({others} refused with it)')
    probe.spin_until(lambda: line in sim.log_path.read_text())
    # With publish_rate lowered, what remains is the stroke rule, which length and
    # time_step break together (either alone would do); a smaller time_step loads it all.
    results = load_file(probe, write(tmp_path / 'rate.yaml', publish_rate=20.0, **values))
    reasons = dict(zip(('publish_rate', *values), (r.reason for r in results)))
    assert not any(r.successful for r in results)
    stroke = reasons['length'].removesuffix(': change length or time_step')
    assert stroke.startswith('time_step must resolve the stroke') and stroke != reasons['length']
    assert reasons['time_step'] == reasons['length']
    assert reasons['radius'] == reasons['publish_rate'] == (
        f'refused with length and time_step: {stroke}')
    results = load_file(probe, write(tmp_path / 'good.yaml', publish_rate=20.0, length=0.01,
                                     radius=0.005, time_step=0.01))
    assert all(r.successful for r in results), results
    assert probe.get('length', 'radius', 'time_step', 'publish_rate') == {
        'length': 0.01, 'radius': 0.005, 'time_step': 0.01, 'publish_rate': 20.0}
    assert probe.trigger('step').success


def test_an_atomic_batch_gives_one_reason_naming_each_part(spawn, probe):
    sim = start(spawn, probe, '--paused', '--ros-args', *FAST)
    request = SetParametersAtomically.Request(parameters=[
        Parameter(n, value=v).to_parameter_msg()
        for n, v in (('length', 0.01), ('radius', 0.005), ('time_step', 0.05))])
    result = probe.call(SetParametersAtomically, f'{NODE}/set_parameters_atomically',
                        request).result
    assert not result.successful
    assert result.reason == (f'refused length, radius and time_step: {PUBLISH_RULE}: change '
                             'time_step (length and radius refused with it)')
    probe.spin_until(lambda: 'set_parameters_atomically refused length' in
                     sim.log_path.read_text())
    assert probe.get('length', 'time_step') == {'length': 0.1, 'time_step': 0.001}


def ordered(values: dict) -> None:
    """Stand-in rule: a < b < c; a broken one is named with the values."""
    if not values['a'] < values['b'] < values['c']:
        raise ValueError(f'a < b < c must hold, got {values["a"]}, {values["b"]}, {values["c"]}')


@pytest.mark.parametrize('batch, reasons', [
    ({'a': 0, 'b': 2.5}, {}),  # valid as a whole: nothing refused
    # b alone breaks it (without b the rest is fine): b at fault, a refused with it.
    ({'a': 0, 'b': 9}, {'b': 'a < b < c must hold, got 0, 9, 3: change b',
                        'a': 'refused with b: a < b < c must hold, got 0, 9, 3'}),
    # Either would do: both at fault, the third refused with them.
    ({'b': 1.2, 'a': 1.5, 'c': 9}, {
        'b': 'a < b < c must hold, got 1.5, 1.2, 9: change b or a',
        'a': 'a < b < c must hold, got 1.5, 1.2, 9: change b or a',
        'c': 'refused with b and a: a < b < c must hold, got 1.5, 1.2, 9'}),
])
def test_judge_batch_names_the_parameters_at_fault(batch, reasons):
    in_force = {'a': 1, 'b': 2, 'c': 3}
    verdict = judge_batch(in_force, batch, ordered)
    assert verdict.reasons == reasons
    assert bool(verdict.summary) == bool(reasons)


def sum_below_two(values: dict) -> None:
    if not values['x'] + values['y'] < 2:
        raise ValueError('x + y must be < 2')


def test_judge_batch_without_one_culprit_refuses_them_together():
    # Neither x nor y breaks the rule with the values in force, and neither's removal
    # mends the batch (the other alone is fine, so removal leaves a valid set: both at
    # fault) -- unless only the pair together breaks it and each alone too: then together.
    assert judge_batch({'x': 0, 'y': 0}, {'x': 1, 'y': 1}, sum_below_two).at_fault == (
        'x', 'y')
    together = judge_batch({'x': 0, 'y': 0, 'z': 0}, {'x': 1, 'y': 1, 'z': 1},
                           lambda v: sum_below_two({'x': v['x'] + v['z'], 'y': v['y']}))
    assert together.at_fault == ()
    assert together.reasons['x'] == ('refused together with y and z: x + y must be < 2; no '
                                     'one of them alone breaks it: change one of them')
    assert together.summary.startswith('refused x, y and z together: x + y must be < 2')
