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
The ``sim`` node's stepping and publishing: the pacing thread's tick and what it publishes.

:class:`SimStepping` is the layer of :class:`~flapper_ros.nodes.sim_node.SimNode` that takes
the steps that fall due (:class:`~flapper_ros.nodes.sim_pacing.PacingThread` calls
:meth:`SimStepping._tick`), queues and publishes the messages of each (``joint_states``,
``~/thrust``, ``~/mean_thrust``, ``/clock``, ``~/markers``), and the node's self-description
(``~/parameters``, ``/diagnostics``), with the topics' QoS.  Unpaced it never outruns a
recorder (:mod:`flapper_ros.nodes.flow_control`).  The parameter callbacks
(:mod:`flapper_ros.nodes.sim_parameters`) and the services
(:mod:`flapper_ros.nodes.sim_services`) are the layers above it; the node's wiring is
:mod:`flapper_ros.nodes.sim_node`.  The state they share is declared here, under the
node's one lock (:meth:`PacingThread.exclusive`).
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticStatus
from flapper_ros.core.medium import Medium
from flapper_ros.core.sim_readings import (advance, chain_points, finite, joint_values,
                                           state_text, stepper_b, stepper_K)
from flapper_ros.core.sim_settings import AnyStepper, SimSettings
from flapper_ros.core.stepper import SolverError
from flapper_ros.nodes.background import Background
from flapper_ros.nodes.drive_commands import drive_diagnostics, DriveCommands
from flapper_ros.nodes.flow_control import RecorderGate, WAIT_POLL
from flapper_ros.nodes.rclpy_internals import raw_publisher
from flapper_ros.nodes.run_identity import RunIdentity
from flapper_ros.nodes.sim_kernels import SimKernels
from flapper_ros.nodes.sim_messages import (diagnostics, NS_PER_S, parameter_set, SimMessages,
                                            stamp)
from flapper_ros.nodes.sim_orbits import Orbits
from flapper_ros.nodes.sim_pacing import Pacer, PacingThread
from flapper_ros.nodes.start_hold import StartHold
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.task import Future
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock as ClockMsg

NODE_NAME = 'flapper_sim'
# Longest a timer tick integrates before it lets the executor serve services [wall s].
TICK_BUDGET = 0.02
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


def exclusive(method: Callable[..., Any]) -> Callable[..., Any]:
    """Run a callback of ``SimNode`` with the node's lock, between two ticks."""
    @functools.wraps(method)
    def locked(self: Any, *args: Any) -> Any:
        with self._alarm.exclusive():
            return method(self, *args)
    return locked


class SimStepping(Node):
    """The stepping and publishing of :class:`~flapper_ros.nodes.sim_node.SimNode`."""

    # The node's state, made in SimNode.__init__ and shared by its layers.
    _settings: SimSettings
    # Made once the parameters are declared; the on-set callback runs before that too (and
    # asks hasattr: a declaration here is no attribute).
    _stepper: AnyStepper
    _model: Any                   # the model the stepper runs (SimSettings.model)
    _built: tuple[tuple, AnyStepper] | None
    _ahead: list[Parameter]
    _verdict: str | None
    _configuring: MutuallyExclusiveCallbackGroup
    _background: Background
    _orbits: Orbits
    _identity: RunIdentity
    _messages: SimMessages
    _joint_names: tuple[str, ...]
    _joint_pub: Publisher
    _thrust_pub: Publisher
    _mean_pub: Publisher
    _clock_pub: Publisher | None
    _marker_pub: Publisher
    _diag_pub: Publisher
    _parameters_pub: Publisher
    _turns: list[Future]
    _gate: RecorderGate
    _wake: GuardCondition
    _step_job: object | None
    _outbox: list[tuple[Publisher, Any]]
    _raw: dict[Publisher, Callable[[bytes], None]]
    _batch_clock_ns: int | None
    _clock_ns: int
    _clock_base_ns: int
    _clock_steps: int
    _step_s: float
    _every: int
    _messages_per_wake: int
    _outbox_size: int
    _index: int
    _periods: int
    _published: int
    _tick_cpu: float
    _paused: bool
    _fault: str | None
    _pacer: Pacer
    _last_marker: float
    _crash: BaseException | None
    _alarm: PacingThread
    _kernels: SimKernels
    _drive_commands: DriveCommands
    _hold: StartHold
    _starter: Timer
    _diag_window: tuple[float, int, int]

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

    # Self-description and diagnostics.

    def _when(self) -> str:
        # The flapper's own time, and the clock that stamps the messages (never reset).
        return f't = {self._stepper.time:.9g} s, clock = {self._clock_ns / NS_PER_S:.9f} s'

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
            'kernels': self._kernels.state,
            **drive_diagnostics(stepper, settings.drive_source, self._drive_commands.malformed),
        }
        self._diag_pub.publish(diagnostics(stamp(self._clock_ns), settings.frame_id,
                                           f'{NODE_NAME}: simulation',
                                           level, message, values))
