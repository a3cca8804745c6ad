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

"""A soft chain's snaps worked out ahead (issue 23): the same numbers, off the stepping thread."""

import copy
import time

from flapper_ros.core import chain
from flapper_ros.core.parameters import FlapperConfig
import numpy as np

# The soft chain: K_g = 0.1, N = 10, whose every stroke starts with a snap.
LINKS = 10
CONFIG = FlapperConfig(links=LINKS).with_dimensionless(1.0, 0.1)
DT = 1e-3
# A tick's budget at 100 Hz, less than the 50 ms gap the stream may have (issue 23).
TICK_CPU = 0.05


def record(stepper: chain.ChainStepper) -> list[float]:
    """Return everything a step publishes (the node's state, wrench and mean) and counts."""
    mean = stepper.period_mean
    return [stepper.time, stepper.phase, *stepper.link_angles, *stepper.link_rates,
            *stepper.spring_torques, *stepper.wrench(),
            *(mean if mean is not None else (np.nan,) * 3), stepper.solver_iterations,
            stepper.snaps]


def test_snaps_worked_out_ahead_give_the_same_stream_and_leave_the_stepping_thread_light():
    # The stepping thread's own CPU time per step is what a tick of the node spends (the
    # wall time a loaded machine adds is not the snap's), so it is bounded here rather
    # than a gap: without the forecast a snap step costs about 0.25 s of this thread's
    # CPU, four times the bound, on any machine this runs on; with it, a few ms.
    plain = chain.ChainStepper(CONFIG)
    ahead = chain.ChainStepper(CONFIG, ahead=True)
    copy.deepcopy(ahead).step(DT)  # as the node warms up: a copy steps, no forecast of its own
    expected, got, costs, plain_costs = [], [], [], []
    for _ in range(1200):  # 1.2 periods of 1 s: three snaps
        # As the node's pacing gives it (half a period between snaps), the forecast has
        # had its time: wait for it on its event, however loaded the machine.
        ahead.snap_ready(timeout=600.0)
        start = time.thread_time()
        ahead.step(DT)
        costs.append(time.thread_time() - start)
        start = time.thread_time()
        plain.step(DT)
        plain_costs.append(time.thread_time() - start)
        expected.append(record(plain))
        got.append(record(ahead))
    assert plain.snaps == ahead.snaps == 3
    assert ahead.snaps_booked == 3
    # Bit for bit: the forecast steps a copy with the same dt, from the same state.
    assert np.array_equal(np.array(got), np.array(expected), equal_nan=True)
    assert max(costs) < TICK_CPU, (max(costs), max(plain_costs))


def test_a_forecast_does_not_outlive_a_change_and_a_copy_has_none():
    ahead = chain.ChainStepper(CONFIG, ahead=True)
    ahead.step(DT)
    forecast = ahead._forecast
    assert forecast is not None
    scratch = copy.deepcopy(ahead)
    assert scratch._forecast is None and not scratch._ahead
    # A stiffer chain: the forecast of the softer one is called off, and its book is not
    # this chain's: the stepper goes on as a copy without forecasts does.
    ahead.reconfigure(CONFIG.with_dimensionless(1.0, 0.3))
    assert ahead._forecast is None
    assert forecast.wait(timeout=600.0)
    plain = copy.deepcopy(ahead)
    for _ in range(600):
        ahead.step(DT)
        plain.step(DT)
        assert np.array_equal(ahead.link_angles, plain.link_angles)
    assert ahead.snaps == plain.snaps


def test_a_scratch_copy_warmed_up_books_the_first_snap():
    # The chain starts on its orbit at the turning point and snaps in its third step: too
    # soon for a forecast to get ahead.  The node warms up a scratch copy (which shares the
    # book) before pacing starts, and the stepper then takes that snap as booked, in a few
    # ms of its thread's CPU time (0.25 s without, see the test above).
    ahead = chain.ChainStepper(CONFIG, ahead=True)
    plain = chain.ChainStepper(CONFIG)
    scratch = copy.deepcopy(ahead)
    scratch.warm_up(DT)
    assert scratch.snaps == 1
    costs = []
    while plain.snaps == 0:
        start = time.thread_time()
        ahead.step(DT)
        costs.append(time.thread_time() - start)
        plain.step(DT)
        assert np.array_equal(record(ahead), record(plain), equal_nan=True)
    assert len(costs) < 10  # it is the chain's first snap
    assert ahead.snaps == ahead.snaps_booked == 1
    assert max(costs) < TICK_CPU, costs


def test_advance_takes_the_steps_that_step_takes():
    # The node calls advance(dt, steps to the next message): a chain takes them one step()
    # at a time, stopping after a step that ends a period, so the stream it publishes (the
    # state at each message, each period's mean at the step that ends it) is step()'s.
    stepped = chain.ChainStepper(CONFIG)
    advanced = chain.ChainStepper(CONFIG)
    periods = 0
    while stepped.steps < 1200:  # 1.2 periods: three snaps, a period's end
        taken = advanced.advance(DT, 10)
        for _ in range(taken):
            stepped.step(DT)
        assert taken == 10 or advanced.periods > periods
        periods = advanced.periods
        assert np.array_equal(record(advanced), record(stepped), equal_nan=True)
    assert stepped.snaps == 3 and stepped.periods == 1


def test_a_forecast_goes_from_snap_to_snap_up_to_a_period_ahead(monkeypatch):
    # A forecast that ended at each snap began the next only when the stepper got there,
    # half a period before that snap: a margin a snap's 0.25 s of CPU nearly fills, so a
    # loaded moment made the stepper wait (gaps of 0.28 s in 10 minutes at rtf 1).  It goes
    # on now, booking snap after snap, until it is a period ahead of the stepper.
    monkeypatch.setattr(chain.ahead, 'IDLE_END', 1.0)
    ahead = chain.ChainStepper(CONFIG, ahead=True)
    plain = chain.ChainStepper(CONFIG)
    ahead.step(DT)
    plain.step(DT)
    forecast = ahead._forecast
    period = chain.ahead.period_steps(CONFIG.omega, DT)
    # The stepper stands still: the copy meets the snaps of two strokes and stops a
    # period beyond the stepper's step.
    assert forecast.wait(ahead.steps + period, timeout=600.0)
    assert forecast.taken == ahead.steps + period
    assert forecast._copy.snaps == 2
    # A stepper that stands still longer than IDLE_END ends its forecast (not barren: a
    # paused node's), and its next step makes a new one, which finds the snaps booked.
    assert forecast.wait(timeout=600.0) and forecast.done and not forecast.barren
    assert forecast.taken == ahead.steps + period  # it never went further
    for _ in range(period):
        ahead.step(DT)
        plain.step(DT)
        assert np.array_equal(record(ahead), record(plain), equal_nan=True)
    assert ahead._forecast is not forecast
    assert ahead.snaps == ahead.snaps_booked == plain.snaps == 2


def test_a_closed_stepper_leaves_no_forecast_running():
    # The sim closes its stepper as it stops, and one it replaces: a forecast thread still
    # in the compiled kernels as the process exits can crash it.
    ahead = chain.ChainStepper(CONFIG, ahead=True)
    ahead.step(DT)
    forecast = ahead._forecast
    assert forecast is not None and forecast._thread.is_alive()
    ahead.close()
    assert not forecast._thread.is_alive()
    assert ahead._forecast is None
    ahead.close()  # twice: nothing left to stop
