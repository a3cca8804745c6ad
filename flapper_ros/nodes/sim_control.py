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
The ROS 2 ``simulation_interfaces`` standard on ``flapper_sim``, as Gazebo names it.

Gazebo's ``/gzserver/step_simulation`` is ``/flapper_sim/step_simulation`` here, and so on:
``~/get_simulator_features``, ``~/get_simulation_state``, ``~/set_simulation_state``,
``~/reset_simulation``, ``~/step_simulation`` (services) and ``~/simulate_steps`` (action),
with the definitions of the Jazzy release (``interfaces/simulation_interfaces`` carries the
subset used, for machines without ROS).  They are built on the node's own ``~/pause``,
``~/step`` and ``~/reset``, which keep working:

- States: PLAYING is running; PAUSED is paused; STOPPED is paused and reset, what a node
  started with ``--paused`` is in until it first steps or plays; QUITTING answers, then the
  node stops as on SIGINT (exit code 0).  A fault pauses the node: it reports PAUSED with
  the fault in ``result.error_message``, and PLAYING is refused until a reset.
- ``ResetSimulation``: the flapper back at the start of its drive (its time 0) and
  ``initial_angle``, as ``~/reset``, for ``SCOPE_DEFAULT``, ``SCOPE_ALL`` and
  ``SCOPE_STATE``.  ``/clock`` goes on (it never goes back: ``use_sim_time`` readers and
  bags rely on that), so ``SCOPE_TIME`` alone, and ``SCOPE_SPAWNED`` (nothing is spawned
  here), get ``RESULT_FEATURE_UNSUPPORTED``.
- ``StepSimulation`` and ``SimulateSteps``: exactly ``steps`` integration steps while paused
  (or stopped), publishing as running would, in slices between which the executor serves
  everything else (as ``~/step``); refused with ``RESULT_OPERATION_FAILED`` and a message
  while playing or while another step request runs.  The action publishes feedback (steps
  completed and remaining) after every step and honours a cancel before the next step
  after the executor has taken it, at the end of the slice in progress.

Where ``simulation_interfaces`` cannot be imported the node runs without them and says so
once in its log.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any, TYPE_CHECKING

from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSProfile
from std_srvs.srv import SetBool, Trigger

if TYPE_CHECKING:
    from flapper_ros.nodes.sim_node import SimNode

# Feedback after every step comes faster than a client in Python takes it: the writer keeps
# the last 1000 (the standard's default, 10, drops what a slow reader has not acknowledged).
FEEDBACK_QOS = QoSProfile(depth=1000)

# After answering QUITTING, the node waits this long [wall s] before it stops, so that the
# answer leaves before the process does.
QUIT_DELAY = 0.5


def serve_simulation_interfaces(node: SimNode) -> SimulationControl | None:
    """Offer the standard's services and action on ``node``; None (logged) without them."""
    try:
        modules = [importlib.import_module(f'simulation_interfaces.{kind}')
                   for kind in ('msg', 'srv', 'action')]
        return SimulationControl(node, *modules)
    except ImportError as err:  # not installed, or its type support does not load
        node.get_logger().warning(
            f'simulation_interfaces is not available ({err}): its services are not offered; '
            f'~/pause, ~/step and ~/reset are')
        return None


