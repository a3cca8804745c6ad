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
The ``optimizer`` node: finds the parameter value of another node that maximises its thrust.

Start it with ``ros2 run flapper_ros optimizer`` or ``flapper optimize`` (``--once`` exits
after the result, printing it as JSON).  It tunes one floating-point parameter of
``target_node`` through that node's own parameter services, as ``ros2 param`` does, and
reads the thrust from a ``geometry_msgs/WrenchStamped`` topic published once per period
(``thrust = thrust_sign * force.x``).  Nothing in it is specific to the simulator: any node
with a writable double parameter and such a topic can be tuned, hardware included.

Before anything else it reads the parameter's descriptor and refuses, in one line and with
exit code 1, a parameter that is missing, read-only or not a double.  The search bounds are
``minimum`` and ``maximum`` where given, else the descriptor's range where finite.

The search is :class:`flapper_ros.studies.search.OptimumSearch`: bracketing uphill by growing
steps, then rounds of local quadratic regression in log-parameter, whose half-width stops
shrinking where the measured noise would drown the curvature (see that module for why not
golden-section, Brent or extremum seeking).

Attribution of measurements: a period's mean is published at its end, so the first message
after a change covers a period that began under the old value.  The node records the wall
time at which the target's ``set_parameters`` response arrived (after the change was
applied) and compares it with the middleware's source timestamp of every thrust message:
messages published before it belong to the previous value and are ignored; the first one
published after it is the period in which the change took effect and is discarded; of the
following ones (header stamps increasing), ``settle_periods`` are discarded and
``average_periods`` averaged.  So a measurement is never attributed to the wrong probe, however
late the messages arrive.  (Across machines this needs their clocks synchronised to well
under a period; ``settle_periods`` covers the rest.)  ``periods`` in the result counts the
periods each probe occupied the target, from the one the change fell in to the last one
averaged.

