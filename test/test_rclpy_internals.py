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
The private rclpy API the nodes use (flapper_ros/nodes/rclpy_internals.py), on real nodes.

Each internal is pinned to the rclpy version it was written against, and exercised for real
(a node in-process, overrides from real ``--ros-args``, the real ``set_parameters`` service,
a real raw subscription), so that an rclpy upgrade that breaks one fails here by name.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path
import re
import sys
import time
from typing import Any
import xml.etree.ElementTree as ElementTree

from flapper_ros.nodes.rclpy_internals import (coerce_integer_overrides,
                                               declare_double_array, InOrderParameterService,
                                               raw_publisher, RCLPY_VERSION, take_raw)
import pytest
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.exceptions import InvalidParameterTypeException, ParameterUninitializedException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
import service_calls
from std_msgs.msg import Float64

RECHECK = ('flapper_ros/nodes/rclpy_internals.py was written against rclpy {pinned}, and '
           'rclpy {installed} is installed: recheck every function there against the new '
           "rclpy's source, then set RCLPY_VERSION")
DOUBLE = ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE)


def installed_rclpy() -> str:
    # rclpy's own distribution (its setup egg-info, in a wheel install and in a ROS install
    # alike); the ros-jazzy-rclpy wheel's version is the wheel's, not rclpy's.
    return importlib.metadata.version('rclpy')


def test_the_internals_match_the_installed_rclpy():
    installed = installed_rclpy()
    assert installed == RCLPY_VERSION, RECHECK.format(pinned=RCLPY_VERSION, installed=installed)


def test_rclpy_package_xml_agrees_where_installed():
    # The same version in rclpy's package.xml, where the install puts it (share/rclpy).
    package_xml = Path(sys.prefix, 'share', 'rclpy', 'package.xml')
    if not package_xml.exists():
        pytest.skip(f'no {package_xml}')
    version = ElementTree.parse(package_xml).getroot().findtext('version')
    assert version == installed_rclpy()


@pytest.fixture
def node_with_int_overrides(rclpy_context):
    node = Node('internals_overrides', context=rclpy_context,
                cli_args=['--ros-args', '-p', 'stiffness:=2', '-p', 'amplitude:=3'])
    yield node
    node.destroy_node()


def test_integer_overrides_become_doubles(node_with_int_overrides):
    node = node_with_int_overrides
    coerce_integer_overrides(node, ['stiffness'])
    assert node.declare_parameter('stiffness', 1.0, DOUBLE).value == 2.0
    assert node.get_parameter('stiffness').type_ == Parameter.Type.DOUBLE
    # Why it is needed: an override not coerced is refused by the DOUBLE declaration.  If
    # this starts passing, rclpy coerces by itself and the internal can go.
    with pytest.raises(InvalidParameterTypeException):
        node.declare_parameter('amplitude', 1.0, DOUBLE)


def test_an_empty_double_array_is_declared_as_one(rclpy_context):
    # Without an event for the declared value: test_sim_node's rejected-values test.
    node = Node('internals_arrays', context=rclpy_context,
                cli_args=['--ros-args', '-p', 'empty:=[]', '-p', 'whole:=[1, 2]',
                          '-p', 'given:=[0.5]'])
    names = ('empty', 'whole', 'given', 'unset')
    try:
        # Why it is needed: rclpy types a default [] as a byte array, and leaves one declared
        # by its type unset (rcl gives the override [] as unset too), which reading refuses.
        assert node.declare_parameter('bytes', []).type_ == Parameter.Type.BYTE_ARRAY
        node.declare_parameter('typed', Parameter.Type.DOUBLE_ARRAY)
        with pytest.raises(ParameterUninitializedException):
            node.get_parameter('typed')
        for name in names:
            declare_double_array(node, name, ParameterDescriptor())
        values = {name: node.get_parameter(name) for name in names}
        assert {n: p.type_ for n, p in values.items()} == dict.fromkeys(
            names, Parameter.Type.DOUBLE_ARRAY)
        assert {n: list(p.value) for n, p in values.items()} == {
            'empty': [], 'whole': [1.0, 2.0], 'given': [0.5], 'unset': []}
        # Statically typed as declared: a double array is taken, an integer one refused.
        assert node.set_parameters([Parameter('unset', Parameter.Type.DOUBLE_ARRAY,
                                              [3.0])])[0].successful
        assert not node.set_parameters([Parameter('unset', value=[1])])[0].successful
    finally:
        node.destroy_node()


def call(executor: SingleThreadedExecutor, client, request):
    return service_calls.call(executor, client, request)


