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
The tests' own ROS nodes (probes) and the waits they share: one copy for every test module.

- :class:`NodeProbe`: a node of the test process with its own executor; spins until a
  condition holds (with a deadline that fails the test), calls services, pauses the sim.
- :class:`WireProbe`: an independent subscriber that keeps the wire bytes of every message,
  with DDS's arrival time and publication sequence number.
- :class:`SimProbe`: a client of the ``sim`` node as ``ros2 param``/``service``/``topic`` are.
- :func:`start`, :func:`wait_log`, :func:`stop`: start the sim, wait on a process's log, stop.
- :func:`wait_recorded`: wait until a recorder has taken what was published (before a stop).

The ``probe`` fixture (conftest.py) makes the module's ``PROBE`` (a SimProbe by default).
"""

from __future__ import annotations

from array import array as double_array
import json
from pathlib import Path
import re
import signal
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from flapper_ros.nodes.flow_control import PROGRESS_QOS, PROGRESS_TOPIC
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterEvent
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import NodeNameNonExistentError
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
import service_calls
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

CONFIG = Path(__file__).resolve().parents[1] / 'config'
NODE = '/flapper_sim'
FAST = ('-p', 'real_time_factor:=0.0')
# The node steps the core's Radau IIA integrator by 1 ms (1000 steps a period) from rest; the
# core's steady_mean_thrust solves the periodic state to 1e-8.  Once two successive periods
# agree to 1e-4 the node's F is within 1e-6 of the core's at the defaults (measured 6e-7),
# so 1e-3 leaves room for the transient of other configurations without hiding an error.
RTOL = 1e-3
# What the simulator publishes, and how the recorder subscribes to it at start (a truth
# probe subscribes the same way): transient local where the simulator latches (~/parameters).
SIM_TOPICS = {
    '/joint_states': (JointState, False), f'{NODE}/thrust': (WrenchStamped, False),
    f'{NODE}/mean_thrust': (WrenchStamped, False), f'{NODE}/parameters': (ParameterEvent, True),
    '/clock': (Clock, False), '/diagnostics': (DiagnosticArray, False)}
# The sim holds time at 0 until the recorder and the probe are matched on its volatile topics.
WAIT_FOR = ('--wait-for', *(f'{t}:2' for t, (_, durable) in SIM_TOPICS.items() if not durable))
# How long a process may take to end once signalled [s].
STOP_DEADLINE = 120.0
# How long a recorder may take to catch up with what was published [s]: under load it takes
# its backlog at its own pace; only a recorder that stopped taking fails the wait.
RECORD_DEADLINE = 240.0


def nanoseconds(stamp) -> int:
    """Return a ``builtin_interfaces/Time`` in nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds(stamp) -> float:
    """Return a ``builtin_interfaces/Time`` in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def message_ns(message) -> int:
    """Return the stamp [ns] of a Clock, a ParameterEvent or a message with a header."""
    if isinstance(message, Clock):
        return nanoseconds(message.clock)
    if isinstance(message, ParameterEvent):
        return nanoseconds(message.stamp)
    return nanoseconds(message.header.stamp)


def when(message: str) -> tuple[float, float]:
    """Return (t, clock) from a service response of the node: '... t = 0.1 s, clock = 2 s'."""
    found = re.search(r't = (\S+) s, clock = (\S+) s', message)
    assert found, message
    return float(found[1]), float(found[2])


class NodeProbe:
    """
    A node of the test process with its own executor: waits on conditions, calls services.

    :param deadline: how long :meth:`spin_until` waits by default [s]; a call waits at least
        the service calls' own deadline (service_calls.py).
    :param poll: the longest spin between two looks at the condition when nothing arrives [s].
    """

    def __init__(self, context, name: str = 'probe', *, deadline: float = 30.0,
                 poll: float = 0.02) -> None:
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.deadline = deadline
        self.poll = poll
        self._clients: dict[str, Any] = {}

    def spin_until(self, done: Callable[[], Any], what: str | None = None,
                   timeout: float | None = None) -> Any:
        """Spin until ``done()`` is true; return it; fail the test after ``timeout`` [s]."""
        timeout = self.deadline if timeout is None else timeout
        end = time.monotonic() + timeout
        while not (result := done()):
            if time.monotonic() > end:
                raise AssertionError(f'timed out after {timeout} s waiting for '
                                     f'{what or getattr(done, "__qualname__", done)}')
            self.executor.spin_once(timeout_sec=self.poll)
        return result

    def endpoints(self, kind: str, name: str, namespace: str = '/'
                  ) -> list[tuple[str, list[str]]]:
        """
        Return node ``name``'s ``kind`` (publisher, subscriber, service) names and types.

        Empty until discovery knows the node by name, which can come after its services
        answer: rclpy raises ``NodeNameNonExistentError`` until then.
        """
        by_node = getattr(self.node, f'get_{kind}_names_and_types_by_node')
        try:
            return by_node(name, namespace)
        except NodeNameNonExistentError:
            return []

    def client(self, kind, name: str):
        """Return this probe's client of service ``name``, made once."""
        if name not in self._clients:
            self._clients[name] = self.node.create_client(kind, name)
        return self._clients[name]

    def call(self, kind, name: str, request, timeout: float | None = None) -> Any:
        """Call service ``name`` (service_calls.call: deadline and retries); return the answer."""
        if timeout is None:
            timeout = max(self.deadline, service_calls.DEADLINE)
        return service_calls.call(self.executor, self.client(kind, name), request,
                                  timeout=timeout)

    def pause(self, paused: bool, node: str = NODE) -> SetBool.Response:
        return self.call(SetBool, f'{node}/pause', SetBool.Request(data=paused))

    def set_parameters(self, **values: Any) -> None:
        """Set the sim's parameters in one call; each must be accepted."""
        request = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        results = self.call(SetParameters, f'{NODE}/set_parameters', request).results
        assert all(r.successful for r in results), results

    def activity(self) -> Any:
        """Return what changes while messages arrive (see :meth:`quiet`)."""
        raise NotImplementedError

    def quiet(self, seconds: float = 0.5) -> None:
        """Spin until :meth:`activity` has not changed for ``seconds`` (the sim is paused)."""
        last = [self.activity(), time.monotonic()]

        def still():
            if self.activity() != last[0]:
                last[:] = [self.activity(), time.monotonic()]
            return time.monotonic() - last[1] > seconds
        self.spin_until(still, 'the topics to fall quiet')

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


