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
Random parameter values inside every declared range, and the node's path through the core.

Shared by ``test_parameter_property.py`` and ``bench/bench_parameter_property.py``.  A draw
changes one to three parameters of a running flapper (granular or viscous; ``medium`` is
one of the parameters, so switches are drawn too).  Values are log-uniform over the decades
of each range, its edges included: a tenth of draws are an edge (the maximum, the smallest
float above an exclusive 0, the smallest normal float), three tenths span every decade of
the floats below the maximum, the rest the fifteen decades below it.
"""

from __future__ import annotations

import math
import random
import sys
from typing import Any

from flapper_ros.core.parameters import FlapperConfig, Parameter, PARAMETERS
from flapper_ros.core.sim_settings import SimSettings
from flapper_ros.core.stepper import Stepper

TINY = 5e-324  # the smallest float above 0
VISCOUS = {'medium': 'viscous', 'drag_ratio': 2.0}


def draw_value(row: Parameter, rng: random.Random) -> Any:
    """Return a value inside ``row``'s declared range (its edges included)."""
    if row.choices:
        return rng.choice(row.choices)
    if row.kind is str:
        return rng.choice([row.default, 'rig'])
    if row.kind is bool:
        return rng.choice([True, False])
    low, high = row.minimum, row.maximum
    if row.kind is int:
        if rng.random() < 0.2:
            return rng.choice([int(low), int(high)])
        return min(int(high), int(math.exp(rng.uniform(math.log(low), math.log(high + 1)))))
    if low < 0.0:  # initial_angle: symmetric about 0
        return rng.choice([low, high]) if rng.random() < 0.2 else rng.uniform(low, high)
    edges = [high] + ([TINY, sys.float_info.min] if low == 0.0 else [low])
    if row.max_exclusive:
        edges.append(math.nextafter(high, 0.0))
    u = rng.random()
    if u < 0.1:
        return rng.choice(edges)
    decades = 300.0 if u < 0.4 else 15.0
    return high * 10.0 ** -rng.uniform(0.0, decades)


def draw_change(rng: random.Random) -> dict[str, Any]:
    """Return one to three parameters and their new values."""
    rows = rng.sample(PARAMETERS, rng.randint(1, 3))
    return {row.name: draw_value(row, rng) for row in rows}


def published(stepper: Stepper) -> list[float]:
    """Every number the node publishes from the stepper's state."""
    numbers = [stepper.theta, stepper.theta_dot, stepper.spring_torque,
               stepper.hinge_position, stepper.hinge_velocity, *stepper.wrench(),
               stepper.b, stepper.K]
    if stepper.period_mean is not None:
        numbers += list(stepper.period_mean)
    return numbers


def run_case(rng: random.Random, max_steps: int) -> tuple[str, str]:
    """
    Run a flapper, change it as drawn, and check the property; return (outcome, detail).

    Outcome ``'rejected'`` (the validation said no, with the reason in ``detail``) or
    ``'ran'``: the change was applied as the node applies it (``reconfigure``, phase and
    angle kept) and then stepped for one period, or ``max_steps`` steps if a period takes
    more, every published number finite.  Anything else raises ``AssertionError``.
    """
    base = {row.name: row.default for row in PARAMETERS}
    if rng.random() < 0.5:
        base.update(VISCOUS)
    settings = SimSettings.from_values(base)
    stepper = Stepper(settings.config)
    for _ in range(rng.randint(0, 600)):
        stepper.step(settings.time_step)
    change = draw_change(rng)
    try:
        new = SimSettings.from_values({**base, **change})
    except ValueError as err:
        assert str(err), change
        return 'rejected', str(err)
    try:
        stepper.reconfigure(new.config)
        steps = min(max_steps, math.ceil(1.0 / (new.config.frequency * new.time_step)))
        for _ in range(steps):
            stepper.step(new.time_step)
            numbers = published(stepper)
            assert all(math.isfinite(v) for v in numbers), (change, numbers)
    except Exception as err:
        raise AssertionError(f'accepted {change!r} from {base["medium"]} defaults, then '
                             f'{type(err).__name__}: {err}') from err
    return 'ran', repr(change)


def config_of(values: dict[str, Any]) -> FlapperConfig:
    return SimSettings.from_values(values).config
