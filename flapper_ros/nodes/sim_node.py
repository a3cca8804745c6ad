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

# Size: one node class, whose parameter callbacks, stepping and services share its state
# under one lock; its ROS-free parts, pacing and command line are modules of their own.

"""
The ``sim`` node ``flapper_sim``: the flapper integrated on a timer, published as ROS messages.

Start it with ``ros2 run flapper_ros sim`` or ``flapper sim`` (same arguments, ``--ros-args``
included; ``--paused`` starts it paused; ``--wait-for TOPIC[:COUNT] ...`` holds time at 0
until those topics have their subscribers matched, :mod:`flapper_ros.nodes.start_hold`, so
a recorder started for it gets the run from its first step).  The physics is the core's
:class:`~flapper_ros.core.stepper.Stepper` for ``links`` = 1, the paper's rod on one spring,
and :class:`~flapper_ros.core.chain.ChainStepper` for an N-link chain; this node only paces
it and publishes its state.

About 1100 lines, over the package's 600: the node is one class whose parameter callbacks,
stepping and services share its state under one lock; its ROS-free parts are elsewhere
(:mod:`flapper_ros.core.sim_settings`, :mod:`flapper_ros.core.sim_readings`), as are its
pacing (:mod:`flapper_ros.nodes.sim_pacing`) and its command line
(:mod:`flapper_ros.nodes.sim`).

Parameters are the rows of :data:`flapper_ros.core.parameters.PARAMETERS`, each with its unit,
range and rule in its descriptor, all changeable at runtime.  A value outside its range is
refused in rclpy's words (``Parameter NAME out of range Min: ..., Max: ..., value: ...``,
exclusive bounds marked).  The values are then checked together, with the model's own
domain (:class:`~flapper_ros.core.parameters.FlapperConfig`: the scales, ``b`` and ``K``
within the floats, ``K <= 1e12``) and the clock's rules: ``publish_rate * time_step <= 1``,
at least 20 and at most 1e9 steps per period, and the driven end moving at most one rod
length per step.  Within one ``SetParameters`` request (``ros2 param load`` sends a whole
file as one) each parameter is checked against the values the rest of the request leads
to, so a file valid as a whole loads entirely and the values in force are never invalid.
A change is applied from the next step on, phase-continuously.  An integer is accepted for
a floating-point parameter.  The derived ``b`` and ``K`` are in the diagnostics and logged
on every change.

The chain: ``links`` (1 to 200) and ``stiffness_profile`` (empty, or one factor > 0 per link;
spring i is ``N * stiffness * stiffness_profile[i]``, see :mod:`flapper_ros.core.chain`), the
sine drive only.  A change of ``stiffness_profile`` (or of any physical parameter) keeps the
chain's angles and phase.  A change of ``links`` cannot (a state of N links is no state of
another N): the flapper restarts from its initial state as on ``~/reset`` (time 0, or a
granular chain on its periodic orbit at the turning point), in force from the present clock,
which goes on, and logged; the stepper of the new N is built while the change is validated,
so a chain the core cannot start is refused with the core's reason.  A granular chain's
orbit, which takes seconds for a soft one, is found outside the stepping's lock, on a change
of ``links`` and on ``~/reset``: the flapper goes on meanwhile.  It is found in a worker
thread within ``--orbit-time-limit`` seconds of CPU time
(:mod:`flapper_ros.nodes.sim_orbits`), and refused with the reason past it; the setting
services, ``~/reset`` and the command topics await it in a callback group of their own, so
the executor serves everything else.  With one link a one-element profile scales the one
spring.

Frame ``frame_id`` (default ``flapper_base``): origin at the mean hinge position, x along the
rod's rest direction, y along the actuation, z = x cross y (REP 103, SI units).

Publications (every stamp is simulated time, the time on ``/clock``):

- ``joint_states`` (``sensor_msgs/JointState``), the joints of ``urdf/flapper.urdf``:
  ``hinge`` (revolute about z): position theta [rad], velocity theta dot [rad/s], effort =
  torque of the spring on the rod [N m]; ``drive`` (prismatic along y): position of the
  driven end y0 sin(omega t) [m], its velocity [m/s], effort = force the actuator applies
  along y [N] (the rod is massless, so it balances the medium's: ``-force.y`` of
  ``~/thrust``).  With N links, ``hinge_0 ... hinge_{N-1}`` instead of ``hinge`` (the joints
  of ``flapper_urdf(links=N)``): joint i's angle, link i against link i - 1 (link 0 against
  the rest direction), its rate, and spring i's torque on link i
  (:func:`~flapper_ros.core.sim_readings.joint_values`).
- ``~/thrust`` (``geometry_msgs/WrenchStamped``): force of the medium on the rod or the whole
  chain [N] and its torque about the hinge (the driven end) [N m]; the paper's propulsive
  force is ``F = -<force.x>``.
- ``~/mean_thrust``: the same wrench averaged over each completed actuation period, once per
  period, stamped at the period's end (``force.x = -F``).
- ``/clock`` (``rosgraph_msgs/Clock``), unless ``publish_clock`` is false (then another
  source, Gazebo or ``ros2 bag play --clock``, may own it): paced, with every publication,
  at its stamp and before it; unpaced (``real_time_factor`` 0), once per batch of
  publications, at its newest stamp and before them (at 50 Hz of wall time or more, see
  ``SimNode._flush``); and after ``~/step``.  It starts at 0 and never goes back: ``~/reset``
  restarts the flapper (its own time, in the diagnostics, goes back to 0), not the clock.
- ``~/markers`` (``visualization_msgs/MarkerArray``): the rod (a line strip through the
  chain's joints) and an arrow for the medium's force, at most 30 per wall second (they
  are for the eye, not for the record).
- ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``), once per wall second: achieved
  publishing rate and real-time factor, lag, solver counters, ``links``, the profile, ``b``
  and ``K`` (a chain's: the filament's, ``config.K``), the run's id and start; stamped with
  simulated time, in ``frame_id``.
- ``~/parameters`` (``rcl_interfaces/ParameterEvent``, latched: transient local, depth 1):
  every parameter in ``new_parameters``, stamped with the simulated time from which that set
  applies; at start, after every accepted change and after ``~/reset``.  A recording that
  holds it knows the parameters in force at every step.  With them the read-only
  ``run_id`` and ``run_started`` (:mod:`flapper_ros.nodes.run_identity`), drawn at start:
  a recording that spans a restart of the node knows which run each set belongs to.

The publications of ``joint_states`` and ``~/thrust`` happen every
``round(1 / (publish_rate * time_step))`` steps, counted from the last reset; when that is
not exact the rate in effect is logged and in the diagnostics.

Command topics (``std_msgs/Float64``) ``~/amplitude_cmd`` and ``~/stiffness_cmd`` set the
parameter of that name, through the same validation, and show on ``/parameter_events``.
With ``drive_source`` command, ``~/joint_commands`` (``sensor_msgs/JointState`` of the
``drive`` joint) drives the driven end instead of the waveform: the core's
:class:`~flapper_ros.core.commanded.CommandedStepper`, fed by
:mod:`flapper_ros.nodes.drive_commands`.

Services: ``~/reset`` (``std_srvs/Trigger``) puts the flapper back at time 0 and
``initial_angle`` and clears a fault; ``~/pause`` (``std_srvs/SetBool``) pauses (true) or
resumes (false); ``~/step`` (``std_srvs/Trigger``), while paused, advances ``step_count``
integration steps (an integer parameter), publishing as running would; it runs in slices of
at most 0.05 wall s, between which the executor serves everything else (a ``~/reset``
stops it), and answers when done.  The same, as the ``simulation_interfaces`` standard
names it (``~/set_simulation_state``, ``~/step_simulation``, ``~/simulate_steps`` ...), is
:mod:`flapper_ros.nodes.sim_control`.

Time: simulated time advances only in whole steps of ``time_step``, so equal parameters give
equal published sequences.  ``real_time_factor`` 1 follows the wall clock, >1 runs faster, 0
as fast as possible.  The stepping and publishing run in a thread of their own, a one-shot
alarm (:class:`~flapper_ros.nodes.sim_pacing.PacingThread`) that sleeps to the wall instant
at which the next message falls due and is re-armed at the end of each tick, so each
message leaves when its simulated time is due on the wall; the executor's thread serves the
parameters, the services and the diagnostics, between two ticks (they share the node's
lock, which a waiting callback gets before the next tick).  Pacing starts when an executor
first spins the node.  Messages due faster than 1 kHz of wall time go out as many at a time
as fall due in 1 ms (:data:`MIN_TICK`).  Unpaced, a tick integrates for up to
:data:`TICK_BUDGET` and re-arms at once.  A thread of its own because it was the one design
measured that delivers 1 kHz (an rclpy timer in the executor, or rclpy's
``EventsExecutor``, did not; the figures are in ``bench/README.md``).  It runs at real-time
priority (the lowest ``SCHED_FIFO`` priority, which any real-time controller outranks)
while it is paced and busy less than half the time, because only that cuts the scheduler's
latency at the tail under load, and drops it when behind or unpaced (a real-time thread
flat out would starve the rest of the machine); where the OS refuses (``ulimit -r`` 0, no
``CAP_SYS_NICE``) it logs that once and goes on at normal priority.  A backlog is caught
up in whole steps up to :data:`MAX_LAG` wall seconds; beyond that the node gives up the
excess (``slipped`` in the diagnostics) instead of spiralling.  A solver failure or a
state beyond the model's own bounds (:meth:`~flapper_ros.core.stepper.Stepper.check_state`:
not finite, or an angle the torque balance cannot reach) pauses the node with an error in
the log and the diagnostics; ``~/reset`` recovers.  SIGINT and SIGTERM, once or repeated,
stop it cleanly with exit code 0.
"""