class WireProbe(NodeProbe):
    """
    An independent subscriber: the wire bytes of every message on ``topics``, as they arrive.

    :param topics: topic -> message type (volatile, depth 10000), or -> (type, True) for a
        latched topic (transient local), or -> (type, QoSProfile).
    """

    def __init__(self, context, topics: dict[str, Any], name: str = 'probe',
                 **options: Any) -> None:
        super().__init__(context, name, **options)
        self.types: dict[str, type] = {}
        self.payloads: dict[str, list[bytes]] = {t: [] for t in topics}
        # When DDS delivered each message to this reader (system clock, ns), as the
        # recorder's log_time is: set on arrival, however late this process takes it.
        self.received_ns: dict[str, list[int]] = {t: [] for t in topics}
        self.sequences: dict[str, list[int]] = {t: [] for t in topics}
        for topic, spec in topics.items():
            kind, qos = spec if isinstance(spec, tuple) else (spec, False)
            if not isinstance(qos, QoSProfile):
                qos = QoSProfile(depth=10000, durability=DurabilityPolicy.TRANSIENT_LOCAL
                                 if qos else DurabilityPolicy.VOLATILE)
            self.types[topic] = kind
            self.node.create_subscription(kind, topic, self._taker(topic), qos, raw=True)

    def _taker(self, topic: str) -> Callable[..., None]:
        def take(data: bytes, info: dict[str, Any]) -> None:
            self.payloads[topic].append(data)
            self.received_ns[topic].append(info['received_timestamp'])
            self.sequences[topic].append(info['publication_sequence_number'])
        return take

    @property
    def counts(self) -> dict[str, int]:
        return {t: len(p) for t, p in self.payloads.items()}

    def activity(self) -> dict[str, int]:
        return self.counts

    def gaps(self, topic: str) -> int:
        """Messages of a lone publisher that this probe missed (by sequence number)."""
        sequence = self.sequences[topic]
        return sum(b - a - 1 for a, b in zip(sequence, sequence[1:]) if b > a + 1)

    def messages(self, topic: str) -> list:
        from rclpy.serialization import deserialize_message
        return [deserialize_message(p, self.types[topic]) for p in self.payloads[topic]]