class SimulationControl:
    """The standard's services and action, on the node's pause, step and reset."""

    def __init__(self, node: SimNode, msg: ModuleType, srv: ModuleType,
                 action: ModuleType) -> None:
        self._node = node
        self._msg, self._srv, self._steps = msg, srv, action.SimulateSteps
        state = msg.SimulationState
        self._names = {state.STATE_STOPPED: 'STOPPED', state.STATE_PLAYING: 'PLAYING',
                       state.STATE_PAUSED: 'PAUSED', state.STATE_QUITTING: 'QUITTING'}
        # Stopped = paused at a reset state: the clock [ns] at which it stopped, while no
        # step has been taken since (None once played, stepped or set to PAUSED).
        self._stopped_at: int | None = None if node._running() else node._clock_ns
        self._quit_timer: Any = None
        for kind, name, callback in (
                (srv.GetSimulatorFeatures, 'get_simulator_features', self._on_features),
                (srv.GetSimulationState, 'get_simulation_state', self._on_get_state),
                (srv.SetSimulationState, 'set_simulation_state', self._on_set_state),
                (srv.ResetSimulation, 'reset_simulation', self._on_reset)):
            # A reset awaits the orbit of a granular chain, found in the background: with
            # ~/reset and the setting services, in the node's group for what reconfigures it.
            resets = callback in (self._on_set_state, self._on_reset)
            node.create_service(kind, f'~/{name}', callback,
                                callback_group=node._configuring if resets else None)
        # Stepping takes turns with the executor, as ~/step: a group of its own (see SimNode).
        stepping = ReentrantCallbackGroup()
        node.create_service(srv.StepSimulation, '~/step_simulation', self._on_step,
                            callback_group=stepping)
        self._action = ActionServer(node, action.SimulateSteps, '~/simulate_steps',
                                    execute_callback=self._execute_steps,
                                    cancel_callback=lambda _goal: CancelResponse.ACCEPT,
                                    callback_group=stepping,
                                    feedback_pub_qos_profile=FEEDBACK_QOS)

    def features(self) -> list[int]:
        """Return what works here, as ``SimulatorFeatures`` values (each tested)."""
        f = self._msg.SimulatorFeatures
        return [f.SIMULATION_RESET, f.SIMULATION_RESET_STATE, f.SIMULATION_STATE_GETTING,
                f.SIMULATION_STATE_SETTING, f.SIMULATION_STATE_PAUSE,
                f.STEP_SIMULATION_SINGLE, f.STEP_SIMULATION_MULTIPLE,
                f.STEP_SIMULATION_ACTION]

    def state(self) -> int:
        """Return the ``SimulationState`` value the node is in."""
        node, state = self._node, self._msg.SimulationState
        if self._quit_timer is not None:
            return state.STATE_QUITTING
        if node._running():
            self._stopped_at = None
            return state.STATE_PLAYING
        if self._stopped_at is not None and self._stopped_at == node._clock_ns:
            return state.STATE_STOPPED
        self._stopped_at = None
        return state.STATE_PAUSED

    @staticmethod
    def _result(result: Any, code: int, message: str = '') -> None:
        result.result, result.error_message = code, message

    # Services.

    def _on_features(self, request: Any, response: Any) -> Any:
        response.features.features = self.features()
        response.features.custom_info = (
            'flapper_ros flapper_sim: reset puts the flapper back at the start of its drive '
            'and initial_angle (SCOPE_DEFAULT, SCOPE_ALL, SCOPE_STATE); /clock never goes back '
            '(SCOPE_TIME unsupported); no entities, spawning or worlds')
        return response

    def _on_get_state(self, request: Any, response: Any) -> Any:
        with self._node._alarm.exclusive():
            response.state.state = self.state()
            fault = self._node._fault
        self._result(response.result, self._msg.Result.RESULT_OK,
                     f'faulted: {fault}; reset to recover' if fault else '')
        return response

    async def _on_set_state(self, request: Any, response: Any) -> Any:
        node, state = self._node, self._msg.SimulationState
        srv = self._srv.SetSimulationState.Response  # its own result codes
        result, ok = response.result, self._msg.Result.RESULT_OK
        target = request.state.state
        with node._alarm.exclusive():
            current = self.state()
        name = self._names.get(target)
        if name is None:
            self._result(result, srv.INCORRECT_TRANSITION,
                         f'no transition to state {target} here (STOPPED, PLAYING, PAUSED or '
                         'QUITTING)')
        elif current == target:
            self._result(result, srv.ALREADY_IN_TARGET_STATE, f'already {name}')
        elif current == state.STATE_QUITTING:
            self._result(result, srv.INCORRECT_TRANSITION, 'quitting')
        elif target == state.STATE_PLAYING:
            answer = node._on_pause(SetBool.Request(data=False), SetBool.Response())
            if answer.success:
                self._result(result, ok)
            else:
                self._result(result, srv.STATE_TRANSITION_ERROR, answer.message)
        elif target == state.STATE_PAUSED:
            # From STOPPED: paused where it stopped, without a step.
            node._on_pause(SetBool.Request(data=True), SetBool.Response())
            self._stopped_at = None
            self._result(result, ok)
        elif target == state.STATE_STOPPED:
            node._on_pause(SetBool.Request(data=True), SetBool.Response())
            answer = await node._on_reset(Trigger.Request(), Trigger.Response())
            if answer.success:
                self._stopped_at = node._clock_ns
                self._result(result, ok)
            else:
                self._result(result, srv.STATE_TRANSITION_ERROR, answer.message)
        else:  # QUITTING: pause now, answer, then stop as on SIGINT
            node._on_pause(SetBool.Request(data=True), SetBool.Response())
            node.get_logger().info('SetSimulationState QUITTING: stopping')
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._quit_timer = node.create_timer(QUIT_DELAY, self._quit, clock=steady)
            self._result(result, ok)
        return response

    def _quit(self) -> None:
        self._node.destroy_timer(self._quit_timer)
        # Ends the executor's spin in main(), which then shuts the node down and exits 0.
        self._node.context.try_shutdown()

    async def _on_reset(self, request: Any, response: Any) -> Any:
        scopes = self._srv.ResetSimulation.Request
        scope, result = request.scope, response.result
        if scope not in (scopes.SCOPE_DEFAULT, scopes.SCOPE_ALL, scopes.SCOPE_STATE):
            unsupported = [name for name in ('SCOPE_TIME', 'SCOPE_SPAWNED')
                           if scope & getattr(scopes, name)]
            self._result(result, self._msg.Result.RESULT_FEATURE_UNSUPPORTED,
                         f'scope {scope} ({", ".join(unsupported) or "unknown bits"}): '
                         'only SCOPE_STATE, SCOPE_DEFAULT or SCOPE_ALL; /clock never goes back '
                         'and nothing is spawned here')
            return response
        node = self._node
        stopped = self.state() == self._msg.SimulationState.STATE_STOPPED
        answer = await node._on_reset(Trigger.Request(), Trigger.Response())
        if not answer.success:
            self._result(result, self._msg.Result.RESULT_OPERATION_FAILED, answer.message)
            return response
        if stopped:
            self._stopped_at = node._clock_ns  # still at a reset state
        self._result(result, self._msg.Result.RESULT_OK)
        return response

    def _refusal(self) -> str | None:
        """Return why stepping cannot start now, or None."""
        node = self._node
        if self._quit_timer is not None:
            return 'quitting'
        if node._running():
            return 'the simulation is not paused: set STATE_PAUSED first'
        if node._hold.holding:  # --wait-for: no step before the readers are matched
            return f'time is held at 0 until matched: {node._hold.status()}'
        if node._step_job is not None:
            return 'another step request is still running'
        if node._fault is not None:
            return f'faulted: {node._fault}; reset first'
        return None

    async def _on_step(self, request: Any, response: Any) -> Any:
        failed = self._msg.Result.RESULT_OPERATION_FAILED
        refusal = self._refusal()
        if refusal is not None:
            self._result(response.result, failed, refusal)
            return response
        done, message = await self._node.step_paused(request.steps)
        self._result(response.result, self._msg.Result.RESULT_OK if done == request.steps
                     else failed, '' if done == request.steps else message)
        return response

    async def _execute_steps(self, goal: Any) -> Any:
        result = self._steps.Result()
        failed = self._msg.Result.RESULT_OPERATION_FAILED
        refusal = self._refusal()
        if refusal is not None:
            goal.abort()
            self._result(result.result, failed, refusal)
            return result
        steps = goal.request.steps
        feedback = self._steps.Feedback()

        def each(done: int) -> None:
            feedback.completed_steps, feedback.remaining_steps = done, steps - done
            goal.publish_feedback(feedback)

        done, message = await self._node.step_paused(
            steps, each=each, cancelled=lambda: goal.is_cancel_requested)
        if done == steps:
            goal.succeed()
            self._result(result.result, self._msg.Result.RESULT_OK)
        elif goal.is_cancel_requested:
            goal.canceled()
            self._result(result.result, failed, message)
        else:
            goal.abort()
            self._result(result.result, failed, message)
        return result
