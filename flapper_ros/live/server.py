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
The Foxglove WebSocket server of ``flapper view``: ``foxglove-sdk``'s, on its own context.

:class:`LiveServer` advertises a channel per topic (:class:`~.channels.ChannelSpec`),
forwards each serialized message byte for byte with the time it arrived, and keeps count of
which client subscribes to which topic, so that the ROS side takes only what someone
watches (:meth:`LiveServer.wanted`, with a callback on every change).  It knows no ROS.

Slow clients: the SDK gives every client its own queue of outgoing messages,
``message_backlog_size`` deep (:data:`DEFAULT_BACKLOG` here); when a client reads too slowly
its queue fills and its oldest data message is dropped, for that client alone.  Logging a
message never waits for a client, so neither the ROS side nor the sim behind it slows down
(``test/test_view.py`` checks it by counts).  A client whose control messages (advertise,
unadvertise) back up as far is disconnected by the SDK.
"""

from __future__ import annotations

import threading
from typing import Any, Callable

from flapper_ros.core.errors import FlapperError
from flapper_ros.live.channels import ChannelSpec
import foxglove
from foxglove.websocket import ServerListener

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
# Outgoing messages buffered per client before its oldest is dropped: half a second of the
# sim's four 1 kHz topics (SDK default 1024).  Bigger only delays a slow client's view.
DEFAULT_BACKLOG = 2048
# The WebSocket subprotocol foxglove-sdk speaks: the Foxglove WebSocket protocol v1 under
# its new name (the same messages as ``foxglove.websocket.v1``).
SUBPROTOCOL = 'foxglove.sdk.v1'


class ViewError(FlapperError, RuntimeError):
    """The live view could not start or serve; the message says why in one line."""


class LiveServer:
    """
    A Foxglove WebSocket server forwarding serialized messages to its clients.

    :param host: the address to listen on (default the loopback only).
    :param port: the TCP port; 0 picks a free one (:attr:`port` tells which).
    :param backlog: outgoing messages buffered per client before its oldest is dropped.
    :param on_demand: called (from the server's thread) whenever the set of topics that
        some client subscribes to may have changed; it must return at once.
    :raises ViewError: the port cannot be bound (in use, or not allowed).
    """

    def __init__(self, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 backlog: int = DEFAULT_BACKLOG, name: str = 'flapper_ros',
                 on_demand: Callable[[], None] | None = None) -> None:
        if not 0 <= port <= 65535:
            raise ViewError(f'port must be in [0, 65535], got {port}')
        if backlog < 1:
            raise ViewError(f'backlog must be >= 1 message, got {backlog}')
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        self._lock = threading.Lock()
        # topic -> ids of the clients subscribed to it
        self._subscribers: dict[str, set[int]] = {}
        self.on_demand = on_demand
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=_Listener(self), message_backlog_size=backlog)
        except RuntimeError as err:
            raise ViewError(bind_error(host, port, err)) from err

    @property
    def port(self) -> int:
        """Return the TCP port the server listens on."""
        return int(self._server.port)

    def advertise(self, spec: ChannelSpec) -> None:
        """Offer ``spec.topic`` to the clients (again, if it was withdrawn)."""
        schema = foxglove.Schema(name=spec.type_name, encoding=spec.schema_encoding,
                                 data=spec.schema.encode('utf-8'))
        channel = foxglove.Channel(spec.topic, schema=schema,
                                   message_encoding=spec.message_encoding,
                                   context=self._context)
        with self._lock:
            old = self._channels.pop(spec.topic, None)
            self._channels[spec.topic] = channel
        if old is not None:
            old.close()

    def withdraw(self, topic: str) -> None:
        """Stop offering ``topic``; its subscribers are told (unadvertise)."""
        with self._lock:
            channel = self._channels.pop(topic, None)
        if channel is not None:
            channel.close()

    def advertised(self) -> set[str]:
        """Return the topics on offer."""
        with self._lock:
            return set(self._channels)

    def forward(self, topic: str, data: bytes, log_time: int) -> None:
        """
        Send one serialized message of ``topic`` to its subscribers, as it is.

        :param data: the CDR bytes as ROS took them (encapsulation header included).
        :param log_time: its receive time [ns since the epoch], the message's time in the app.
        """
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(data, log_time=log_time)

    def wanted(self) -> set[str]:
        """Return the topics that at least one client subscribes to now."""
        with self._lock:
            return {topic for topic, clients in self._subscribers.items() if clients}

    def stop(self) -> None:
        """Close every connection and the listening socket."""
        self._server.stop()

    def _subscribed(self, client: int, topic: str, subscribed: bool) -> None:
        with self._lock:
            clients = self._subscribers.setdefault(topic, set())
            if subscribed:
                clients.add(client)
            else:
                clients.discard(client)
        if self.on_demand is not None:
            self.on_demand()


class _Listener(ServerListener):
    """The SDK's server listener: subscriptions only (the SDK calls it from its own thread)."""

    def __init__(self, server: LiveServer) -> None:
        self._server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._server._subscribed(client.id, channel.topic, True)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        # Also on a disconnect and when the channel is withdrawn.
        self._server._subscribed(client.id, channel.topic, False)


def bind_error(host: str, port: int, err: Exception) -> str:
    """Return the one-line reason the server could not listen on ``host:port``."""
    text = str(err)
    if 'in use' in text.lower():
        return (f'port {port} on {host} is in use (another flapper view or foxglove_bridge?);'
                ' choose another with --port')
    return f'cannot listen on {host}:{port}: {text.removeprefix("FoxgloveError: ")}'