def truth_probe(context) -> WireProbe:
    """Return a WireProbe of everything the sim publishes, subscribed as the recorder is."""
    return WireProbe(context, SIM_TOPICS, 'truth_probe', deadline=120.0)


class SimProbe(NodeProbe):
    """A client node of the sim: subscriptions that keep what arrives (decoded), and calls."""

    def __init__(self, context, deadline: float = 30.0) -> None:
        super().__init__(context, 'probe', deadline=deadline)
        self.received: dict[str, list] = {}
        qos = QoSProfile(depth=1000)
        for topic, kind in (('/joint_states', JointState), (f'{NODE}/thrust', WrenchStamped),
                            (f'{NODE}/mean_thrust', WrenchStamped), ('/clock', Clock),
                            ('/diagnostics', DiagnosticArray),
                            (f'{NODE}/markers', MarkerArray),
                            ('/parameter_events', ParameterEvent)):
            self.received[topic] = []
            self.node.create_subscription(kind, topic, self.received[topic].append, qos)
        # Every client made before the node starts: a server drops a response to a client
        # whose reply reader it has not matched yet ('failed to send response (timeout)' in
        # its log), which a client made just before its first call risks under load.
        for kind, name in ((GetParameters, f'{NODE}/get_parameters'),
                           (SetParameters, f'{NODE}/set_parameters'),
                           (DescribeParameters, f'{NODE}/describe_parameters'),
                           (Trigger, f'{NODE}/reset'), (Trigger, f'{NODE}/step'),
                           (SetBool, f'{NODE}/pause')):
            self.client(kind, name)

    def activity(self) -> dict[str, int]:
        return {t: len(m) for t, m in self.received.items()}

    def set_parameter(self, name: str, value: Any, timeout: float | None = None):
        """Set one parameter as ``ros2 param set`` does; return its SetParametersResult."""
        parameter = Parameter(name, value=value).to_parameter_msg()
        request = SetParameters.Request(parameters=[parameter])
        return self.call(SetParameters, f'{NODE}/set_parameters', request,
                         timeout=timeout).results[0]

    def get(self, *names: str) -> dict[str, Any]:
        response = self.call(GetParameters, f'{NODE}/get_parameters',
                             GetParameters.Request(names=list(names)))
        values = {name: Parameter.from_parameter_msg(ParameterMsg(name=name, value=value)).value
                  for name, value in zip(names, response.values)}
        # rclpy gives a double array as an array.array: as a list, to compare with one.
        return {name: v.tolist() if isinstance(v, double_array) else v
                for name, v in values.items()}

    def trigger(self, service: str, timeout: float | None = None) -> Trigger.Response:
        return self.call(Trigger, f'{NODE}/{service}', Trigger.Request(), timeout=timeout)

    def means(self, after: float = -1.0) -> list[float]:
        """Return the mean thrusts F = -force.x of the periods that ended after ``after``."""
        return [-m.wrench.force.x for m in self.received[f'{NODE}/mean_thrust']
                if seconds(m.header.stamp) > after]

    def latest_stamp(self) -> float:
        clocks = self.received['/clock']
        return seconds(clocks[-1].clock) if clocks else 0.0

    def resume(self) -> None:
        """Wait until the node's publishers reach this probe, then un-pause it."""
        for topic in self.received:
            self.spin_until(lambda: self.node.count_publishers(topic) > 0)
        assert self.pause(False).success

    def change(self, name: str, value: Any) -> float:
        """Set a parameter while paused; return the clock [s] from which it is in force."""
        _, clock = when(self.pause(True).message)
        result = self.set_parameter(name, value)
        assert result.successful, result.reason
        assert self.pause(False).success
        return clock

    def settled_mean(self, after: float, rtol: float = 1e-4) -> float:
        """Wait for two successive periods after ``after`` whose F agree; return the last."""
        def settled():
            f = self.means(after)
            return len(f) >= 2 and abs(f[-1] - f[-2]) <= rtol * abs(f[-1]) and f[-1]
        return self.spin_until(settled)