Publications: ``~/probe`` (``std_msgs/Float64``), the value being tried, at each change;
``~/best`` (``std_msgs/Float64``), the best value so far, after each probe (both latched).
Each probe is logged; the end logs one line and sets the target to the value found.  With
``--once`` the node then prints the JSON ``{"parameter", "value", "mean_thrust", "periods"}``
(``mean_thrust`` is the fit's value there) and exits 0 if it converged, 1 if ``max_periods``
ran out first (the JSON then holds the best estimate) or the target refused.  Before it
exits it waits, up to ``DELIVERY_TIMEOUT``, until every subscriber has the last ``~/best``
and ``~/probe`` (latched, they would otherwise go with the node).

Nothing waits forever.  The target's parameter services must appear within
``target_timeout`` seconds, every call to them is made with a deadline and asked again
(:mod:`flapper_ros.nodes.calls`: they are reads, or set a value), and each probe must be
measured within ``probe_timeout`` seconds of its change (a paused target, or one that died,
publishes no more periods).  A failure exits 1; with ``--once`` the JSON line then also
holds ``"error"``, the reason, and the best estimate so far (``value`` null before the first
probe).  SIGINT and SIGTERM stop it: with ``--once``, with exit code 130 or 143 and the JSON
saying ``interrupted by SIGINT`` (or ``SIGTERM``); without, with exit 0, as a node under
``ros2 launch`` should.  Parameters are read-only: they describe one run; a value out of its
range, of the wrong type, or a topic name that is not one, is refused in one line with exit
code 2.

A recorded run (the target's topics and ``~/probe``) analyses into one segment per probe:
each is a change of the simulator's ``~/parameters``, and ``flapper analyze --plot`` draws
the convergence (probe values and thrust against time, and on the model's ``F(K)``) as
``convergence.png`` (:mod:`flapper_ros.analysis.convergence`).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import statistics
import sys
import textwrap
import time
from typing import Any, Callable

from flapper_ros.core.errors import FlapperError
from flapper_ros.nodes.calls import CallError, RetryingCall
from flapper_ros.nodes.ros_args import node_or_exit, own_args_or_exit
from flapper_ros.nodes.signals import (first_stop_signal, init_rclpy, shut_down,
                                       spin_until_stopped)
from flapper_ros.studies.search import Estimate, OptimumSearch
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, ParameterValue)
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Float64

NODE_NAME = 'optimizer'
NAN = math.nan
# ~/probe and ~/best are state (the value on trial, the best so far): latched with depth 1,
# so a reader that joins later gets the present value and no older one.
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
DELIVERY_TIMEOUT = 5.0  # s the result may take to reach the subscribers before exit
THRUST_QOS = QoSProfile(depth=100)
# How often the node checks that the target's services have come up, and on its probe [wall s].
POLL = 0.2
# A call to the target's parameter services: its deadline, and when it is asked again [s].
CALL_DEADLINE = 30.0
ATTEMPT_TIMEOUT = 5.0

# name -> (default, description, range or None)
OPTIMIZER_PARAMETERS: dict[str, tuple[Any, str, tuple[float, float] | None]] = {
    'target_node': ('/flapper_sim', 'Node whose parameter is tuned.', None),
    'parameter': ('stiffness', 'Name of the double parameter tuned.', None),
    'thrust_topic': ('/flapper_sim/mean_thrust',
                     'geometry_msgs/WrenchStamped topic, one message per period.', None),
    'thrust_sign': (-1.0, 'Thrust = thrust_sign * force.x (-1 or 1).', (-1.0, 1.0)),
    'minimum': (NAN, 'Lower search bound, in the units of the parameter; NaN: the '
                'range of its descriptor where finite.', None),
    'maximum': (NAN, 'Upper search bound, in the units of the parameter; NaN: the '
                'range of its descriptor where finite.', None),
    'initial': (NAN, 'First value probed; NaN: the current value of the parameter.', None),
    'settle_periods': (1, 'Whole periods discarded after the one in which a change takes '
                       'effect (that one is always discarded).', (0, 10_000)),
    'average_periods': (2, 'Periods averaged for each probe.', (1, 10_000)),
    'tolerance': (0.01, 'Relative tolerance on the parameter.', (1e-6, 1.0)),
    'max_periods': (80, 'Budget: most periods spent on probes.', (1, 10_000_000)),
    'target_timeout': (30.0, "Wall seconds to wait for the target's parameter services.",
                       (0.001, 1e6)),
    'probe_timeout': (60.0, 'Wall seconds a probe may take, from its change to the last period '
                      'averaged (a paused or vanished target publishes none).', (0.001, 1e6)),
}


class OptimizerError(FlapperError):
    """A target that cannot be tuned, or a failure while tuning it."""


def descriptor(name: str) -> ParameterDescriptor:
    """Build the read-only ``ParameterDescriptor`` of one of the node's parameters."""
    default, text, bounds = OPTIMIZER_PARAMETERS[name]
    desc = ParameterDescriptor(description=text, read_only=True)
    if bounds is not None and isinstance(default, float):
        desc.floating_point_range = [FloatingPointRange(
            from_value=bounds[0], to_value=bounds[1], step=0.0)]
    elif bounds is not None:
        desc.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=1)]
    return desc


def check_target(name: str, descriptors: list[ParameterDescriptor]) -> tuple[float, float]:
    """
    Return the finite bounds ``(low, high)`` of a tunable double parameter's descriptor.

    :raises OptimizerError: if it is missing, read-only or not a double.
    """
    if not descriptors or descriptors[0].type == ParameterType.PARAMETER_NOT_SET:
        raise OptimizerError(f'parameter {name!r} does not exist')
    desc = descriptors[0]
    if desc.type != ParameterType.PARAMETER_DOUBLE:
        raise OptimizerError(f'parameter {name!r} is not a double (type {desc.type})')
    if desc.read_only:
        raise OptimizerError(f'parameter {name!r} is read-only')
    low, high = -math.inf, math.inf
    for r in desc.floating_point_range:
        low, high = r.from_value, r.to_value
    return low, high