from __future__ import annotations

import copy
import functools
import math
import threading
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from flapper_ros.core.chain import kernels as chain_kernels
from flapper_ros.core.jit import compiled
from flapper_ros.core.medium import Medium
from flapper_ros.core.parameter_batch import BatchVerdict, judge_batch
from flapper_ros.core.parameters import BY_NAME, Parameter as Row, PARAMETERS
from flapper_ros.core.sim_readings import (advance, chain_points, finite, joint_values,
                                           state_text, stepper_b, stepper_K, takes_commands,
                                           warm_up)
from flapper_ros.core.sim_settings import AnyStepper, SimSettings
from flapper_ros.core.stepper import SolverError
from flapper_ros.nodes.background import Background
from flapper_ros.nodes.drive_commands import drive_diagnostics, DriveCommands
from flapper_ros.nodes.flow_control import RecorderGate, WAIT_POLL
from flapper_ros.nodes.rclpy_internals import (coerce_integer_overrides, declare_double_array,
                                               double_array, InOrderParameterService,
                                               raw_publisher)
from flapper_ros.nodes.run_identity import declare_run_identity
from flapper_ros.nodes.sim_control import serve_simulation_interfaces
from flapper_ros.nodes.sim_messages import (diagnostics, NS_PER_S, parameter_set, SimMessages,
                                            stamp)