def test_in_order_parameter_service_gets_each_request_whole(rclpy_context):
    node = Node('internals_in_order', context=rclpy_context, start_parameter_services=False)
    caller = Node('internals_caller', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    executor.add_node(caller)
    requests: list[list[Parameter]] = []

    def set_whole(parameters: list[Parameter]) -> list[SetParametersResult]:
        requests.append(parameters)
        return [SetParametersResult(successful=p.name == 'a', reason=f'saw {p.name}')
                for p in parameters]

    try:
        service = InOrderParameterService(node, set_whole)
        assert node._parameter_service is service
        node.declare_parameter('a', 1.0)
        request = SetParameters.Request(parameters=[
            Parameter('a', Parameter.Type.DOUBLE, 2.0).to_parameter_msg(),
            Parameter('b', Parameter.Type.DOUBLE, 3.0).to_parameter_msg()])
        client = caller.create_client(SetParameters, '/internals_in_order/set_parameters')
        response = call(executor, client, request)
        assert [[(p.name, p.value) for p in r] for r in requests] == [[('a', 2.0), ('b', 3.0)]]
        assert [(r.successful, r.reason) for r in response.results] == [
            (True, 'saw a'), (False, 'saw b')]
        # The other services are rclpy's own.
        client = caller.create_client(GetParameters, '/internals_in_order/get_parameters')
        response = call(executor, client, GetParameters.Request(names=['a']))
        assert [v.double_value for v in response.values] == [1.0]
    finally:
        executor.shutdown()
        caller.destroy_node()
        node.destroy_node()


def _raw_pair(node: Node, topic: str) -> tuple[Any, Any, float]:
    """Return a raw subscription and a publisher on ``topic``, matched, and a deadline."""
    qos = QoSProfile(depth=100)
    subscription = node.create_subscription(Float64, topic, lambda _: None, qos, raw=True)
    publisher = node.create_publisher(Float64, topic, qos)
    deadline = time.monotonic() + 10.0
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    return subscription, publisher, deadline


def _take(subscription: Any, count: int, limit: int,
          deadline: float) -> list[tuple[bytes, dict]]:
    """Take ``count`` messages with :func:`take_raw`, at most ``limit`` a call."""
    taken: list[tuple[bytes, dict]] = []
    while len(taken) < count and time.monotonic() < deadline:
        batch = take_raw(subscription, Float64, limit)
        assert len(batch) <= limit
        taken.extend(batch)
        if not batch:
            time.sleep(0.01)
    return taken


def test_take_raw_takes_what_is_queued_up_to_the_limit(rclpy_context):
    node = Node('internals_take', context=rclpy_context)
    try:
        subscription, publisher, deadline = _raw_pair(node, '/internals_take')
        values = [float(k) for k in range(7)]
        for value in values:
            publisher.publish(Float64(data=value))
        taken = _take(subscription, len(values), 3, deadline)
        assert [deserialize_message(data, Float64).data for data, _ in taken] == values
        for _, info in taken:
            # What the recorder reads from the info.
            assert info['source_timestamp'] > 0 and info['received_timestamp'] > 0
            assert 'publication_sequence_number' in info
        assert take_raw(subscription, Float64, 3) == []
    finally:
        node.destroy_node()


def test_raw_publisher_publishes_serialised_messages(rclpy_context):
    from rclpy.serialization import serialize_message
    node = Node('internals_publish', context=rclpy_context)
    try:
        subscription, publisher, deadline = _raw_pair(node, '/internals_publish')
        publish = raw_publisher(publisher)
        values = [float(k) for k in range(5)]
        for value in values:
            publish(serialize_message(Float64(data=value)))
        taken = _take(subscription, len(values), 10, deadline)
        assert [deserialize_message(data, Float64).data for data, _ in taken] == values
    finally:
        node.destroy_node()


# The private names of rclpy the internals touch, and its C extension.
PRIVATE = re.compile(r'\b(_parameter_overrides|_set_parameters_callback|_parameter_service|'
                     r'take_message|publish_raw|_parameters|_rclpy|_get_node)\b')


def test_no_other_module_touches_these_privates():
    package = Path(__file__).resolve().parents[1] / 'flapper_ros'
    found = [f'{path.relative_to(package)}: {match.group()}'
             for path in sorted(package.rglob('*.py')) if path.name != 'rclpy_internals.py'
             for match in PRIVATE.finditer(path.read_text())]
    assert not found, 'private rclpy API outside nodes/rclpy_internals.py'
