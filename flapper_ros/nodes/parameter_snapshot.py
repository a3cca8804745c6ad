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
The recorded node's parameters, fetched once it is up and stored in the bag.

:class:`ParameterSnapshot` lists and gets them through the node's parameter services
(retried on a lost reply), then adds them to the bag as a Metadata record and as
``custom_data`` in metadata.yaml, in the form of a parameter file.
"""

from __future__ import annotations

import time
from typing import Any, TYPE_CHECKING

from flapper_ros.bag import BagError
from flapper_ros.bag.format import PARAMETERS_RECORD
from flapper_ros.nodes.calls import CallError, RetryingCall
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python
import yaml

if TYPE_CHECKING:
    from flapper_ros.nodes.recorder import Recorder


class ParameterSnapshot:
    """Fetch a node's parameters once it is up, and store them in the bag."""

    def __init__(self, node: Recorder, target: str) -> None:
        self._node = node
        self.target = target
        self.done = not target
        self._busy = False
        if target:
            self._list = node.create_client(ListParameters, f'{target}/list_parameters')
            self._get = node.create_client(GetParameters, f'{target}/get_parameters')

    def poll(self) -> None:
        if self.done or self._busy or not self._list.service_is_ready():
            return
        self._busy = True
        # Reads: asked again if a reply is lost; without one, polled again from the start.
        RetryingCall(self._node, self._list, ListParameters.Request(depth=0), self._on_list)

    def report(self) -> None:
        if not self.done:
            self._node.get_logger().warning(
                f'no parameters of {self.target} in the bag: the node did not answer')

    def _on_list(self, response: Any, error: CallError | None) -> None:
        if response is None:
            self._busy = False
            self._node.get_logger().warning(f'{error}; asking again', throttle_duration_sec=10.0)
            return
        names = list(response.result.names)
        request = GetParameters.Request(names=names)
        RetryingCall(self._node, self._get, request,
                     lambda answer, failed: self._on_get(names, answer, failed))

    def _on_get(self, names: list[str], response: Any, error: CallError | None) -> None:
        self._busy = False
        if response is None:
            self._node.get_logger().warning(f'{error}; asking again', throttle_duration_sec=10.0)
            return
        values = {name: parameter_value_to_python(value)
                  for name, value in zip(names, response.values)}
        params_file = yaml.safe_dump({self.target: {'ros__parameters': values}},
                                     sort_keys=True, default_flow_style=False)
        bag = self._node.bag
        try:
            bag.add_metadata(PARAMETERS_RECORD, {
                'node': self.target, 'params_file': params_file,
                'time_ns': str(time.time_ns())})
        except BagError as err:
            self._node.fail(err)
            return
        bag.custom_data[PARAMETERS_RECORD] = params_file
        self.done = True
        self._node.get_logger().info(f'stored {len(values)} parameters of {self.target}')