from flapper_ros.nodes.sim_orbits import ORBIT_TIME_LIMIT, Orbits
from flapper_ros.nodes.sim_pacing import Pacer, PacingThread
from flapper_ros.nodes.start_hold import StartHold, WAIT_TIMEOUT
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterEvent, SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

NODE_NAME = 'flapper_sim'
# Longest a timer tick integrates before it lets the executor serve services [wall s].
TICK_BUDGET = 0.02
# Longest slice of a ~/step call between two turns of the executor [wall s].
STEP_SLICE = 0.05
# Wake-up bounds [wall s]: at most 1 kHz (messages due faster go out in bursts, as many as
# fall due in 1 ms), and at least 10 Hz so that pacing follows the wall promptly.
MIN_TICK, MAX_TICK = 0.001, 0.1
# Shortest re-arming delay [ns]: even "at once" leaves the executor's thread a moment.
MIN_REARM_NS = 20_000
# Most messages queued before they are published when unpaced (see SimNode._flush): a
# tenth of the history a reader of depth 1000 keeps, so that a burst never overruns it.
OUTBOX = 100
# Steps between two readings of the wall clock in a tick (a step takes 2 us or more).
CHECK_EVERY = 16
# Largest backlog caught up [wall s]; beyond it the excess is given up and reported.  A
# second covers the hiccups of a loaded machine (a process not scheduled for a few hundred
# milliseconds) without bursting for long after a real stall.
MAX_LAG = 1.0
MARKER_PERIOD = 1.0 / 30.0
DIAGNOSTICS_PERIOD = 1.0
# Data topics (joint_states, ~/thrust, ~/mean_thrust, /clock): reliable and volatile, the
# ROS convention for a stream (sensor data, /clock), so a reader that adapts its durability
# to the publisher's (ros2 topic echo, rosbag2, Foxglove, rqt) gets the present, not a
# replay of the past.  A reader that must have a run from its first step makes the sim
# hold time at 0 until it is matched (--wait-for, see start_hold).  The depth is the writer's
# window for resending to a matched reader that fell behind: 10000 messages, 10 s at 1 kHz,
# 100 s at the default 100 Hz.  Measured (unpaced at 1 kHz, a Python reader taking one
# message per executor turn, a loaded 2-core machine): 1000 lost 2419 and 13092 messages in
# 10 s runs, 10000 none; the sim's resident memory was the same within 4 MB (volatile keeps
# no history for late joiners; transient local at 10000 had cost 11 MB more).
DATA_QOS = QoSProfile(depth=10000, durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(depth=10, durability=DurabilityPolicy.VOLATILE)
# ~/parameters is state, not a stream: latched (transient local, depth 1), so a reader that
# matches later still gets the set in force, and only that.
PARAMETERS_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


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


def exclusive(method: Callable[..., Any]) -> Callable[..., Any]:
    """Run a callback of ``SimNode`` with the node's lock, between two ticks."""
    @functools.wraps(method)
    def locked(self: SimNode, *args: Any) -> Any:
        with self._alarm.exclusive():
            return method(self, *args)
    return locked


class SimNode(Node):
    """
    The flapper simulator: steps the core's :class:`Stepper` in a thread, and publishes it.

    :param paused: start paused (``~/step`` and ``~/pause`` then drive it).
    :param wait_for: hold time at 0 until these topics have this many subscribers matched
        (see :mod:`flapper_ros.nodes.start_hold`); ``~/pause`` and the hold both apply.
    :param wait_timeout: longest hold [wall s]; 0: for ever.
    :param wait_for_node: the node whose subscriptions must be among those matched.
    :param orbit_time_limit: CPU seconds a chain's start orbit may take to find (see
        :mod:`flapper_ros.nodes.sim_orbits`).
    :raises StartHoldError: if ``wait_for`` names a topic the node does not publish.
    """

    def __init__(self, *, paused: bool = False, wait_for: dict[str, int] | None = None,
                 wait_timeout: float = WAIT_TIMEOUT, wait_for_node: str | None = None,
                 orbit_time_limit: float = ORBIT_TIME_LIMIT,
                 **kwargs: Any) -> None:
        super().__init__(NODE_NAME, start_parameter_services=False, **kwargs)
        # What changes the settings or the stepper's model (the setting services, ~/reset,
        # the command topics) is in a group of its own, one at a time; these await the
        # orbits of chains found in the background, and meanwhile the default group (the
        # other parameter services, ~/pause, the diagnostics) is served.
        self._configuring = MutuallyExclusiveCallbackGroup()
        self._background = Background(self.create_guard_condition(lambda: None))
        self._orbits = Orbits(self._background, self.get_logger().info, orbit_time_limit)
        InOrderParameterService(self, self.set_parameters_in_order, self._prepare,
                                self._configuring)
        # The parameters of a SetParameters request after the one being set, and the reason
        # the one being set is refused with its batch, if it is (see
        # set_parameters_in_order); empty and None outside one.
        self._ahead: list[Parameter] = []
        self._verdict: str | None = None
        # Made once the parameters are declared; the on-set callback runs before that too.
        self._stepper: AnyStepper
        # A stepper built to validate a change of the chain's shape, for _apply to use.
        self._built: tuple[tuple, AnyStepper] | None = None
        self.add_pre_set_parameters_callback(self._coerce)
        self.add_on_set_parameters_callback(self._validate)
        coerce_integer_overrides(self, [row.name for row in PARAMETERS if row.kind is float])
        self.declare_parameters('', [(row.name, row.default, descriptor(row))
                                     for row in PARAMETERS if row.kind is not list])
        for row in PARAMETERS:
            if row.kind is list:
                declare_double_array(self, row.name, descriptor(row))
        # Which run this is: read-only, in every ~/parameters set and the diagnostics.
        self._identity = declare_run_identity(self)
        # Declaration checked each value on its own; now the rules between them.
        self._settings = SimSettings.from_values(self._values())
        self._orbits.find_now(self._settings.orbit_chain, self.context)
        self._stepper = self._new_stepper(self._settings)
        self._model = self._settings.model
        self._warm_up()
        self.add_post_set_parameters_callback(self._apply)

        self._messages = SimMessages(self._settings.frame_id)
        self._joint_names = self._settings.joint_names
        self._joint_pub = self.create_publisher(JointState, 'joint_states', DATA_QOS)
        self._thrust_pub = self.create_publisher(WrenchStamped, '~/thrust', DATA_QOS)
        self._mean_pub = self.create_publisher(WrenchStamped, '~/mean_thrust', DATA_QOS)
        self._clock_pub: Publisher | None = None
        self._offer_clock()
        self._marker_pub = self.create_publisher(MarkerArray, '~/markers', 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._parameters_pub = self.create_publisher(ParameterEvent, '~/parameters',
                                                     PARAMETERS_QOS)
        for name in ('amplitude', 'stiffness'):
            self.create_subscription(Float64, f'~/{name}_cmd', self._command(name), 10,
                                     callback_group=self._configuring)
        self.create_service(Trigger, '~/reset', self._on_reset,
                            callback_group=self._configuring)
        self.create_service(SetBool, '~/pause', self._on_pause)
        # ~/step runs as a coroutine that hands the executor back between slices.  A running
        # coroutine holds its callback group, so it has a group of its own: the default one
        # (parameter services, ~/pause, ~/reset) stays free; this guard condition wakes the
        # executor to resume it (see _next_turn).
        self.create_service(Trigger, '~/step', self._on_step,
                            callback_group=ReentrantCallbackGroup())
        self._turns: list[Future] = []
        # Unpaced, the recorders beside it bound how far ahead it may publish (see _tick).
        self._gate = RecorderGate(self, self._on_recorder_progress)
        self._wake = self.create_guard_condition(self._on_wake)
        self._step_job: object | None = None
        # Messages of the steps taken, not yet published: (publisher, message) (see _flush).
        self._outbox: list[tuple[Publisher, Any]] = []
        # Each publisher's C publish of serialised messages (see _flush).
        self._raw: dict[Publisher, Callable[[bytes], None]] = {}
        # Unpaced, the stamp of the newest set of messages in the outbox, whose /clock goes
        # out first when it is published (see _flush); None when there is none.
        self._batch_clock_ns: int | None = None

        # Sim time: integer nanoseconds since start, so stamps are exact and never go back.
        self._clock_ns = 0
        self._index = 0               # steps since the last reset
        self._periods = 0             # stepper.periods already published
        self._published = 0           # joint_states messages, for the achieved rate
        self._tick_cpu = 0.0          # the pacing thread's longest tick, in its CPU time [s]
        self._paused = paused
        self._fault: str | None = None
        self._pacer = Pacer(MAX_LAG)
        self._last_marker = -math.inf
        # The stepping and publishing run in a thread of their own (see PacingThread), from
        # the first turn of the executor that spins the node; everything they share with
        # the executor's callbacks is under this lock.
        self._lock = threading.RLock()
        self._crash: BaseException | None = None
        self._alarm = PacingThread(self._tick, self._lock, self._crashed)
        self._drive_commands = DriveCommands(self, self._offer_drive, self._lock)
        # Timers run on the steady clock: with use_sim_time they would wait on our own /clock.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._starter = self.create_timer(0.0, self._start_pacing, clock=steady)
        self._hold = StartHold(self, self._own_publishers, wait_for or {}, wait_timeout,
                               self._end_hold, wait_for_node)
        self._diag_window = (time.monotonic(), 0, 0)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady)
        self._retime()
        self._publish_parameters()
        self._publish_state()
        self._log_config()
        # The simulation_interfaces standard, on ~/pause, ~/step and ~/reset (sim_control.py).
        self._simulation = serve_simulation_interfaces(self)

    # Parameters: integers coerced (pre-set), validated (on-set), applied (post-set).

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
                    valid[p.name] = BY_NAME[p.name].check(p.value)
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
                values[p.name] = BY_NAME[p.name].check(p.value)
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
                BY_NAME[name].check(value)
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
                        ahead[p.name] = BY_NAME[p.name].check(p.value)
                    except (KeyError, ValueError):
                        pass  # undeclared or invalid on its own: it will be refused
                self._build(SimSettings.from_values({**self._values(), **ours, **ahead}))
        except (ValueError, SolverError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _new_stepper(self, settings: SimSettings) -> AnyStepper:
        """Return ``settings.stepper()``, first saying so if a chain's kernels must load."""
        if settings.links > 1 and not compiled(chain_kernels.chain_radau):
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
            copy.deepcopy(stepper).step(settings.time_step)  # its kernels load here, too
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
                self._new_stepper(new))
        except SolverError as err:
            self._set_fault(f'links = {new.links} cannot start: {err}')
            return
        self._stepper, self._model = stepper, new.model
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

    def _state(self) -> str:
        return state_text(self._stepper)

    def _log_config(self) -> None:
        settings = self._settings
        config = settings.config
        k_name = Medium(config.medium).k_name
        shape = ''
        if settings.links > 1 or settings.stiffness_profile:
            profile = list(settings.stiffness_profile) or 'uniform'
            shape = f', links = {settings.links}, stiffness profile {profile}'
        self.get_logger().info(f'{config.medium}: b = {stepper_b(self._stepper):.6g}, '
                               f'{k_name} = {stepper_K(self._stepper):.6g}{shape}')

    def _offer_clock(self) -> None:
        # With publish_clock false the publisher goes away too, so that the graph shows only
        # the other clock source on /clock.
        wanted = self._settings.publish_clock
        if wanted and self._clock_pub is None:
            self._clock_pub = self.create_publisher(ClockMsg, '/clock', DATA_QOS)
        elif not wanted and self._clock_pub is not None:
            self._gate.forget(self._clock_pub)
            self._raw.pop(self._clock_pub, None)
            self.destroy_publisher(self._clock_pub)
            self._clock_pub = None

    def _publish_clock(self) -> None:
        self._flush()
        if self._clock_pub is not None:
            self._clock_pub.publish(self._messages.clock(self._clock_ns))
            self._gate.count_one(self._clock_pub)

    # Stepping and publishing.

    def _retime(self) -> None:
        settings = self._settings
        # Stamps count from here as round(k time_step) in ns, k the steps since: exact to
        # half a nanosecond, with no drift from adding a rounded step k times.
        self._clock_base_ns, self._clock_steps = self._clock_ns, 0
        self._every = settings.steps_per_message
        effective = settings.effective_publish_rate
        if not math.isclose(effective, settings.publish_rate, rel_tol=1e-9):
            self.get_logger().warning(
                f'publish_rate {settings.publish_rate:g} Hz is not a whole number of steps of '
                f'{settings.time_step:g} s: publishing every {self._every} steps, '
                f'{effective:.6g} Hz of simulated time')
        self._step_s = settings.time_step
        # Messages per wall second, and how many go out at each wake (see _tick).
        wall_rate = settings.real_time_factor / (self._every * settings.time_step)
        self._messages_per_wake = max(1, math.ceil(MIN_TICK * wall_rate - 1e-9))
        # Paced, a backlog caught up goes out message by message between its steps, as due.
        self._outbox_size = OUTBOX if settings.real_time_factor == 0.0 else 1
        self._resume_timer()

    def _running(self) -> bool:
        return not self._paused and self._fault is None and not self._hold.holding

    def _own_publishers(self) -> dict[str, Publisher]:
        """Return the node's publishers by topic, for the start hold."""
        return {p.topic_name: p for p in (
            self._joint_pub, self._thrust_pub, self._mean_pub, self._clock_pub,
            self._marker_pub, self._diag_pub, self._parameters_pub) if p is not None}

    @exclusive
    def _end_hold(self) -> None:
        # The subscribers waited for are matched: the state at time 0 goes out, then the run.
        self._publish_state()
        self._resume_timer()

    def _resume_timer(self) -> None:
        settings = self._settings
        self._pacer.restart(None, settings.time_step, settings.real_time_factor)
        if self._running():
            self._rearm(MIN_TICK)  # the first tick starts pacing; it re-arms to the next
        else:
            self._alarm.cancel()

    def _tick(self) -> None:
        # The alarm is a one-shot, re-armed at the tick's end to the next wake.
        start = time.monotonic()
        pacer = self._pacer
        slipped = pacer.slipped
        due = pacer.due(start)
        if self._settings.real_time_factor == 0.0:
            # Unpaced: no further ahead of a recorder than its queues hold (flow_control).
            due = self._gate.steps(due, self._every - self._index % self._every, self._every)
            if due == 0:
                self._rearm(WAIT_POLL)  # or sooner, when the recorder's progress comes
                return
        if pacer.slipped > slipped:
            self.get_logger().warning(
                f'cannot keep up with real_time_factor {self._settings.real_time_factor:g}: '
                f'{pacer.slipped:.3g} s of simulated time given up so far',
                throttle_duration_sec=5.0)
        cpu = time.thread_time()
        done = self._take(due, start + TICK_BUDGET)
        self._flush()
        # Its own CPU time, which a loaded machine does not stretch as it does the wall's.
        self._tick_cpu = max(self._tick_cpu, time.thread_time() - cpu)
        pacer.took(done)
        if not self._running():
            return
        on_time = done == due and self._settings.real_time_factor > 0.0
        if on_time:
            delay = self._wake_at_next_message()
        else:
            # Unpaced, or behind (the tick's budget ran out): come back as soon as the
            # executor has served everything else.
            self._rearm(0.0)
        # Real-time priority only while keeping up with time to spare (busy less than half
        # the time): a thread behind, or flat out, would take a core from everything else.
        if self._alarm.prioritise(on_time and time.monotonic() - start < delay) is False:
            self.get_logger().info(
                'real-time scheduling (SCHED_FIFO) is not permitted here (ulimit -r is 0): '
                'pacing at normal priority, its wake-ups as late as the load makes them')

    def _take(self, count: int, deadline: float) -> int:
        """Take up to ``count`` steps, publishing what falls due, until ``deadline``."""
        done = 0
        check = CHECK_EVERY
        # A signal may shut the context down meanwhile; main() takes the failed publish for
        # the clean stop it is (context.ok() costs 5 us, too much to ask at every message).
        # The wall clock is read once per CHECK_EVERY steps: a step takes 2 us or more.
        while done < count and self._fault is None:
            done += self._advance(count - done)
            if done >= check:
                check = done + CHECK_EVERY
                if time.monotonic() > deadline:
                    break
        return done

    def _wake_at_next_message(self) -> float:
        """
        Re-arm the timer to the wall instant at which the next wake's messages fall due.

        A wake is one message, or as many as fit in :data:`MIN_TICK` when messages are due
        faster than that: each then leaves when its simulated time is due, not in bursts.
        Return the delay [wall s].
        """
        every = self._every
        to_message = every - self._index % every
        steps = to_message + (self._messages_per_wake - 1) * every
        delay = self._pacer.wall_after(steps) - time.monotonic()
        self._rearm(delay)
        return delay

    def _rearm(self, delay: float) -> None:
        # Rounded up, and a microsecond late rather than a nanosecond early: a wake just
        # before its message would leave that message to the next one.
        self._alarm.arm(min(max(math.ceil(delay * NS_PER_S) + 1000, MIN_REARM_NS),
                            round(MAX_TICK * NS_PER_S)))

    def _start_pacing(self) -> None:
        # The first turn of an executor: pacing starts (a node only constructed, never
        # spun, stays still, and its ticks can be called by hand).
        self.destroy_timer(self._starter)
        self._alarm.start()

    def _on_recorder_progress(self) -> None:
        # In the executor's thread: a recorder the tick waits for has taken more.
        with self._alarm.exclusive():
            if self._running() and self._gate.waiting:
                self._rearm(0.0)

    def _crashed(self, err: BaseException) -> None:
        # In the pacing thread.  A publish fails once a signal has shut the context down:
        # the clean stop main() makes.  Anything else is a bug, raised in the executor's
        # thread (see _on_wake) as it would have been from a timer.
        if self.context.ok():
            self._crash = err
            self._wake.trigger()

    def destroy_node(self) -> None:
        """Call off the orbits being found, stop the pacing thread, then destroy the node."""
        self._background.stop()
        self._alarm.stop()
        super().destroy_node()

    def _advance(self, limit: int) -> int:
        """
        Take up to ``limit`` steps, to the next message at most, and queue what falls due.

        One call of the core for them all (:meth:`Stepper.advance`, which stops after a step
        that ends a period, for ``~/mean_thrust``; a chain takes one step a call).  Return
        the steps taken; on a fault (then set) the steps before it count.
        """
        self._drive_commands.drain()  # the commands that came while the lock was held
        stepper, every = self._stepper, self._every
        before = stepper.steps
        try:
            advance(stepper, self._step_s, min(limit, every - self._index % every))
        except SolverError as err:
            return self._fault_after(stepper.steps - before,
                                     f'solver failed at t = {stepper.time:.9g} s: {err}')
        done = stepper.steps - before
        # The steppers refuse a step to a state that is not finite (check_state); this
        # guards the published angle against one that does not, at one multiply.  The step
        # that made it is not counted (nor published).
        if not finite(stepper):
            return self._fault_after(done - 1, f'state is not finite at t = '
                                     f'{stepper.time:.9g} s: {state_text(stepper, exact=True)}')
        self._count(done)
        outbox = self._outbox
        if self._index % every == 0:
            self._queue_state()
        if stepper.periods != self._periods:
            self._periods = stepper.periods
            if stepper.period_mean is not None:
                outbox.append((self._mean_pub,
                               self._messages.wrench(self._clock_ns, stepper.period_mean)))
        if len(outbox) >= self._outbox_size:
            self._flush()
        return done

    def _fault_after(self, steps: int, reason: str) -> int:
        """Count the ``steps`` taken before a fault, then fault; return them."""
        self._count(steps)
        self._set_fault(reason)
        return steps

    def _count(self, steps: int) -> None:
        """Advance the step counters and the clock by ``steps`` steps taken."""
        self._index += steps
        self._clock_steps += steps
        self._clock_ns = self._clock_base_ns + round(self._clock_steps * self._step_s * NS_PER_S)

    def _queue_state(self) -> None:
        """Queue the state's messages, with /clock at their stamp first (see _flush)."""
        ns = self._clock_ns
        stepper, messages, outbox = self._stepper, self._messages, self._outbox
        positions, velocities, efforts, wrench = joint_values(stepper)
        if self._clock_pub is not None:
            if self._outbox_size == 1:
                outbox.append((self._clock_pub, messages.clock(ns)))
            else:
                self._batch_clock_ns = ns
        outbox.append((self._joint_pub, messages.joints(ns, self._joint_names, positions,
                                                        velocities, efforts)))
        outbox.append((self._thrust_pub, messages.wrench(ns, wrench)))
        self._published += 1
        wall = time.monotonic()
        if wall - self._last_marker >= MARKER_PERIOD:
            self._last_marker = wall
            outbox.append((self._marker_pub, messages.markers(
                stamp(ns), stepper.config, chain_points(stepper), wrench)))

    def _publish_state(self) -> None:
        if self._hold.holding:
            return  # the state at time 0 goes out when the hold ends
        self._queue_state()
        self._flush()

    def _flush(self) -> None:
        """
        Publish the queued messages, in the order they were queued.

        Unpaced, steps queue their messages and a tick publishes them together at its end
        (or every :data:`OUTBOX` messages): publishing to a reader in another process wakes
        it, and on a busy machine each wake-up preempted the stepping thread and cooled its
        caches.  In bursts the reader wakes less often, and the stepping gets more steps per
        CPU second (bench/README.md).  Paced, each set of messages goes out as soon as its
        step is taken: a backlog caught up in bursts overran the shared-memory queue of a
        slow reader (a Python executor taking one message per turn), and what it lost went
        past the writer's history before DDS repaired it (test_bag_truth's probe at 1 kHz).

        ``/clock``: paced, with every set of messages, at their stamp and before them.
        Unpaced, once per batch, at the stamp of its newest set and before them all: so a
        ``use_sim_time`` reader's clock is never behind a state it has received, and
        ticks at 50 Hz of wall time or more (a batch is at most a tick of
        :data:`TICK_BUDGET`), above ``ros2 bag play --clock``'s 40 Hz.  A /clock with every
        set would tick at 10 kHz of wall time there, for no reader to follow, and is a
        third of the publishes (bench/README.md).
        """
        outbox = self._outbox
        if self._batch_clock_ns is not None and self._clock_pub is not None:
            self._clock_pub.publish(self._messages.clock(self._batch_clock_ns))
            self._gate.count_one(self._clock_pub)
        self._batch_clock_ns = None
        raw = self._raw
        for publisher, message in outbox:
            if type(message) is bytes:
                publish = raw.get(publisher)
                if publish is None:
                    publish = raw[publisher] = raw_publisher(publisher)
                publish(message)  # the serialised message, as publisher.publish would
            else:
                publisher.publish(message)
        self._gate.count(outbox)
        outbox.clear()

    def _set_fault(self, reason: str) -> None:
        self._fault = reason
        self._alarm.cancel()
        self.get_logger().error(f'{reason}; paused, call ~/reset to recover')
        self._publish_diagnostics()

    # Services.

    async def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        # What takes long is done before taking the lock, so the flapper goes on meanwhile (a
        # soft chain's orbit takes seconds), and in the background, within the orbit time
        # limit, so the executor serves the rest: a chain's orbit to start on (kept), then a
        # stepper for a change the old one could not take (see _apply).  Only callbacks of
        # this one group change the parameters and the stepper's model.
        fresh = None
        settings = self._settings
        try:
            if self._model != settings.model or not settings.runs_in(self._stepper):
                await self._orbits.run(settings.orbit_chain)
                fresh = self._new_stepper(settings)
            elif self._stepper.links > 1:  # a chain: its orbit to start on
                chain: Any = self._stepper
                await self._orbits.run(chain.model if chain.model.strokes else None)
                chain.reset_orbit()  # kept: at once
        except SolverError as err:
            return self._refuse_reset(err, response)
        with self._alarm.exclusive():
            if fresh is not None:
                self._stepper, self._model = fresh, self._settings.model
                self._log_config()
            else:
                try:
                    self._stepper.reset()  # quick now (a chain's orbit is kept)
                except SolverError as err:
                    return self._refuse_reset(err, response)
            return self._reset(response)

    def _refuse_reset(self, err: SolverError, response: Trigger.Response) -> Trigger.Response:
        # A chain's start: the core finds no periodic orbit to start a granular one on.
        with self._alarm.exclusive():
            self._set_fault(f'cannot reset: {err}')
        response.success = False
        response.message = self._fault or ''
        return response

    def _reset(self, response: Trigger.Response) -> Trigger.Response:
        """Start the counters and the pacing afresh from the stepper's reset state."""
        self._step_job = None  # a ~/step in progress stops at its next slice
        self._index = 0
        self._periods = self._stepper.periods
        self._fault = None
        self._resume_timer()
        self._publish_parameters()
        self._publish_state()
        response.success = True
        response.message = f'reset to {self._when()}, {self._state()}'
        return response

    @exclusive
    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        self._paused = request.data
        self._resume_timer()
        response.success = request.data or self._fault is None
        if self._fault is not None and not request.data:
            response.message = f'cannot resume: {self._fault}; call ~/reset'
        else:
            response.message = f"{'paused' if request.data else 'running'} at {self._when()}"
            if self._hold.holding:
                response.message += f', held until matched: {self._hold.status()}'
        return response

    async def _on_step(self, request: Trigger.Request, response: Trigger.Response):
        if self._running():
            response.success = False
            response.message = '~/step works only while paused: call ~/pause with true first'
            return response
        if self._step_job is not None:
            response.success = False
            response.message = 'a ~/step call is still running; wait for its answer'
            return response
        count = self._settings.step_count
        done, response.message = await self.step_paused(count)
        response.success = done == count
        return response

    async def step_paused(self, count: int, each: Callable[[int], None] | None = None,
                          cancelled: Callable[[], bool] | None = None) -> tuple[int, str]:
        """
        While paused, take ``count`` steps, publishing as running would; (taken, message).

        A coroutine: between slices of STEP_SLICE wall seconds the executor serves the
        parameter services, ~/pause and ~/reset (which stop it); it returns when all are
        done.  ``each(taken)`` is called after every step (steps one at a time then), and
        ``cancelled()`` after every slice, which stops the stepping when true.  While the
        start hold lasts (``--wait-for``) it takes none and says why.
        """
        if self._hold.holding:
            return 0, f'time is held at 0 until matched: {self._hold.status()}'
        job = self._step_job = object()
        done = 0
        interrupted = ''
        try:
            while done < count and self._fault is None:
                with self._alarm.exclusive():
                    deadline = time.monotonic() + STEP_SLICE
                    if each is None:
                        done += self._take(count - done, deadline)
                    while each is not None and done < count and self._fault is None:
                        done += self._take(1, deadline)
                        self._flush()
                        each(done)
                        if time.monotonic() > deadline:
                            break
                    self._flush()
                if done < count and self._fault is None:
                    await self._next_turn()
                    if self._running():
                        interrupted = ': stopped, the node was resumed'
                        break
                    if self._step_job is not job:
                        interrupted = ': stopped by a reset'
                        break
                    if cancelled is not None and cancelled():
                        interrupted = ': cancelled'
                        break
        finally:
            if self._step_job is job:
                self._step_job = None
        with self._alarm.exclusive():
            self._publish_clock()
            message = f'advanced {done} of {count} steps to {self._when()}{interrupted}'
        if self._fault is not None:
            message += f': {self._fault}'
        return done, message

    async def _next_turn(self) -> None:
        """Hand the executor back until it has looked at everything else once."""
        turn = Future()
        self._turns.append(turn)
        self._wake.trigger()
        await turn

    def _on_wake(self) -> None:
        if self._crash is not None:
            raise self._crash
        turns, self._turns = self._turns, []
        for turn in turns:
            turn.set_result(None)

    def _when(self) -> str:
        # The flapper's own time, and the clock that stamps the messages (never reset).
        return f't = {self._stepper.time:.9g} s, clock = {self._clock_ns / NS_PER_S:.9f} s'

    # Self-description and diagnostics.

    def _publish_parameters(self) -> None:
        """
        Publish every parameter on ``~/parameters``, stamped when the set takes effect.

        Called at start, after an accepted change and after ``~/reset``: the next step is
        the first under this set, and it starts at the present clock.  A bag holding this
        topic therefore says which parameters were in force at every step.
        """
        self._parameters_pub.publish(parameter_set(
            stamp(self._clock_ns), self.get_fully_qualified_name(),
            [p.to_parameter_msg()
             for p in self.get_parameters(list(self.get_parameters_by_prefix('')))]))

    @exclusive
    def _publish_diagnostics(self) -> None:
        if self._hold.holding:
            return  # nothing runs; and a recorder waited for gets the first diagnostics
        wall = time.monotonic()
        wall0, published0, clock0 = self._diag_window
        self._diag_window = (wall, self._published, self._clock_ns)
        span = max(wall - wall0, 1e-9)
        settings, stepper = self._settings, self._stepper
        rtf = settings.real_time_factor
        achieved_rtf = (self._clock_ns - clock0) / NS_PER_S / span
        lag = self._pacer.lag(wall)
        level, message = DiagnosticStatus.OK, 'running'
        if self._fault is not None:
            level, message = DiagnosticStatus.ERROR, self._fault
        elif self._paused:
            message = 'paused'
        elif rtf > 0.0 and lag > 0.5 * MAX_LAG * rtf:
            level, message = DiagnosticStatus.WARN, f'behind real time by {lag:.3g} s'
        k_name = Medium(stepper.config.medium).k_name
        mean = stepper.period_mean
        values = {
            'run id': self._identity.run_id,
            'run started': self._identity.started,
            'medium': stepper.config.medium,
            'links': settings.links,
            'stiffness profile': str(list(settings.stiffness_profile) or 'uniform'),
            'b': float(stepper_b(stepper)),
            k_name: float(stepper_K(stepper)),
            'time since reset [s]': float(stepper.time),
            'clock [s]': self._clock_ns / NS_PER_S,
            'periods': stepper.periods,
            'mean thrust F [N]': float(-mean.force_x) if mean is not None else 'none yet',
            'real-time factor requested': float(rtf),
            'real-time factor achieved': float(achieved_rtf),
            'publish rate requested [Hz of sim time]': float(settings.publish_rate),
            'publish rate effective [Hz of sim time]': float(settings.effective_publish_rate),
            'publish rate achieved [Hz of wall time]': (self._published - published0) / span,
            'lag [s]': float(lag),
            'slipped [s]': float(self._pacer.slipped),
            'steps': stepper.steps,
            'solver iterations': stepper.solver_iterations,
            'solver failures': stepper.failures,
            'longest tick CPU [ms]': 1e3 * self._tick_cpu,
            **drive_diagnostics(stepper, settings.drive_source, self._drive_commands.malformed),
        }
        self._diag_pub.publish(diagnostics(stamp(self._clock_ns), settings.frame_id,
                                           f'{NODE_NAME}: simulation',
                                           level, message, values))