class OptimizerNode(Node):
    """
    Tune one double parameter of a target node to maximise the thrust it publishes.

    :param once: stop (set :attr:`exit_code`) once the result is logged and printed.
    """

    def __init__(self, *, once: bool = False, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameters('', [(n, OPTIMIZER_PARAMETERS[n][0], descriptor(n))
                                     for n in OPTIMIZER_PARAMETERS])
        p = {n: self.get_parameter(n).value for n in OPTIMIZER_PARAMETERS}
        self._target, self._name = p['target_node'].rstrip('/'), p['parameter']
        self._sign = 1.0 if p['thrust_sign'] > 0 else -1.0
        self._settle, self._average = p['settle_periods'], p['average_periods']
        self._tolerance, self._budget = p['tolerance'], p['max_periods']
        self._target_timeout, self._probe_timeout = p['target_timeout'], p['probe_timeout']
        self._options = p
        self.once = once
        self.exit_code: int | None = None
        self.result: dict[str, Any] | None = None
        self._search: OptimumSearch | None = None

        self._probe_pub = self.create_publisher(Float64, '~/probe', LATCHED)
        self._best_pub = self.create_publisher(Float64, '~/best', LATCHED)
        self._describe = self.create_client(DescribeParameters,
                                            f'{self._target}/describe_parameters')
        self._get = self.create_client(GetParameters, f'{self._target}/get_parameters')
        self._set = self.create_client(SetParameters, f'{self._target}/set_parameters')
        # rclpy calls a two-argument callback with the message info too; its annotation
        # names only the one-argument form.
        on_thrust: Callable[..., None] = self._on_thrust
        self.create_subscription(WrenchStamped, p['thrust_topic'], on_thrust, THRUST_QOS)

        self._periods = 0          # periods the probes occupied the target
        self._elapsed = 0          # thrust messages published since the first change
        self._first_change: int | None = None
        self._value = NAN          # the value being probed
        self._accepted: int | None = None   # wall time [ns] the change was known applied
        self._boundary: int | None = None   # header stamp [ns] of the period it fell in
        self._settling = 0
        self._samples: list[float] = []
        self._probe_ends: float | None = None  # monotonic time by which the probe must end
        self._call: RetryingCall | None = None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_ends = time.monotonic() + self._target_timeout
        self._startup = self.create_timer(POLL, self._start, clock=steady)
        self._watchdog = self.create_timer(POLL, self._check_probe, clock=steady)
        self.get_logger().info(
            f'waiting for {self._target} to tune {self._name!r} on {p["thrust_topic"]}')

    # --- start-up: describe, read the current value, build the search -------------------

    def _start(self) -> None:
        if not (self._describe.service_is_ready() and self._get.service_is_ready()
                and self._set.service_is_ready()):
            if time.monotonic() > self._waiting_ends and self.exit_code is None:
                self._startup.cancel()
                self._fail(f'cannot tune {self._target}: its parameter services did not '
                           f'appear within target_timeout = {self._target_timeout:g} s (is '
                           'the node running, under that name?)')
            return
        self._startup.cancel()
        self._ask(self._describe, DescribeParameters.Request(names=[self._name]),
                  self._on_described)

    def _ask(self, client, request, then: Callable[[Any], None]) -> None:
        """Call one of the target's services; ``then(response)``, or fail without one."""
        def done(response: Any, error: CallError | None) -> None:
            self._call = None
            if error is not None:
                return self._fail(f'cannot tune {self._target}: {error}')
            then(response)
        self._call = RetryingCall(self, client, request, done, deadline=CALL_DEADLINE,
                                  attempt_timeout=ATTEMPT_TIMEOUT, idempotent=True)

    def _on_described(self, response) -> None:
        try:
            low, high = check_target(self._name, response.descriptors)
        except OptimizerError as err:
            return self._fail(f'cannot tune {self._target}: {err}')
        given = self._options['minimum'], self._options['maximum']
        self._low = given[0] if math.isfinite(given[0]) else low
        self._high = given[1] if math.isfinite(given[1]) else high
        self._ask(self._get, GetParameters.Request(names=[self._name]), self._on_current)

    def _on_current(self, response) -> None:
        current = response.values[0].double_value
        initial = self._options['initial']
        initial = initial if math.isfinite(initial) else current
        try:
            self._search = OptimumSearch(initial, minimum=self._low, maximum=self._high,
                                         tolerance=self._tolerance)
        except ValueError as err:
            return self._fail(f'cannot tune {self._target}: {err}')
        scale = 'log' if self._search.log_scale else 'linear'
        self.get_logger().info(
            f'tuning {self._target} {self._name} from {initial:.6g} within '
            f'[{self._low:.6g}, {self._high:.6g}] ({scale} scale), tolerance '
            f'{self._tolerance:g}, {self._settle} + {self._average} periods a probe, '
            f'budget {self._budget} periods')
        self._next_probe()

    # --- probes --------------------------------------------------------------------------

    @property
    def _started(self) -> OptimumSearch:
        """Return the search, which exists once the target's descriptor was read."""
        if self._search is None:
            raise RuntimeError('the search has not started: the target was not described yet')
        return self._search

    def _next_probe(self) -> None:
        search = self._started
        if search.converged:
            return self._finish(search.estimate, converged=True)
        if self._periods + 1 + self._settle + self._average > self._budget:
            return self._finish(search.estimate, converged=False)
        self._value = search.ask()
        self._accepted, self._boundary, self._samples = None, None, []
        self._settling = self._settle
        self._probe_pub.publish(Float64(data=self._value))
        self._probe_ends = time.monotonic() + self._probe_timeout
        self._request(self._value, self._on_set)

    def _request(self, value: float, then: Callable[[Any], None]) -> None:
        msg = ParameterMsg(name=self._name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=value))
        self._ask(self._set, SetParameters.Request(parameters=[msg]), then)

    def _check_probe(self) -> None:
        if (self._probe_ends is not None and time.monotonic() > self._probe_ends
                and self.exit_code is None):
            self._probe_ends = None
            periods = 'no period' if self._boundary is None else (
                f'{len(self._samples)} of {self._average} periods averaged')
            self._fail(f'probe {len(self._started.probes) + 1} ({self._name} = '
                       f'{self._value:.6g}) not measured within probe_timeout = '
                       f'{self._probe_timeout:g} s ({periods}): is {self._target} paused, '
                       f'or gone?')

    def _on_set(self, response) -> None:
        result = response.results[0]
        if not result.successful:
            return self._fail(f'{self._target} rejected {self._name} = {self._value!r}: '
                              f'{result.reason}')
        # The target applied the change before it answered: every message published from
        # now on was published under the new value.
        self._accepted = time.time_ns()
        if self._first_change is None:
            self._first_change = self._accepted

    def _on_thrust(self, msg: WrenchStamped, info: dict[str, int]) -> None:
        published = info.get('source_timestamp') or time.time_ns()
        if self._first_change is not None and published >= self._first_change:
            self._elapsed += 1
        if self._accepted is None or published < self._accepted:
            return  # the previous value's period, or no probe under way
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self._boundary is None:
            self._boundary = stamp  # the period in which the change took effect
            self._periods += 1
            return
        if stamp <= self._boundary:
            return  # out of order: not a later period
        self._boundary = stamp
        self._periods += 1
        if self._settling:
            self._settling -= 1
            return
        thrust = self._sign * msg.wrench.force.x
        if not math.isfinite(thrust):
            self.get_logger().warning(f'ignoring a non-finite thrust {thrust!r}')
            return
        self._samples.append(thrust)
        if len(self._samples) < self._average:
            return
        self._accepted = None
        self._probe_ends = None
        samples = self._samples
        mean = statistics.fmean(samples)
        spread = statistics.stdev(samples) if len(samples) > 1 else NAN
        estimate = self._started.tell(self._value, mean, len(samples), spread)
        self._best_pub.publish(Float64(data=estimate.value))
        self.get_logger().info(
            f'probe {len(self._started.probes)}: {self._name} = {self._value:.6g} -> thrust '
            f'{mean:.6g} (sd {spread:.3g}, {len(samples)} periods); best {estimate.value:.6g}'
            f' ({estimate.message}); {self._periods} periods used')
        self._next_probe()

    # --- the end -------------------------------------------------------------------------

    def _finish(self, estimate: Estimate, *, converged: bool) -> None:
        self._probe_ends = None
        self._best_pub.publish(Float64(data=estimate.value))
        self.result = {'parameter': self._name, 'value': estimate.value,
                       'mean_thrust': estimate.mean, 'periods': self._periods}
        line = (f'{self._name} = {estimate.value:.6g} (thrust {estimate.mean:.6g}) after '
                f'{len(self._started.probes)} probes, {self._periods} periods '
                f'({self._elapsed} elapsed)')
        if converged:
            self.get_logger().info(f'converged: {line}')
        else:
            self.get_logger().warning(f'not converged within max_periods: {line}')
        self._probe_pub.publish(Float64(data=estimate.value))
        self._request(estimate.value, lambda response: self._done(0 if converged else 1))

    def _done(self, code: int) -> None:
        if self.once:
            self.exit_code = code

    def deliver(self, timeout: float = DELIVERY_TIMEOUT) -> bool:
        """
        Wait until the subscribers matched have ``~/best`` and ``~/probe`` acknowledged.

        Before exiting: the latched result goes with the node, and a matched subscriber that
        had not acknowledged it yet (a retransmission due on a loaded machine) would never
        get it.  A subscriber not matched yet is not waited for: nothing here knows of it.
        :return: whether all were acknowledged within ``timeout`` seconds.
        """
        wait = Duration(nanoseconds=int(timeout * 1e9))
        acked = [pub.wait_for_all_acked(wait) for pub in (self._best_pub, self._probe_pub)]
        return all(acked)  # both waited on, whatever the first gives

    def _fail(self, reason: str) -> None:
        self.get_logger().error(reason)
        self.stop(reason)
        self.exit_code = 1

    def stop(self, reason: str) -> None:
        """End the search: the result becomes the best estimate so far, with ``reason``."""
        self._probe_ends = None
        if self._call is not None:
            self._call.cancel()
            self._call = None
        estimate = None
        if self._search is not None and self._search.probes:
            estimate = self._search.estimate
        self.result = {'parameter': self._name,
                       'value': None if estimate is None else estimate.value,
                       'mean_thrust': None if estimate is None else estimate.mean,
                       'periods': self._periods, 'error': reason}


