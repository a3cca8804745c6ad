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
The ``simulation_interfaces`` standard on ``flapper_sim``, driven as a harness would.

A real ``sim`` process; the test process is the client, with rclpy clients of the generated
interfaces (the project's subset, built by ``pip install -r requirements.txt``).  Every
``SetSimulationState`` transition, exact stepping checked on the published stamps, the
action's feedback and cancel, the reset scopes, and a features list each of whose entries a
test here exercises.
"""

from __future__ import annotations

import re
from typing import Any

from probes import FAST, nanoseconds, NODE, SimProbe, start, when
import pytest

SimulationState = pytest.importorskip(
    'simulation_interfaces.msg', reason='simulation_interfaces is not importable here '
    '(pip install -r requirements.txt builds it)').SimulationState
from rclpy.action import ActionClient  # noqa: E402 (after the skip)
from rclpy.action.client import GoalStatus  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from simulation_interfaces.action import SimulateSteps  # noqa: E402
from simulation_interfaces.msg import Result, SimulatorFeatures  # noqa: E402
from simulation_interfaces.srv import (  # noqa: E402
    GetSimulationState, GetSimulatorFeatures, ResetSimulation, SetSimulationState,
    StepSimulation)

# One message (and /clock) per step of 1 ms: a step shows as one stamp.
EVERY_STEP = ('-p', 'time_step:=0.001', '-p', 'publish_rate:=1000.0')
MS = 1_000_000
# Each feature the node lists, and the test here that exercises it.
EXERCISED = {
    SimulatorFeatures.SIMULATION_RESET: 'test_reset_scopes',
    SimulatorFeatures.SIMULATION_RESET_STATE: 'test_reset_scopes',
    SimulatorFeatures.SIMULATION_STATE_GETTING: 'test_every_state_transition',
    SimulatorFeatures.SIMULATION_STATE_SETTING: 'test_every_state_transition',
    SimulatorFeatures.SIMULATION_STATE_PAUSE: 'test_every_state_transition',
    SimulatorFeatures.STEP_SIMULATION_SINGLE: 'test_step_simulation_takes_exactly_the_steps',
    SimulatorFeatures.STEP_SIMULATION_MULTIPLE: 'test_step_simulation_takes_exactly_the_steps',
    SimulatorFeatures.STEP_SIMULATION_ACTION: 'test_simulate_steps_feedback_and_cancel',
}


class Harness(SimProbe):
    """The probe, with clients of the standard's services and its action."""

    def __init__(self, context) -> None:
        super().__init__(context)
        for kind, name in ((GetSimulatorFeatures, 'get_simulator_features'),
                           (GetSimulationState, 'get_simulation_state'),
                           (SetSimulationState, 'set_simulation_state'),
                           (ResetSimulation, 'reset_simulation'),
                           (StepSimulation, 'step_simulation')):
            self._clients[f'{NODE}/{name}'] = self.node.create_client(kind, f'{NODE}/{name}')
        # Deep enough for a goal's every feedback (one a step), as the server's writer is.
        self.action = ActionClient(self.node, SimulateSteps, f'{NODE}/simulate_steps',
                                   feedback_sub_qos_profile=QoSProfile(depth=1000))

    def state(self) -> int:
        response = self.call(GetSimulationState, f'{NODE}/get_simulation_state',
                             GetSimulationState.Request())
        assert response.result.result == Result.RESULT_OK
        return response.state.state

    def set_state(self, state: int) -> Result:
        request = SetSimulationState.Request()
        request.state.state = state
        return self.call(SetSimulationState, f'{NODE}/set_simulation_state', request).result

    def step(self, steps: int) -> Result:
        return self.call(StepSimulation, f'{NODE}/step_simulation',
                         StepSimulation.Request(steps=steps)).result

    def reset(self, scope: int) -> Result:
        return self.call(ResetSimulation, f'{NODE}/reset_simulation',
                         ResetSimulation.Request(scope=scope)).result

    def step_once(self) -> tuple[float, int]:
        """Take one step with ~/step (step_count 1); return the flapper's t [s], clock [ns]."""
        response = self.trigger('step')
        assert response.success, response.message
        t, clock = when(response.message)
        return t, round(clock * 1e9)

    def clock_ns(self) -> int:
        """Take one step with ~/step; return the clock after it [ns]."""
        return self.step_once()[1]

    def last_clock_ns(self) -> int | None:
        clocks = self.received['/clock']
        return nanoseconds(clocks[-1].clock) if clocks else None

    def stepped(self) -> tuple[float, float]:
        """Take ``step_count`` steps with ~/step; return the flapper's t and the clock [s]."""
        response = self.trigger('step')
        assert response.success, response.message
        return when(response.message)

    def stamps_from(self, after_ns: int) -> list[int]:
        return [nanoseconds(m.header.stamp) for m in self.received['/joint_states']
                if nanoseconds(m.header.stamp) > after_ns]

    def send_goal(self, steps: int, feedback: list) -> Any:
        self.spin_until(self.action.server_is_ready)
        future = self.action.send_goal_async(SimulateSteps.Goal(steps=steps),
                                             feedback_callback=feedback.append)
        handle = self.spin_until(lambda: future.done() and future.result())
        assert handle.accepted
        return handle

    def result(self, handle: Any) -> Any:
        future = handle.get_result_async()
        return self.spin_until(lambda: future.done() and future.result())


@pytest.fixture
def harness(rclpy_context):
    harness = Harness(rclpy_context)
    yield harness
    harness.action.destroy()
    harness.close()


def test_features_are_exactly_what_the_tests_exercise(spawn, harness):
    start(spawn, harness, '--paused', '--ros-args', *FAST)
    features = harness.call(GetSimulatorFeatures, f'{NODE}/get_simulator_features',
                            GetSimulatorFeatures.Request()).features
    assert sorted(features.features) == sorted(EXERCISED)
    assert list(features.spawn_formats) == []
    for name in set(EXERCISED.values()):
        assert name in globals(), name


def test_every_state_transition(spawn, harness):
    state, already = SimulationState, SetSimulationState.Response.ALREADY_IN_TARGET_STATE
    # Paced: playing as fast as possible would flood this reader with more than it takes
    # in the test's deadlines on a busy machine.
    proc = start(spawn, harness, '--paused', '--ros-args', '-p', 'real_time_factor:=1.0',
                 '-p', 'initial_angle:=0.25', '-p', 'step_count:=1')
    # Started paused: stopped, at its start.
    assert harness.state() == state.STATE_STOPPED
    assert harness.set_state(state.STATE_STOPPED).result == already
    # STOPPED -> PAUSED: paused there, not a step taken (the next is the flapper's first).
    assert harness.set_state(state.STATE_PAUSED).result == Result.RESULT_OK
    assert harness.state() == state.STATE_PAUSED
    assert harness.set_state(state.STATE_PAUSED).result == already
    t, clock = harness.step_once()
    assert t == pytest.approx(0.001)
    # PAUSED -> STOPPED: reset, the clock going on.
    assert harness.set_state(state.STATE_STOPPED).result == Result.RESULT_OK
    assert harness.state() == state.STATE_STOPPED
    assert harness.step_once() == (pytest.approx(0.001), clock + MS)
    assert harness.state() == state.STATE_PAUSED  # a step leaves STOPPED
    clock += MS
    # PAUSED -> PLAYING: the clock runs.
    assert harness.set_state(state.STATE_PLAYING).result == Result.RESULT_OK
    assert harness.state() == state.STATE_PLAYING
    assert harness.set_state(state.STATE_PLAYING).result == already
    harness.spin_until(lambda: harness.stamps_from(clock + 100 * MS))
    # PLAYING -> PAUSED: ~/step is accepted again, from where it paused.
    assert harness.set_state(state.STATE_PAUSED).result == Result.RESULT_OK
    assert harness.state() == state.STATE_PAUSED
    assert harness.step_once()[0] > 0.1
    # PLAYING -> STOPPED: paused and reset, the initial angle published at the reset.
    assert harness.set_state(state.STATE_PLAYING).result == Result.RESULT_OK
    assert harness.set_state(state.STATE_STOPPED).result == Result.RESULT_OK
    assert harness.state() == state.STATE_STOPPED
    t, clock = harness.step_once()
    assert t == pytest.approx(0.001)
    assert harness.spin_until(lambda: [
        m for m in harness.received['/joint_states']
        if nanoseconds(m.header.stamp) == clock - MS and m.position[0] == 0.25])
    # STOPPED -> PLAYING.
    assert harness.set_state(state.STATE_STOPPED).result == Result.RESULT_OK
    assert harness.set_state(state.STATE_PLAYING).result == Result.RESULT_OK
    assert harness.state() == state.STATE_PLAYING
    # No world to load or unload here.
    assert harness.set_state(state.STATE_NO_WORLD).result == (
        SetSimulationState.Response.INCORRECT_TRANSITION)
    # PLAYING -> QUITTING: answered, then a clean exit.
    assert harness.set_state(state.STATE_QUITTING).result == Result.RESULT_OK
    assert proc.wait(timeout=60) == 0
    log = proc.log_path.read_text()
    assert 'Traceback' not in log
    assert 'SetSimulationState QUITTING' in log


def test_step_simulation_takes_exactly_the_steps(spawn, harness):
    start(spawn, harness, '--paused', '--ros-args', *FAST, *EVERY_STEP, '-p', 'step_count:=1')
    clock = harness.clock_ns()
    for steps in (1, 7, 250):
        result = harness.step(steps)
        assert result.result == Result.RESULT_OK, result.error_message
        # Published as running would: one state per step, on the 1 ms grid, and the clock.
        expected = list(range(clock + MS, clock + steps * MS + 1, MS))
        harness.spin_until(lambda: harness.stamps_from(clock)[-1:] == expected[-1:])
        assert harness.stamps_from(clock) == expected
        harness.spin_until(lambda: harness.last_clock_ns() == clock + steps * MS)
        assert harness.clock_ns() == clock + (steps + 1) * MS
        clock += (steps + 1) * MS
    # Not paused: refused with the reason, not a step taken.
    assert harness.set_state(SimulationState.STATE_PLAYING).result == Result.RESULT_OK
    result = harness.step(5)
    assert result.result == Result.RESULT_OPERATION_FAILED
    assert 'not paused' in result.error_message


def test_simulate_steps_feedback_and_cancel(spawn, harness):
    start(spawn, harness, '--paused', '--ros-args', *FAST, *EVERY_STEP, '-p', 'step_count:=1')
    clock = harness.clock_ns()
    feedback: list = []
    handle = harness.send_goal(40, feedback)
    # Feedback after every step: completed and remaining, in order, to the end.  (Awaited
    # before the result: the client drops a goal's feedback once it has the result.)
    harness.spin_until(lambda: feedback and feedback[-1].feedback.completed_steps == 40)
    assert [(f.feedback.completed_steps, f.feedback.remaining_steps) for f in feedback] == [
        (k, 40 - k) for k in range(1, 41)]
    response = harness.result(handle)
    assert response.status == GoalStatus.STATUS_SUCCEEDED
    assert response.result.result.result == Result.RESULT_OK
    expected = list(range(clock + MS, clock + 40 * MS + 1, MS))
    harness.spin_until(lambda: harness.stamps_from(clock)[-1:] == expected[-1:])
    assert harness.stamps_from(clock) == expected
    assert harness.clock_ns() == clock + 41 * MS
    clock += 41 * MS

    # A long goal, cancelled: it stops at the next step, the result says where.
    feedback.clear()
    handle = harness.send_goal(100_000_000, feedback)
    harness.spin_until(lambda: feedback)
    cancel = handle.cancel_goal_async()
    harness.spin_until(cancel.done)
    assert len(cancel.result().goals_canceling) == 1
    response = harness.result(handle)
    assert response.status == GoalStatus.STATUS_CANCELED
    message = response.result.result.error_message
    taken = int(re.match(r'advanced (\d+) of 100000000 steps .*: cancelled', message)[1])
    assert 0 < taken < 100_000_000
    completed = [f.feedback.completed_steps for f in feedback]
    assert completed == list(range(1, len(completed) + 1)) and completed[-1] <= taken
    assert harness.state() == SimulationState.STATE_PAUSED
    assert harness.clock_ns() == clock + (taken + 1) * MS  # not a step after the cancel

    # Playing: aborted with the reason.
    assert harness.set_state(SimulationState.STATE_PLAYING).result == Result.RESULT_OK
    response = harness.result(harness.send_goal(5, feedback))
    assert response.status == GoalStatus.STATUS_ABORTED
    assert response.result.result.result == Result.RESULT_OPERATION_FAILED
    assert 'not paused' in response.result.result.error_message


def test_reset_scopes(spawn, harness):
    start(spawn, harness, '--paused', '--ros-args', *FAST, '-p', 'step_count:=10')
    scopes = ResetSimulation.Request
    for scope in (scopes.SCOPE_DEFAULT, scopes.SCOPE_ALL, scopes.SCOPE_STATE):
        harness.stepped()
        t, clock = harness.stepped()
        assert t == pytest.approx(0.02)
        result = harness.reset(scope)
        assert result.result == Result.RESULT_OK, result.error_message
        # Back at the flapper's start; the clock went on.
        t, after = harness.stepped()
        assert (t, after) == (pytest.approx(0.01), pytest.approx(clock + 0.01))
        assert harness.reset(scope).result == Result.RESULT_OK
    # The clock never goes back, and nothing is spawned: refused, the flapper untouched.
    harness.stepped()
    for scope in (scopes.SCOPE_TIME, scopes.SCOPE_SPAWNED, scopes.SCOPE_TIME | scopes.SCOPE_STATE):
        result = harness.reset(scope)
        assert result.result == Result.RESULT_FEATURE_UNSUPPORTED
        assert 'SCOPE_' in result.error_message
    assert harness.stepped()[0] == pytest.approx(0.02)


def test_without_the_interfaces_the_node_runs_and_says_so_once(spawn, ros_env, tmp_path,
                                                               harness):
    # A simulation_interfaces that cannot be imported, ahead of the installed one.
    hidden = tmp_path / 'hidden' / 'simulation_interfaces'
    hidden.mkdir(parents=True)
    (hidden / '__init__.py').write_text("raise ImportError('hidden by the test')\n")
    proc = spawn('sim', '--paused', '--ros-args', *FAST,
                 env=dict(ros_env, PYTHONPATH=str(hidden.parent)))
    assert harness.get('medium') == {'medium': 'granular'}
    assert harness.trigger('step').success

    def services() -> list[str]:
        return [name for name, _ in harness.endpoints('service', NODE[1:])]
    harness.spin_until(lambda: f'{NODE}/step' in services())
    assert not [name for name in services() if 'simulation' in name]
    log = proc.log_path.read_text()
    assert log.count('simulation_interfaces is not available (hidden by the test)') == 1, log
    assert proc.poll() is None
