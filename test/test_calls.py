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
Service calls with a lost reply (flapper_ros/nodes/calls.py), against real servers over DDS.

Each server is a real rclpy node in its own context (its own DDS participant, as another
process has) spun in a thread.  It drops a request by raising from its callback, which
rclpy's executor does before sending the reply: the request was taken and acted on, and no
reply ever leaves, as when DDS drops a reply sent before the client's reply reader matched
(issue 25).  The callers are the package's own: :func:`call_with_retry`,
:class:`RetryingCall`, and the ``optimizer`` executable against a target whose first replies
are lost.
"""

from __future__ import annotations

import re
import threading
import time
from typing import Callable

from flapper_ros.nodes.calls import call_with_retry, CallError, RetryingCall
import pytest
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor, ParameterType,
                                ParameterValue, SetParametersResult)
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import SetBool

SERVICE = '/lossy/answer'
# Short attempts, so that a lost reply costs the test a second; the whole call's deadline
# stays generous for a loaded machine (an answer that comes takes what it takes).
ATTEMPT = 1.0
DEADLINE = 60.0


class Dropped(Exception):
    """Raised by a server's callback: the request is taken, and no reply is sent."""


class LossyServer:
    """
    Real servers in their own context and thread, which lose the replies ``drop`` picks.

    :param drop: ``drop(service, k, request)`` says whether the reply to the ``k``-th
        request (from 1) of ``service`` is lost.
    """

    def __init__(self, domain: int, drop: Callable[[str, int, object], bool],
                 name: str = 'lossy', *, parameter_services: bool = True) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context,
                         start_parameter_services=parameter_services)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.drop = drop
        self.requests: dict[str, list] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def serve(self, kind, name: str, answer: Callable) -> None:
        """Serve ``name``: ``answer(request, response)`` fills the reply not dropped."""
        def callback(request, response):
            with self._lock:
                seen = self.requests.setdefault(name, [])
                seen.append(request)
                k = len(seen)
            if self.drop(name, k, request):
                raise Dropped(name)
            answer(request, response)
            return response
        self.node.create_service(kind, name, callback)

    def start(self) -> LossyServer:
        self._thread.start()
        return self

    def seen(self, name: str) -> list:
        with self._lock:
            return list(self.requests.get(name, []))

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Dropped:
                pass

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def caller(rclpy_context):
    node = Node('caller', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()


@pytest.fixture
def lossy(ros_domain):
    made: list[LossyServer] = []

    def make(drop, **kwargs) -> LossyServer:
        made.append(LossyServer(ros_domain, drop, **kwargs))
        return made[-1]
    yield make
    for server in made:
        server.close()


def answering(server: LossyServer) -> LossyServer:
    """Serve SERVICE: the reply's message is the number of the request it answers."""
    def answer(request, response):
        response.success = True
        response.message = str(len(server.seen(SERVICE)))
    server.serve(SetBool, SERVICE, answer)
    return server.start()


def test_a_lost_reply_is_asked_again_and_the_caller_gets_the_answer(caller, lossy):
    node, executor = caller
    server = answering(lossy(lambda _, k, __: k == 1))
    client = node.create_client(SetBool, SERVICE)
    response = call_with_retry(client, SetBool.Request(data=True), executor=executor,
                               deadline=DEADLINE, attempt_timeout=ATTEMPT)
    seen = server.seen(SERVICE)
    # The first request reached the server (and was lost on the way back); the answer is to
    # one sent again (the second, or a later one on a machine slow to answer in ATTEMPT).
    assert len(seen) >= 2 and all(r.data for r in seen)
    assert response.success and 2 <= int(response.message) <= len(seen)


def test_a_server_that_never_answers_gives_a_bounded_error(caller, lossy):
    node, executor = caller
    server = answering(lossy(lambda *_: True))
    client = node.create_client(SetBool, SERVICE)
    with pytest.raises(CallError) as raised:
        call_with_retry(client, SetBool.Request(data=True), executor=executor,
                        deadline=4 * ATTEMPT, attempt_timeout=ATTEMPT)
    message = str(raised.value)
    found = re.fullmatch(rf'no answer from {SERVICE} within 4 s \((\d+) attempts\)', message)
    assert found, message
    attempts = int(found[1])
    assert attempts >= 2
    # Every attempt counted was sent: the server sees each (reliable delivery).
    spin_until(executor, lambda: len(server.seen(SERVICE)) >= attempts)


def test_a_request_that_is_not_idempotent_is_sent_once(caller, lossy):
    node, executor = caller
    # Requests with data True are lost; with data False answered.
    server = answering(lossy(lambda _, __, request: request.data))
    client = node.create_client(SetBool, SERVICE)
    with pytest.raises(CallError) as raised:
        call_with_retry(client, SetBool.Request(data=True), executor=executor,
                        deadline=3 * ATTEMPT, attempt_timeout=ATTEMPT, idempotent=False)
    assert str(raised.value) == (
        f'no answer from {SERVICE} within 3 s: the request may or may not have been carried '
        'out (not asked again: it is not idempotent)')
    # A request the server answers, from the same client: DDS delivers its requests in
    # order, so the server has seen every earlier one when this one is answered.
    answer = call_with_retry(client, SetBool.Request(data=False), executor=executor,
                             deadline=DEADLINE, attempt_timeout=ATTEMPT)
    assert answer.message == '2'
    assert [r.data for r in server.seen(SERVICE)] == [True, False]


def test_a_service_that_never_appears_is_named(caller):
    node, executor = caller
    client = node.create_client(SetBool, '/nobody/answer')
    with pytest.raises(CallError, match=r'^the service /nobody/answer did not appear within '
                                        r'2 s$'):
        call_with_retry(client, SetBool.Request(data=True), executor=executor,
                        deadline=2.0, attempt_timeout=ATTEMPT)


def test_a_server_that_appears_while_the_caller_waits_answers(caller, lossy):
    node, executor = caller
    client = node.create_client(SetBool, SERVICE)
    started: list[LossyServer] = []

    def start_the_server() -> None:
        # Between two turns of the caller's executor: the client exists and is waiting.
        if not started:
            started.append(answering(lossy(lambda _, k, __: k == 1)))
    response = call_with_retry(client, SetBool.Request(data=True), executor=executor,
                               deadline=DEADLINE, attempt_timeout=ATTEMPT,
                               check=start_the_server)
    assert started and response.success and int(response.message) >= 2


def spin_until(executor, done: Callable[[], bool], timeout: float = DEADLINE) -> None:
    """Spin ``executor`` until ``done()``; fail after ``timeout`` [s]."""
    end = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < end, f'timed out after {timeout} s'
        executor.spin_once(timeout_sec=0.05)


@pytest.mark.parametrize('lost', [1, 1000])
def test_a_retrying_call_from_callbacks_ends_once(caller, lossy, lost):
    node, executor = caller
    server = answering(lossy(lambda _, k, __: k <= lost))
    client = node.create_client(SetBool, SERVICE)
    timers = len(list(node.timers))
    ends: list[tuple] = []
    deadline = DEADLINE if lost == 1 else 3 * ATTEMPT
    RetryingCall(node, client, SetBool.Request(data=True),
                 lambda response, error: ends.append((response, error)),
                 deadline=deadline, attempt_timeout=ATTEMPT)
    spin_until(executor, lambda: ends)
    (response, error), = ends
    if lost == 1:
        assert error is None and response.success and int(response.message) >= 2
    else:
        assert response is None
        assert re.fullmatch(rf'no answer from {SERVICE} within 3 s \(\d+ attempts\)',
                            str(error)), error
    assert len(server.seen(SERVICE)) >= 2
    # Its timer is gone with it: nothing polls, and nothing is called again.
    assert len(list(node.timers)) == timers
    executor.spin_once(timeout_sec=2 * ATTEMPT)
    assert len(ends) == 1


def described(request, response) -> None:
    response.descriptors = [ParameterDescriptor(
        name=name, type=ParameterType.PARAMETER_DOUBLE,
        floating_point_range=[FloatingPointRange(from_value=0.1, to_value=10.0)])
        for name in request.names]


def current(request, response) -> None:
    response.values = [ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1.3)
                       for _ in request.names]


