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
Every use of rclpy's private API by the nodes, in one place.

rclpy keeps no promise about these: each may change in any release.  They were written
against :data:`RCLPY_VERSION`, and ``test/test_rclpy_internals.py`` exercises each one on a
real node and fails, naming this module, when the installed rclpy is another version: on an
upgrade, recheck each function here against the new rclpy source, then move the pin.

- :func:`coerce_integer_overrides`: ``Node._parameter_overrides``, the ``--ros-args -p`` and
  parameter-file values before they are declared.
- :func:`declare_double_array`: ``Node._parameter_overrides`` again, and ``Node._parameters``,
  where a declared parameter's value is kept.
- :class:`InOrderParameterService`: ``ParameterService._set_parameters_callback`` and
  ``_set_parameters_atomically_callback``, the handlers of the two setting services,
  ``Node._parameter_service``, where rclpy keeps its parameter services, and a service's
  ``callback_group`` attribute with ``CallbackGroup.add_entity``, to move the setting
  services into a callback group of their own.
- :func:`take_raw`: ``Subscription.handle.take_message``, the C extension's take that the
  executor itself uses.
- :func:`raw_publisher`: ``Publisher.handle.publish_raw``, the C extension's publish of a
  serialised message that ``Publisher.publish`` calls.
"""

from __future__ import annotations

from typing import Any, Awaitable, Callable, Iterable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

# The version of rclpy (its own distribution, ``importlib.metadata.version('rclpy')``, the
# version in its package.xml) that this module was written against and checked with.
RCLPY_VERSION = '7.1.5'


def coerce_integer_overrides(node: Node, names: Iterable[str]) -> None:
    """
    Turn the INTEGER overrides of the parameters ``names`` into DOUBLE ones, before declaring.

    ``--ros-args -p stiffness:=2`` (or ``stiffness: 2`` in a parameter file) arrives as an
    INTEGER, which declaring a DOUBLE parameter refuses ("expecting type DOUBLE").  No
    public hook sees overrides (pre-set callbacks do not run on declaration), so this
    converts them where rclpy 7 keeps them: the private dict ``Node._parameter_overrides``
    (name -> :class:`Parameter`), read by ``declare_parameters``.  Nothing happens if the
    dict is absent.

    :param node: a node whose parameters ``names`` are not declared yet.
    :param names: the names of its floating-point parameters.
    """
    overrides = getattr(node, '_parameter_overrides', {})
    for name in names:
        value = overrides.get(name)
        if value is not None and value.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(value.value))


# The array types rclpy gives a list: an empty one always as the first of them it tries.
ARRAY_TYPES = frozenset({Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY,
                         Parameter.Type.INTEGER_ARRAY, Parameter.Type.DOUBLE_ARRAY,
                         Parameter.Type.STRING_ARRAY})


def double_array(parameter: Parameter) -> Parameter:
    """
    Return ``parameter`` as a DOUBLE_ARRAY if it is an empty array or an integer one.

    rclpy types a list by its items (``Parameter.Type.from_parameter_value``), so ``[]``
    arrives as a BYTE_ARRAY and ``[1, 2]`` as an INTEGER_ARRAY; both are double arrays to a
    parameter declared as one.  Anything else is returned as it is (rclpy refuses it then).
    """
    kind, value = parameter.type_, parameter.value
    if kind in ARRAY_TYPES and not len(value) or kind == Parameter.Type.INTEGER_ARRAY:
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in value])
    return parameter


def declare_double_array(node: Node, name: str, descriptor: ParameterDescriptor) -> None:
    """
    Declare the DOUBLE_ARRAY parameter ``name`` with the default ``[]``.

    rclpy 7 cannot do that publicly: a default ``[]`` is typed BYTE_ARRAY, and a parameter
    declared by its type alone is left unset (reading it raises; rcl also gives an override
    ``-p name:=[]`` as unset) until set, which publishes a change on ``/parameter_events``
    that nobody made.  So an integer override is made a DOUBLE_ARRAY first and an empty one
    (from Python: a BYTE_ARRAY) dropped, as declaring would retype it by its items
    (``Node._parameter_overrides``); the parameter is declared by type, and if no override
    gave it a value, ``[]`` is put where rclpy keeps values (``Node._parameters``), with no
    callback and no event, as a declaration with a default would.
    """
    overrides = getattr(node, '_parameter_overrides', {})
    if name in overrides:
        override = double_array(overrides[name])
        if override.type_ == Parameter.Type.DOUBLE_ARRAY and not len(override.value):
            del overrides[name]
        else:
            overrides[name] = override
    descriptor.dynamic_typing = False
    declared = node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor)
    if declared.type_ == Parameter.Type.NOT_SET:
        node._parameters[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])


class InOrderParameterService(ParameterService):
    """
    rclpy's parameter services, with each ``SetParameters`` request handed over whole.

    rclpy's own ``SetParameters`` handler (the private ``_set_parameters_callback``) sets the
    parameters of one request one by one, each checked against the values before it.  This
    subclass overrides that handler to pass the whole request to ``set_parameters``, which
    returns one result per parameter (``SimNode.set_parameters_in_order``).  The other five
    parameter services are rclpy's.

    Both setting services (``SetParameters``, ``SetParametersAtomically``) may first await
    ``prepare`` with the request's parameters, a coroutine that does in the background what
    validating them would take long for (rclpy calls the on-set callbacks synchronously);
    the handlers are coroutines for that, and may have a callback group of their own, so
    that the node's other callbacks, the other parameter services among them, are served
    meanwhile (a coroutine holds its callback group until it returns).

    The node must be made with ``start_parameter_services=False``; the service is kept in
    ``Node._parameter_service``, where rclpy keeps the one it would have started.

    :param node: the node whose parameter services these are.
    :param set_parameters: sets a request's parameters; one result each, in order.
    :param prepare: awaited with a request's parameters before they are set.
    :param callback_group: the group of the two setting services (default: the node's).
    """

    def __init__(self, node: Node,
                 set_parameters: Callable[[list[Parameter]], list[SetParametersResult]],
                 prepare: Callable[[list[Parameter]], Awaitable[None]] | None = None,
                 callback_group: CallbackGroup | None = None) -> None:
        super().__init__(node)
        self._set_whole = set_parameters
        self._prepare = prepare
        node._parameter_service = self
        if callback_group is not None:
            for service in node.services:
                if service.srv_type in (SetParameters, SetParametersAtomically):
                    service.callback_group = callback_group
                    callback_group.add_entity(service)

    async def _set_parameters_callback(self, request: Any, response: Any) -> Any:
        parameters = [Parameter.from_parameter_msg(p) for p in request.parameters]
        if self._prepare is not None:
            await self._prepare(parameters)
        response.results.extend(self._set_whole(parameters))
        return response

    async def _set_parameters_atomically_callback(self, request: Any, response: Any) -> Any:
        parameters = [Parameter.from_parameter_msg(p) for p in request.parameters]
        if self._prepare is not None:
            await self._prepare(parameters)
        node = self._get_node()
        try:
            response.result = node.set_parameters_atomically(parameters)
        except ParameterNotDeclaredException as err:
            response.result = SetParametersResult(successful=False, reason=str(err))
        return response


def take_raw(subscription: Subscription, message_type: Any,
             limit: int) -> list[tuple[bytes, dict[str, Any]]]:
    """
    Take up to ``limit`` queued messages of a raw subscription, without the executor.

    An executor round per message costs several times what recording one does; this is the
    executor's own take (``Executor._take_subscription``): ``take_message`` on the
    subscription's C handle (``rclpy._rclpy_pybind11.Subscription``, not public API), under
    the handle's lock.

    :param subscription: a subscription made with ``raw=True``.
    :param message_type: its message class.
    :param limit: the most messages to take.
    :return: ``(serialized message, message info)`` pairs in arrival order, the info as the
        executor passes it to a callback (``source_timestamp``, ``received_timestamp``, ...).
    """
    taken: list[tuple[bytes, dict[str, Any]]] = []
    handle = subscription.handle
    with handle:
        while len(taken) < limit:
            message = handle.take_message(message_type, True)
            if message is None:
                break
            taken.append(message)
    return taken


def raw_publisher(publisher: Publisher) -> Callable[[bytes], None]:
    """
    Return the function that publishes a serialised message on ``publisher``, as it does.

    ``Publisher.publish(data)`` with ``bytes`` calls ``publish_raw`` on the publisher's C
    handle (``rclpy._rclpy_pybind11.Publisher``, not public API) inside the handle's
    context and after two type checks, which cost more than the C call itself without a
    reader (1.1 us against 2.3-2.9 us a message here).  The caller must not use it once
    the publisher is destroyed (the sim destroys one only under the lock it publishes in).
    Anything else that publishes (a test's stand-in) gives its own ``publish``.
    """
    if isinstance(publisher, Publisher):
        return publisher.handle.publish_raw
    return publisher.publish