def start(spawn, probe: SimProbe, *args: str):
    """Start ``sim`` with ``args`` and wait until its parameter service answers."""
    proc = spawn('sim', *args)
    try:
        probe.get('medium')
    except AssertionError:
        raise AssertionError(f'sim did not come up; log: {proc.log_path.read_text()}')
    # The domain is claimed for this test, but a node left running by a process that died
    # holding the claim would answer too (seen: replies in another branch's words). The
    # graph lags both ways: the new node may be listed after its first reply, and one this
    # test stopped a moment ago (a SIGKILL says no goodbye) until its lease ends. Wait for
    # exactly one before calling the domain shared.

    def names():
        return [n for n, _ in probe.node.get_node_names_and_namespaces()]
    try:
        # Fast DDS's default lease is 20 s: wait well beyond it.
        probe.spin_until(lambda: names().count(NODE[1:]) == 1, timeout=max(probe.deadline, 60.0))
    except AssertionError:
        raise AssertionError(f'another {NODE} in this test domain: {names()}') from None
    return proc


def load_file(probe: NodeProbe, path: Path) -> list:
    """Send ``path`` as ``ros2 param load`` does: rclpy's client, one SetParameters call."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(probe.node, NODE)
    probe.spin_until(lambda: client.services_are_ready())
    future = client.load_parameter_file(str(path), use_wildcard=True)
    return probe.spin_until(future.done) and future.result().results


def diagnostics_values(probe: SimProbe, after: int = 0) -> dict[str, str]:
    """Wait for a diagnostics status of the simulation beyond the first ``after``; return it."""
    def found():
        statuses = [s for a in probe.received['/diagnostics'] for s in a.status
                    if s.name == 'flapper_sim: simulation']
        return len(statuses) > after and statuses[-1]
    status = probe.spin_until(found)
    return {kv.key: kv.value for kv in status.values}


def log_match(proc, pattern: str) -> re.Match | None:
    return re.search(pattern, proc.log_path.read_text())


def wait_log(probe: NodeProbe, proc, pattern: str) -> re.Match:
    """Spin ``probe`` until ``proc``'s log matches ``pattern``; fail if ``proc`` exits first."""
    def seen():
        match = log_match(proc, pattern)
        assert match or proc.poll() is None, (
            f'{proc.args[0]} exited with {proc.returncode} before logging {pattern!r}:\n'
            f'{proc.log_path.read_text()}')
        return match
    return probe.spin_until(seen, f'{pattern!r} in {proc.log_path.name}')


def logged_json(proc, label: str) -> dict[str, int]:
    """Parse the last ``label: {json}`` line of a process's log."""
    found = re.findall(rf'\b{label}: (\{{.*\}})', proc.log_path.read_text())
    assert found, f'no {label!r} line in the log:\n{proc.log_path.read_text()}'
    return json.loads(found[-1])


def stop(proc, sig: int = signal.SIGINT, timeout: float = STOP_DEADLINE) -> int:
    """Signal ``proc`` and return its exit code."""
    proc.send_signal(sig)
    return proc.wait(timeout=timeout)


def wait_recorded(probe: NodeProbe, published: dict[str, int],
                  timeout: float = RECORD_DEADLINE) -> None:
    """
    Spin ``probe`` until a recorder says it has taken every message of ``published``.

    ``published`` maps topics to the messages their lone publishers sent, numbered 1..N by
    DDS; the recorder says the last number it took of each on its progress topic, whenever
    it changes and once a second.  A recorder stopped then has nothing left to drain: its
    drain after a stop is bounded (recorder.DRAIN_TIMEOUT), and a loaded machine can leave it
    a backlog far longer than that, which the stop would then cut short.
    """
    taken: dict[str, int] | None = getattr(probe, 'recorder_taken', None)
    if taken is None:
        taken = probe.recorder_taken = {}

        def on_progress(status: DiagnosticStatus) -> None:
            taken.update((kv.key, int(kv.value)) for kv in status.values
                         if kv.key.startswith('/'))
        probe.node.create_subscription(DiagnosticStatus, PROGRESS_TOPIC, on_progress,
                                       PROGRESS_QOS)
    try:
        probe.spin_until(lambda: all(taken.get(t, 0) >= n for t, n in published.items()),
                         f'the recorder to take {published}', timeout=timeout)
    except AssertionError as err:
        raise AssertionError(f'{err}; it said it took {taken}') from None
