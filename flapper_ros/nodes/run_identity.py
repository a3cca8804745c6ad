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
The identity of one run of the ``sim`` node: a random id and the wall time it started.

Declared as the read-only parameters of
:data:`~flapper_ros.core.parameters.RUN_IDENTITY`, so that ``ros2 param get`` shows them and
every ``~/parameters`` set (which holds all the node's parameters) carries them: a bag that
spans a restart of the sim then says, with every set, which run it belongs to.  Overrides
(``-p run_id:=...``, a params file) are ignored: the identity is drawn, never configured, so
that two runs cannot share one.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
import secrets

from flapper_ros.core.parameters import RUN_ID, RUN_IDENTITY, RUN_STARTED
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node


@dataclass(frozen=True)
class RunIdentity:
    """One run: ``run_id`` (16 hexadecimal digits) and ``started`` (ISO 8601, UTC)."""

    run_id: str
    started: str

    @classmethod
    def new(cls) -> RunIdentity:
        """Draw a new identity: 64 random bits, and the wall-clock time now."""
        now = datetime.now(timezone.utc).isoformat(timespec='microseconds')
        return cls(secrets.token_hex(8), now.replace('+00:00', 'Z'))


def declare_run_identity(node: Node) -> RunIdentity:
    """Draw a new identity and declare it as the node's read-only parameters."""
    identity = RunIdentity.new()
    values = {RUN_ID: identity.run_id, RUN_STARTED: identity.started}
    node.declare_parameters('', [
        (row.name, values[row.name],
         ParameterDescriptor(description=row.description, read_only=True,
                             type=ParameterType.PARAMETER_STRING))
        for row in RUN_IDENTITY], ignore_override=True)
    return identity
