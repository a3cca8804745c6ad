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

"""The tests' Foxglove client against a server that refuses its first subscription."""

import json
import struct
import threading

from foxglove_client import FoxgloveClient, MESSAGE_DATA, REFUSED, SUBPROTOCOL
from websockets.sync.server import serve

CHANNEL = {'id': 7, 'topic': '/joint_states', 'encoding': 'cdr',
           'schemaName': 'sensor_msgs/msg/JointState', 'schema': '', 'schemaEncoding': 'ros2msg'}


def refusing_once(websocket) -> None:
    """Advertise one channel; refuse the first subscription to it, as foxglove-sdk can."""
    websocket.send(json.dumps({'op': 'serverInfo', 'name': 'test', 'capabilities': []}))
    websocket.send(json.dumps({'op': 'advertise', 'channels': [CHANNEL]}))
    subscribes = 0
    for text in websocket:
        request = json.loads(text)
        if request['op'] != 'subscribe':
            continue
        subscribes += 1
        if subscribes == 1:
            websocket.send(json.dumps({'op': 'status', 'level': 2,
                                       'message': f"{REFUSED}{CHANNEL['id']}"}))
            continue
        subscription = request['subscriptions'][0]['id']
        websocket.send(struct.pack('<BIQ', MESSAGE_DATA, subscription, 42) + b'payload')


def test_a_refused_subscription_is_asked_for_again():
    with serve(refusing_once, '127.0.0.1', 0, subprotocols=[SUBPROTOCOL]) as server:
        threading.Thread(target=server.serve_forever, daemon=True).start()
        client = FoxgloveClient(server.socket.getsockname()[1])
        try:
            client.subscribe(['/joint_states'])
            client.wait_for(lambda: client.count('/joint_states'), 'the message', timeout=30)
            assert client.refused == [CHANNEL['id']]
            assert [(r.log_time, r.payload) for r in client.messages('/joint_states')] == [
                (42, b'payload')]
        finally:
            client.close()
            server.shutdown()
