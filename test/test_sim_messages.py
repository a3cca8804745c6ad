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
The sim's messages packed as CDR (``sim_messages.CdrLayout``) are the ones rclpy serialises.

rclpy's ``serialize_message`` (rmw_fastrtps) is the reference: for random stamps, values,
frames and joint lists, the packed bytes deserialise to the same message, have its length,
and differ from rclpy's bytes only in alignment padding, which rmw leaves uninitialised and
the layout writes as zeros.
"""

from __future__ import annotations

import random

from flapper_ros.core.stepper import Wrench
from flapper_ros.nodes.sim_messages import NS_PER_S, SimMessages
from geometry_msgs.msg import WrenchStamped
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

DRAWS = 500
# Stamps up to the largest a builtin_interfaces/Time holds (int32 seconds).
LAST_NS = (2**31 - 1) * NS_PER_S + NS_PER_S - 1


def text(draw: random.Random, longest: int) -> str:
    # Lengths 0 to `longest`, so every alignment of what follows occurs; non-ASCII too
    # (CDR counts a string in UTF-8 bytes).
    return ''.join(draw.choice('abz_/0é') for _ in range(draw.randrange(longest + 1)))


def assert_same_but_padding(packed: bytes, message) -> None:
    reference = serialize_message(message)
    assert deserialize_message(packed, type(message)) == message
    assert len(packed) == len(reference)
    assert packed[:4] == reference[:4]  # the encapsulation: CDR, little-endian
    differing = [k for k in range(len(packed)) if packed[k] != reference[k]]
    assert all(packed[k] == 0 for k in differing), differing


def stamped(message, ns: int, frame_id: str):
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(ns, NS_PER_S)
    message.header.frame_id = frame_id
    return message


@pytest.mark.parametrize('seed', range(4))
def test_packed_messages_are_rclpys(seed):
    draw = random.Random(seed)
    messages = SimMessages('flapper_base')
    for _ in range(DRAWS):
        ns = draw.choice([0, LAST_NS, draw.randrange(LAST_NS)])
        messages.frame_id = text(draw, 13)
        names = tuple(text(draw, 9) for _ in range(draw.randrange(1, 7)))
        arrays = [[draw.uniform(-1e6, 1e6) for _ in names] for _ in range(3)]
        joint_state = stamped(JointState(name=list(names), position=arrays[0],
                                         velocity=arrays[1], effort=arrays[2]),
                              ns, messages.frame_id)
        assert_same_but_padding(messages.joints(ns, names, *arrays), joint_state)
        assert messages.joints(ns, list(names), *arrays) == messages.joints(ns, names, *arrays)

        wrench = Wrench(*(draw.uniform(-1e3, 1e3) for _ in range(3)))
        thrust = stamped(WrenchStamped(), ns, messages.frame_id)
        thrust.wrench.force.x, thrust.wrench.force.y, thrust.wrench.torque.z = wrench
        assert_same_but_padding(messages.wrench(ns, wrench), thrust)

        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(ns, NS_PER_S)
        assert messages.clock(ns) == serialize_message(clock)


def test_joint_arrays_of_other_lengths_are_left_to_rclpy():
    # JointState allows empty (or, for rclpy, any) arrays; those go out as the message.
    messages = SimMessages('base')
    for arrays in (([1.0], [], []), ([], [], []), ([1.0, 2.0], [1.0], [3.0])):
        message = messages.joints(5 * NS_PER_S + 7, ('hinge',), *arrays)
        assert isinstance(message, JointState)
        assert message == stamped(JointState(name=['hinge'], position=arrays[0],
                                             velocity=arrays[1], effort=arrays[2]),
                                  5 * NS_PER_S + 7, 'base')
    assert isinstance(messages.joints(0, (), [], [], []), JointState)
