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
The ``sim`` node ``flapper_sim``: the flapper integrated on a timer, published as ROS messages.

Start it with ``ros2 run flapper_ros sim`` or ``flapper sim`` (same arguments, ``--ros-args``
included; ``--paused`` starts it paused; ``--wait-for TOPIC[:COUNT] ...`` holds time at 0
until those topics have their subscribers matched, :mod:`flapper_ros.nodes.start_hold`, so
a recorder started for it gets the run from its first step).  The physics is the core's
:class:`~flapper_ros.core.stepper.Stepper` for ``links`` = 1, the paper's rod on one spring,
and :class:`~flapper_ros.core.chain.ChainStepper` for an N-link chain; this node only paces
it and publishes its state.

The node is one class whose layers share its state under one lock, a module each: its
stepping and publishing (:mod:`flapper_ros.nodes.sim_stepping`), its parameter callbacks
(:mod:`flapper_ros.nodes.sim_parameters`), its services
(:mod:`flapper_ros.nodes.sim_services`), and here its wiring; its ROS-free parts are
elsewhere (:mod:`flapper_ros.core.sim_settings`, :mod:`flapper_ros.core.sim_readings`), as
are its pacing (:mod:`flapper_ros.nodes.sim_pacing`) and its command line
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
  ``SimStepping._flush``); and after ``~/step``.  It starts at 0 and never goes back: ``~/reset``
  restarts the flapper (its own time, in the diagnostics, goes back to 0), not the clock.
- ``~/markers`` (``visualization_msgs/MarkerArray``): the rod (a line strip through the
  chain's joints) and an arrow for the medium's force, at most 30 per wall second (they
  are for the eye, not for the record).
- ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``), once per wall second: achieved
  publishing rate and real-time factor, lag, solver counters, ``kernels`` (``compiled``, or
  ``interpreted`` while the compiled ones load or compile:
  :mod:`~flapper_ros.nodes.sim_kernels`), ``links``, the profile, ``b`` and ``K`` (a
  chain's: the filament's, ``config.K``), the run's id and start; stamped with simulated
  time, in ``frame_id``.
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
as fall due in 1 ms (``MIN_TICK`` of :mod:`~flapper_ros.nodes.sim_stepping`).  Unpaced, a
tick integrates for up to its ``TICK_BUDGET`` and re-arms at once.  A thread of its own
because it was the one design measured that delivers 1 kHz (an rclpy timer in the
executor, or rclpy's ``EventsExecutor``, did not; the figures are in ``bench/README.md``).
It runs at real-time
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

import math
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from flapper_ros.core.parameters import PARAMETERS
from flapper_ros.core.sim_settings import SimSettings
from flapper_ros.nodes.background import Background
from flapper_ros.nodes.drive_commands import DriveCommands
from flapper_ros.nodes.flow_control import RecorderGate
from flapper_ros.nodes.rclpy_internals import (coerce_integer_overrides, declare_double_array,
                                               InOrderParameterService)
from flapper_ros.nodes.run_identity import declare_run_identity
from flapper_ros.nodes.sim_control import serve_simulation_interfaces
from flapper_ros.nodes.sim_kernels import SimKernels
from flapper_ros.nodes.sim_messages import SimMessages
from flapper_ros.nodes.sim_orbits import ORBIT_TIME_LIMIT, Orbits
from flapper_ros.nodes.sim_pacing import Pacer, PacingThread
from flapper_ros.nodes.sim_parameters import descriptor
from flapper_ros.nodes.sim_services import SimServices
# The node's name and its topics' QoS are the stepping's (it publishes), named here too.
from flapper_ros.nodes.sim_stepping import (DATA_QOS, DIAGNOSTICS_QOS, exclusive, MAX_LAG,
                                            NODE_NAME, PARAMETERS_QOS)
from flapper_ros.nodes.start_hold import StartHold, WAIT_TIMEOUT
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterEvent
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.publisher import Publisher
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

__all__ = ['DATA_QOS', 'NODE_NAME', 'SimNode']

DIAGNOSTICS_PERIOD = 1.0


class SimNode(SimServices):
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
        # The stepping and publishing run in a thread of their own (see PacingThread), from
        # the first turn of the executor that spins the node; everything they share with
        # the executor's callbacks is under this lock.
        self._lock = threading.RLock()
        # Deferred kernels (flapper sim): the compiled ones take their place when ready.
        self._kernels = SimKernels(self._lock, self.get_logger().info)
        self._orbits = Orbits(self._background, self.get_logger().info, orbit_time_limit,
                              lambda deadline: self._kernels.wait(lambda: deadline.cancelled))
        InOrderParameterService(self, self.set_parameters_in_order, self._prepare,
                                self._configuring)
        # The parameters of a SetParameters request after the one being set, and the reason
        # the one being set is refused with its batch, if it is (see
        # set_parameters_in_order); empty and None outside one.
        self._ahead = []
        self._verdict = None
        # A stepper built to validate a change of the chain's shape, for _apply to use.
        self._built = None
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
        self._clock_pub = None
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
        self._turns = []
        # Unpaced, the recorders beside it bound how far ahead it may publish (see _tick).
        self._gate = RecorderGate(self, self._on_recorder_progress)
        self._wake = self.create_guard_condition(self._on_wake)
        self._step_job = None
        # Messages of the steps taken, not yet published: (publisher, message) (see _flush).
        self._outbox = []
        # Each publisher's C publish of serialised messages (see _flush).
        self._raw = {}
        # Unpaced, the stamp of the newest set of messages in the outbox, whose /clock goes
        # out first when it is published (see _flush); None when there is none.
        self._batch_clock_ns = None

        # Sim time: integer nanoseconds since start, so stamps are exact and never go back.
        self._clock_ns = 0
        self._index = 0               # steps since the last reset
        self._periods = 0             # stepper.periods already published
        self._published = 0           # joint_states messages, for the achieved rate
        self._tick_cpu = 0.0          # the pacing thread's longest tick, in its CPU time [s]
        self._paused = paused
        self._fault = None
        self._pacer = Pacer(MAX_LAG)
        self._last_marker = -math.inf
        self._crash = None
        self._alarm = PacingThread(self._tick, self._lock, self._crashed)
        self._drive_commands = DriveCommands(self, self._offer_drive, self._lock)
        # Timers run on the steady clock: with use_sim_time they would wait on our own /clock.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._starter = self.create_timer(0.0, self._start_pacing, clock=steady)
        self._hold = StartHold(self, self._own_publishers, wait_for or {}, wait_timeout,
                               self._end_hold, wait_for_node, self._gate.reported)
        self._diag_window = (time.monotonic(), 0, 0)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady)
        self._retime()
        self._publish_parameters()
        self._publish_state()
        self._log_config()
        # The simulation_interfaces standard, on ~/pause, ~/step and ~/reset (sim_control.py).
        self._simulation = serve_simulation_interfaces(self)
        self._kernels.start()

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

    def destroy_node(self) -> None:
        """Call off the orbits being found, stop the threads of the node and its stepper."""
        self._background.stop()
        self._alarm.stop()
        self._stepper.close()
        self._kernels.stop()
        super().destroy_node()
