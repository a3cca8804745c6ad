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
The ``sim`` node's parameters: coerced (pre-set), validated (on-set), applied (post-set).

:class:`SimParameters` is the layer of :class:`~flapper_ros.nodes.sim_node.SimNode` over its
stepping (:class:`~flapper_ros.nodes.sim_stepping.SimStepping`) that holds the three stages
of rclpy's parameter callbacks and what they need: each ``SetParameters`` request judged as
one batch (:meth:`SimParameters.set_parameters_in_order`), the orbit of a new chain found
in the background before it is validated, the stepper of a new number of links built while
validating, and the change put in force from the next step on.  :func:`descriptor` makes
the ``ParameterDescriptor`` of a row of the parameter table.
"""

from __future__ import annotations

import copy
from typing import Any

from flapper_ros.core import jit
from flapper_ros.core.chain import kernels as chain_kernels
from flapper_ros.core.parameter_batch import BatchVerdict, judge_batch
from flapper_ros.core.parameters import BY_NAME, checked, Parameter as Row, PARAMETERS
from flapper_ros.core.sim_readings import takes_commands, warm_up
from flapper_ros.core.sim_settings import AnyStepper, SimSettings
from flapper_ros.core.stepper import SolverError
from flapper_ros.nodes.rclpy_internals import double_array
from flapper_ros.nodes.sim_messages import NS_PER_S
from flapper_ros.nodes.sim_stepping import exclusive, SimStepping
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from std_msgs.msg import Float64


def descriptor(row: Row) -> ParameterDescriptor:
    """Build the ``ParameterDescriptor`` of one row of the parameter table."""
    unit = f' [{row.unit}]' if row.unit else ''
    desc = ParameterDescriptor(description=row.description + unit,
                               additional_constraints=row.rule())
    if row.kind in (float, list):
        # For an array, the range of each item (as rclcpp reads it; rclpy leaves it to us).
        desc.floating_point_range = [FloatingPointRange(
            from_value=row.minimum, to_value=row.maximum, step=0.0)]
    elif row.kind is int:
        assert row.minimum is not None and row.maximum is not None  # integer rows are bounded
        desc.integer_range = [IntegerRange(
            from_value=int(row.minimum), to_value=int(row.maximum), step=1)]
    return desc


class SimParameters(SimStepping):
    """The parameter callbacks of :class:`~flapper_ros.nodes.sim_node.SimNode`."""

    def _warm_up(self) -> None:
        # The compiled kernels load on their first call (about a second); take that on a
        # scratch copy now, before pacing starts, not in the first paced steps.
        scratch, dt = copy.deepcopy(self._stepper), self._settings.time_step
        try:
            warm_up(scratch, dt)
        except SolverError:
            pass  # the real run will meet it and fault with the reason

    def _values(self) -> dict[str, Any]:
        return {row.name: (self.get_parameter(row.name).value
                           if self.has_parameter(row.name) else row.default)
                for row in PARAMETERS}

    def _coerce(self, parameters: list[Parameter]) -> list[Parameter]:
        # So that `ros2 param set /flapper_sim stiffness 2` sets 2.0, and an array parameter
        # takes [] and [1, 2] (a byte and an integer array to rclpy) as double arrays.
        coerced = []
        for p in parameters:
            kind = BY_NAME[p.name].kind if p.name in BY_NAME else None
            if kind is float and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif kind is list:
                p = double_array(p)
            coerced.append(p)
        return coerced

    def set_parameters_in_order(self, parameters: list[Parameter]) -> list[SetParametersResult]:
        """
        Set ``parameters`` one by one, as rclpy's SetParameters service does, as one batch.

        Each parameter's own rule is checked alone (a value that breaks it is refused
        alone); the rules between parameters on the rest together, with the values in force
        (:func:`~flapper_ros.core.parameter_batch.judge_batch`).  So a batch valid as a whole
        is set entirely, in any order, and they are applied with the parameter that makes
        them valid (see :meth:`_apply`); one invalid as a whole is refused, each parameter
        told whether it broke a rule or was refused with the one that did, and the log says
        which value to change.
        """
        verdict = self._judge(parameters)
        results = []
        for k, parameter in enumerate(parameters):
            self._ahead = parameters[k + 1:]
            self._verdict = verdict.reasons.get(parameter.name)
            try:
                result = self.set_parameters_atomically([parameter])
            except ParameterNotDeclaredException as err:
                result = SetParametersResult(successful=False, reason=str(err))
            finally:
                self._ahead, self._verdict = [], None
            results.append(result)
        alone = [f'{p.name}: {r.reason}' for p, r in zip(parameters, results)
                 if not r.successful and p.name not in verdict.reasons]
        if verdict.summary or alone:
            self.get_logger().warning('set_parameters ' + '; '.join(
                ([verdict.summary] if verdict.summary else []) + [f'refused {a}' for a in alone]))
        return results

    def _judge(self, parameters: list[Parameter]) -> BatchVerdict:
        """Judge the parameters of a batch that pass their own rules, together."""
        valid = {}
        for p in self._coerce(parameters):
            try:
                if self.has_parameter(p.name):
                    valid[p.name] = checked(p.name, p.value)
            except (KeyError, ValueError):
                pass  # undeclared or invalid on its own: refused alone
        return judge_batch(self._values(), valid, SimSettings.from_values)

    async def _prepare(self, parameters: list[Parameter]) -> None:
        """
        Find the orbit of a chain that a setting request leads to, in the background.

        Awaited by the setting services before they set ``parameters``: a change of
        ``links`` builds the new chain's stepper while it is validated (see :meth:`_build`),
        and its orbit is found here first, within the orbit time limit, while the node
        serves everything else.
        """
        values = self._values()
        for p in self._coerce(parameters):
            try:
                values[p.name] = checked(p.name, p.value)
            except (KeyError, ValueError):
                pass  # refused when it is set
        try:
            settings = SimSettings.from_values(values)
        except ValueError:
            return  # refused when it is set
        if settings.links != self._settings.links:
            await self._orbits.prepare(settings.orbit_chain)

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        # An array declared by its type is unset for a moment (see declare_double_array).
        ours = {p.name: p.value for p in parameters
                if p.name in BY_NAME and p.type_ != Parameter.Type.NOT_SET}
        try:
            for name, value in ours.items():
                checked(name, value)
            if self._verdict is not None:
                # Refused with its batch (see set_parameters_in_order), in its own words.
                return SetParametersResult(successful=False, reason=self._verdict)
            if hasattr(self, '_stepper') and len(ours) > 1 and not self._ahead:
                # SetParametersAtomically: one result for all, so one reason that names
                # each parameter's part (ros2 param load sends SetParameters instead).
                verdict = judge_batch(self._values(), ours, SimSettings.from_values)
                if verdict.summary:
                    self.get_logger().warning(f'set_parameters_atomically {verdict.summary}')
                    return SetParametersResult(successful=False, reason=verdict.summary)
            if hasattr(self, '_stepper'):
                # Declaration checks one parameter at a time; the rules between them follow
                # in __init__. After it, check them at the values the batch leads to.
                ahead = {}
                for p in self._coerce(self._ahead):
                    try:
                        ahead[p.name] = checked(p.name, p.value)
                    except (KeyError, ValueError):
                        pass  # undeclared or invalid on its own: it will be refused
                self._build(SimSettings.from_values({**self._values(), **ours, **ahead}))
        except (ValueError, SolverError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _new_stepper(self, settings: SimSettings, locked: bool = False) -> AnyStepper:
        """
        Return ``settings.stepper()``, first saying so if a chain's kernels must load.

        :param locked: the caller holds the node's lock, which the kernels thread needs to
            put the sim's kernels in place: they are not waited for then (see below).
        """
        if settings.links > 1:
            # A chain interpreted is tens of times slower (sim_kernels.py): compiled, after
            # the sim's own kernels (mostly in place already: its orbit's search waited).
            if not locked:
                self._kernels.wait(lambda: not self.context.ok())
            jit.compile_now()
        if settings.links > 1 and not jit.compiled(chain_kernels.chain_radau):
            # A minute or more with no sign of life otherwise (numba's cache is cold).
            self.get_logger().info(
                'loading the chain kernels: the first chain after an install compiles them '
                '(numba), which takes a minute or more')
        return settings.stepper()

    def _build(self, settings: SimSettings) -> None:
        """
        Build the stepper of a new number of links now, for :meth:`_apply_settings`.

        So a chain the core cannot start is refused, with the core's reason.

        :raises SolverError: if the core finds no state to start that chain from.
        """
        model = settings.model
        if (settings.links, settings.drive_source) == (
                self._settings.links, self._settings.drive_source) or (
                self._built is not None and self._built[0] == model):
            return
        self._orbits.check(settings.orbit_chain)  # found by _prepare, or here within its limit
        stepper = self._new_stepper(settings)
        try:
            # Its kernels load here, too, and a soft chain's first snap is worked out.
            warm_up(copy.deepcopy(stepper), settings.time_step)
        except SolverError as err:
            raise SolverError(f'links = {settings.links} cannot start: {err}') from None
        self._built = (model, stepper)

    @exclusive
    def _apply(self, parameters: list[Parameter]) -> None:
        try:
            settings = SimSettings.from_values(self._values())
        except ValueError:
            # Valid only with parameters later in this batch (checked in _validate): the
            # one that completes it applies them all.
            return
        self._apply_settings(settings)

    def _apply_settings(self, new: SimSettings) -> None:
        """Put accepted, consistent settings in force from the next step on."""
        old = self._settings
        self._settings = new
        if (new.links, new.drive_source) != (old.links, old.drive_source):
            self._restart(old.links)
        elif new.model != self._model:
            try:
                new.reconfigure(self._stepper)
            except SolverError as err:
                # The new torque balance has no solution at the present angle; the stepper
                # keeps the old parameters, and ~/reset starts afresh with the new ones.
                self._set_fault(f'cannot apply the new parameters at {self._state()}: {err}')
            else:
                self._model = new.model
                self._log_config()
        if (new.time_step, new.publish_rate, new.real_time_factor) != (
                old.time_step, old.publish_rate, old.real_time_factor):
            self._retime()
        self._messages.frame_id = new.frame_id
        if new.publish_clock != old.publish_clock:
            self._offer_clock()
        self._publish_parameters()

    def _command(self, name: str):
        def on_command(msg: Float64) -> None:
            result = self.set_parameters([Parameter(name, Parameter.Type.DOUBLE, msg.data)])[0]
            if not result.successful:
                self.get_logger().warning(f'~/{name}_cmd {msg.data!r} rejected: {result.reason}',
                                          throttle_duration_sec=1.0)
        return on_command

    def _offer_drive(self, stamp_ns: int | None, position: float,
                     velocity: float | None) -> str | None:
        """Pass a ``~/joint_commands`` sample to a commanded stepper (under the lock)."""
        stepper = self._stepper
        if not takes_commands(stepper):
            return 'drive_source is waveform: set drive_source command to follow commands'
        # The stepper's time is the clock's since the last reset (or restart).
        stamp = None if stamp_ns is None else (
            (stamp_ns - self._clock_ns) / NS_PER_S + stepper.time)
        commanded: Any = stepper  # takes_commands: a CommandedStepper
        return commanded.offer(stamp, position, velocity)

    def _restart(self, old_links: int) -> None:
        """
        Start the flapper of a new number of links afresh, as ~/reset does; the clock goes on.

        A chain's state does not map onto one of other N: the new one starts from its own
        initial state (time 0: phase 0 and ``initial_angle``, or a granular chain on its
        periodic orbit at the turning point), in force from the present clock.
        """
        new = self._settings
        built, self._built = self._built, None
        try:
            # Built when validated; not if the request goes on to change more (its links
            # are applied first, with the profile in force until the rest applies).
            stepper = built[1] if built is not None and built[0] == new.model else (
                self._new_stepper(new, locked=True))  # in _apply
        except SolverError as err:
            self._set_fault(f'links = {new.links} cannot start: {err}')
            return
        retired, self._stepper, self._model = self._stepper, stepper, new.model
        retired.close()
        self._joint_names = new.joint_names
        self._index = 0
        self._periods = self._stepper.periods
        self._fault = None  # as after ~/reset
        self.get_logger().info(f'links {old_links} -> {new.links}, drive_source '
                               f'{new.drive_source}: the flapper restarts from its initial '
                               f'state, {self._when()}')
        self._log_config()
        # Building it may have taken a while: pacing starts again, nothing to catch up.
        self._resume_timer()
        self._publish_state()
