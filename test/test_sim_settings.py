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
The sim's settings without ROS: the chain's shape in the configuration, one check a change.

The node's parameter path (:mod:`flapper_ros.nodes.sim_node`) asks for a value's check and
for the settings it leads to at five places; here the same calls in the same order.
"""

from __future__ import annotations

import math

from flapper_ros.core import parameters
from flapper_ros.core.parameter_batch import judge_batch
from flapper_ros.core.parameters import checked, default_values, FlapperConfig, MAX_LINKS
from flapper_ros.core.sim_settings import SimSettings
import pytest


def _counting(monkeypatch, cls, name):
    """Count the calls of ``cls.name`` (our own code), by the first argument's value."""
    calls = []
    original = getattr(cls, name)

    def counted(self, *args, **kwargs):
        calls.append((self, args))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, name, counted)
    return calls


def test_a_stiffness_change_is_checked_once_and_built_once(monkeypatch):
    checks = _counting(monkeypatch, parameters.Parameter, 'check')
    builds = _counting(monkeypatch, FlapperConfig, '__post_init__')
    in_force = default_values()
    # A value no other test sets, so that nothing of it is kept yet.
    value = 0.2617234
    values = {**in_force, 'stiffness': value}
    # As the node: the setting service's look-ahead, the batch's verdict, rclpy's on-set
    # callback, and the settings put in force after the set.
    checked('stiffness', value)
    prepared = SimSettings.from_values(values)
    checked('stiffness', value)
    assert judge_batch(in_force, {'stiffness': value}, SimSettings.from_values).reasons == {}
    checked('stiffness', value)
    validated = SimSettings.from_values({**in_force, 'stiffness': value})
    applied = SimSettings.from_values(values)
    stiffness_checks = [args for row, args in checks if row.name == 'stiffness']
    assert stiffness_checks == [(value,)]
    assert len(builds) == 1
    assert prepared is validated is applied
    assert applied.config.stiffness == value and applied.config.rod is applied.config


def test_a_refused_value_is_refused_each_time_with_its_first_reason(monkeypatch):
    checks = _counting(monkeypatch, parameters.Parameter, 'check')
    # A profile no other test sets; a list, as rclpy gives it (the check returns a tuple).
    values = {**default_values(), 'links': 3, 'stiffness_profile': [1.0, 2.0371]}
    reasons = []
    for _ in range(3):
        with pytest.raises(ValueError, match='needs one factor per link') as caught:
            SimSettings.from_values(values)
        reasons.append(str(caught.value))
    assert len(set(reasons)) == 1
    assert [args for row, args in checks if row.name == 'stiffness_profile'] == [
        ([1.0, 2.0371],)]


def test_kept_checks_tell_apart_what_equal_values_hide():
    # True == 1 and -0.0 == 0.0 in Python: the kept outcomes must not mix them.
    assert checked('links', 1) == 1
    with pytest.raises(ValueError, match='links must be a number'):
        checked('links', True)
    assert checked('links', 1) == 1
    assert math.copysign(1.0, checked('initial_angle', 0.0)) == 1.0
    assert math.copysign(1.0, checked('initial_angle', -0.0)) == -1.0
    with pytest.raises(KeyError):
        checked('no_such_parameter', 1.0)


def test_the_chains_shape_is_part_of_the_configuration():
    settings = SimSettings.from_values({**default_values(), 'links': 3,
                                        'stiffness_profile': [1.0, 2.0, 3.0]})
    assert settings.config.links == settings.links == 3
    assert settings.config.stiffness_profile == settings.stiffness_profile == (1.0, 2.0, 3.0)
    assert settings.orbit_chain is not None and settings.orbit_chain.links == 3
    assert settings.model == (settings.config, 'waveform')
    with pytest.raises(ValueError, match='no one-link rod'):
        settings.config.rod
    with pytest.raises(ValueError, match='links > 1 needs waveform sine'):
        FlapperConfig(links=2, waveform='triangle')
    with pytest.raises(ValueError, match=rf'links out of range\. Min: 1, Max: {MAX_LINKS}'):
        FlapperConfig(links=MAX_LINKS + 1)
    # One link with a profile: the rod on the scaled spring, built with the configuration.
    config = FlapperConfig(stiffness_profile=[2.0])
    assert config.rod.stiffness == 2.0 * config.stiffness
    assert config.rod.stiffness_profile == () and config.rod.rod is config.rod
    assert FlapperConfig(stiffness_profile=(2.0,)) == config
    with pytest.raises(ValueError, match=r'stiffness \* stiffness_profile\[0\]'):
        FlapperConfig(stiffness_profile=[1e6], stiffness=1e4)
    viscous = SimSettings.from_values({**default_values(), 'medium': 'viscous', 'links': 2})
    assert viscous.orbit_chain is None  # a viscous chain starts from rest, on no orbit
