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
A Foxglove WebSocket protocol client for the tests, independent of foxglove-sdk.

It speaks the protocol as the Foxglove app does, over the ``websockets`` package: reads the
``serverInfo`` and ``advertise`` JSON messages, sends ``subscribe``, and takes the binary
message-data frames (opcode 1, uint32 subscription id, uint64 log time [ns], payload; all
little-endian).  It decodes nothing itself: :func:`decoder` builds a CDR reader from the
advertised ``ros2msg`` schema text with rosbags, which knows nothing of rclpy either.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import socket
import struct
import threading
import time
from typing import Any, Callable

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = 'foxglove.sdk.v1'
# How the server's error status begins when it refuses a subscription to a channel it does
# not know (yet).
REFUSED = 'Unknown channel ID: '
MESSAGE_DATA = 1


@dataclass
class Received:
    """One message-data frame."""

    topic: str
    log_time: int
    payload: bytes


class FoxgloveClient:
    """
    A connection to a Foxglove WebSocket server; a thread takes what it sends.

    :param port: the server's port on the loopback.
    :param receive_buffer: the socket's receive buffer [bytes] (None: the system's); a small
        one makes a client that stops reading back up its server quickly.
    :param max_queue: frames the websockets library buffers before it stops reading the
        socket.
    """

    def __init__(self, port: int, *, receive_buffer: int | None = None,
                 max_queue: int = 1024) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if receive_buffer is not None:
            # Before connect, so that the window TCP advertises is this small from the start.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        sock.connect(('127.0.0.1', port))
        self.ws = connect(f'ws://127.0.0.1:{port}', sock=sock, subprotocols=[SUBPROTOCOL],
                          max_size=None, max_queue=max_queue, open_timeout=60, close_timeout=1,
                          legacy=True)
        self.lock = threading.Lock()
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}  # channel id -> advertised channel
        self.by_topic: dict[str, dict[str, Any]] = {}
        self.received: list[Received] = []
        self._subscriptions: dict[int, str] = {}  # subscription id -> topic
        self.refused: list[int] = []  # channels whose subscription the server refused
        self._reading = threading.Event()
        self._reading.set()
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while True:
                self._reading.wait()
                frame = self.ws.recv()
                if isinstance(frame, str):
                    self._control(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    subscription, log_time = struct.unpack_from('<IQ', frame, 1)
                    with self.lock:
                        topic = self._subscriptions.get(subscription)
                        if topic is not None:
                            self.received.append(Received(topic, log_time, bytes(frame[13:])))
        except (ConnectionClosed, OSError):
            pass
        finally:
            self.closed.set()

    def _control(self, message: dict[str, Any]) -> None:
        again = []
        with self.lock:
            if message['op'] == 'status' and str(message.get('message')).startswith(REFUSED):
                # foxglove-sdk sends an advertisement before it enters the channel in this
                # client's map (connected_client.rs, advertise_channels), and refuses a
                # subscription that comes in between: ask again, as a careful client would.
                channel_id = int(message['message'][len(REFUSED):])
                self.refused.append(channel_id)
                topic = self.channels.get(channel_id, {}).get('topic')
                again = [{'id': subscription, 'channelId': channel_id}
                         for subscription, name in self._subscriptions.items() if name == topic]
            elif message['op'] == 'serverInfo':
                self.server_info = message
            elif message['op'] == 'advertise':
                for channel in message['channels']:
                    self.channels[channel['id']] = channel
                    self.by_topic[channel['topic']] = channel
            elif message['op'] == 'unadvertise':
                for channel_id in message['channelIds']:
                    channel = self.channels.pop(channel_id, None)
                    if channel is not None:
                        self.by_topic.pop(channel['topic'], None)
        if again:
            self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': again}))

    def wait_for(self, condition: Callable[[], Any], what: str, timeout: float = 120.0) -> Any:
        """Wait until ``condition()`` is true (polled), or fail naming ``what``."""
        deadline = time.monotonic() + timeout
        while not (result := condition()):
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            assert not self.closed.is_set(), f'the server closed the connection ({what})'
            time.sleep(0.01)
        return result

    def subscribe(self, topics: list[str] | None = None) -> None:
        """Subscribe to ``topics`` once advertised (None: every channel advertised now)."""
        if topics is not None:
            self.wait_for(lambda: all(t in self.by_topic for t in topics),
                          f'the advertise of {topics}')
        with self.lock:
            chosen = [self.by_topic[t] for t in (topics or list(self.by_topic))]
            subscriptions = []
            for channel in chosen:
                subscription = len(self._subscriptions) + 1
                self._subscriptions[subscription] = channel['topic']
                subscriptions.append({'id': subscription, 'channelId': channel['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))

    def messages(self, topic: str) -> list[Received]:
        with self.lock:
            return [r for r in self.received if r.topic == topic]

    def count(self, topic: str) -> int:
        with self.lock:
            return sum(1 for r in self.received if r.topic == topic)

    def pause(self) -> None:
        """Stop reading: what the server sends backs up in the socket, then in the server."""
        self._reading.clear()

    def resume(self) -> None:
        self._reading.set()

    def close(self) -> None:
        self.resume()
        self.ws.close()
        self._thread.join(timeout=30)

    def abort(self) -> None:
        """Drop the TCP connection without a WebSocket close handshake."""
        self.ws.socket.shutdown(socket.SHUT_RDWR)
        self.ws.socket.close()
        # The library's thread notices when its close timeout (1 s) runs out; not waited for.
        self.resume()


def decoder(channel: dict[str, Any]) -> Callable[[bytes], Any]:
    """Return a function decoding a channel's CDR payloads, built from its advertised schema."""
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg', channel
    typestore = get_typestore(Stores.EMPTY)
    typestore.register(get_types_from_msg(channel['schema'], channel['schemaName']))
    name = channel['schemaName']
    return lambda payload: typestore.deserialize_cdr(payload, name)