def applied(request, response) -> None:
    response.results = [SetParametersResult(successful=True) for _ in request.parameters]


def test_the_optimizer_asks_its_target_again_when_replies_are_lost(spawn, lossy):
    # The optimizer's first contact with its target (describe), and its first change (set),
    # lose their replies; it asks again, reads the value and sets its first probe.
    first = {'/target/describe_parameters', '/target/set_parameters'}
    target = lossy(lambda name, k, _: name in first and k == 1, name='target',
                   parameter_services=False)
    target.serve(DescribeParameters, '/target/describe_parameters', described)
    target.serve(GetParameters, '/target/get_parameters', current)
    target.serve(SetParameters, '/target/set_parameters', applied)
    target.start()
    optimizer = spawn('optimizer', '--once', '--ros-args', '-p', 'target_node:=/target',
                      '-p', 'thrust_topic:=/target/mean_thrust')
    end = time.monotonic() + DEADLINE + 30.0
    while len(target.seen('/target/set_parameters')) < 2:
        assert optimizer.poll() is None, optimizer.log_path.read_text()
        assert time.monotonic() < end, optimizer.log_path.read_text()
        time.sleep(0.05)
    described_twice = target.seen('/target/describe_parameters')
    assert len(described_twice) >= 2
    assert all(list(r.names) == ['stiffness'] for r in described_twice)
    assert target.seen('/target/get_parameters')
    sets = target.seen('/target/set_parameters')
    # The same change asked again: one probe's value, not two.
    values = {tuple((p.name, p.value.double_value) for p in r.parameters) for r in sets}
    assert len(values) == 1, values
    log = optimizer.log_path.read_text()
    assert 'tuning /target stiffness from 1.3' in log, log