def parameters_help() -> str:
    """Describe the node's parameters for ``--help``: name, default, range and meaning."""
    lines = ['parameters (--ros-args -p NAME:=VALUE; read-only while it runs):']
    for name, (default, text, bounds) in OPTIMIZER_PARAMETERS.items():
        value = f'{default:g}' if isinstance(default, float) else str(default)
        limits = f', in [{bounds[0]:g}, {bounds[1]:g}]' if bounds is not None else ''
        lines.append(f'  {name} (default {value}{limits})')
        lines += textwrap.wrap(text, 76, initial_indent=' ' * 6, subsequent_indent=' ' * 6)
    lines.append('exit status: 0 converged, 1 failed (budget, timeout; with --once the JSON '
                 'says why),')
    lines.append('2 usage error, 130/143 interrupted by SIGINT/SIGTERM with --once.')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the node until SIGINT or SIGTERM (or the result, with ``--once``)."""
    prog = 'optimizer' if argv is None else 'flapper optimize'
    argv = sys.argv if argv is None else [prog, *argv]
    parser = argparse.ArgumentParser(
        prog=prog, description=textwrap.fill(
            'Tune a double parameter of a node to maximise the thrust it publishes, through '
            "the node's parameter services and its mean-thrust topic.", 79),
        epilog=parameters_help(), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--once', action='store_true',
                        help='exit after the result, printing it as JSON')
    own = own_args_or_exit(argv, parser.prog)
    args = parser.parse_args(own[1:])
    # Stop signals are only recorded (init_rclpy): one that raised where it arrived could
    # leave an rclpy object half made, whose __del__ then prints a traceback at exit.
    node = None
    try:
        init_rclpy(argv)
        node = node_or_exit(lambda: OptimizerNode(once=args.once), prog)
        spin_until_stopped(node, done=lambda: node.exit_code is not None)
        signum = first_stop_signal()
        if signum is None and node.exit_code is None:
            signum = signal.SIGINT  # rclpy shut down from outside, as by its SIGINT handler
        if signum is None:
            assert node.exit_code is not None  # what ended the loop
            code = node.exit_code
            if not node.deliver():
                node.get_logger().warning(
                    f'~/best and ~/probe not acknowledged by every subscriber within '
                    f'{DELIVERY_TIMEOUT:g} s; exiting all the same')
        else:
            node.stop(f'interrupted by {signal.Signals(signum).name}')
            code = 128 + signum if args.once else 0
        if node.result is not None and args.once:
            print(json.dumps(node.result), flush=True)
    finally:
        shut_down(node)
    return code


if __name__ == '__main__':
    sys.exit(main())
