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
A stand-in for the simulator's topics, run as its own process by the recorder tests.

Node ``flapper_sim`` with a few parameters publishes, per tick at ``--rate`` Hz for
``--count`` ticks: ``/joint_states`` and ``/flapper_sim/thrust`` every tick, ``/clock`` every
tick, ``/flapper_sim/mean_thrust`` every 10th, ``/diagnostics`` every 100th.  It waits until
every publisher has ``--subscribers`` matched subscriptions (and, with ``--go FILE``, until that
file exists: the test's word that every subscription has matched its publisher too, which DDS
may learn later than the publisher learns of the subscription), waits for every message to be
acknowledged at the end, prints ``elapsed: SECONDS`` (of publishing) and ``published: {json
counts}`` and, with ``--hold``, keeps serving its parameters until SIGINT.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--rate', type=float, default=500.0)
    parser.add_argument('--count', type=int, default=500)
    parser.add_argument('--subscribers', type=int, default=1)
    parser.add_argument('--joints', type=int, default=1, help='joints per JointState')
    parser.add_argument('--depth', type=int, default=1000, help='publisher queue depth')
    parser.add_argument('--hold', action='store_true', help='stay up until SIGINT')
    parser.add_argument('--go', metavar='FILE', help='after the match, wait for FILE to exist')
    parser.add_argument('--ack-timeout', type=float, default=10.0,
                        help='how long to wait for every subscriber to acknowledge [s]')
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node('flapper_sim')
    node.declare_parameter('stiffness', 2.5)
    node.declare_parameter('drive_frequency', 1.0)
    node.declare_parameter('medium', 'granular')
    qos = QoSProfile(depth=args.depth)
    publishers = {
        '/joint_states': node.create_publisher(JointState, '/joint_states', qos),
        '/flapper_sim/thrust': node.create_publisher(WrenchStamped, '/flapper_sim/thrust', qos),
        '/flapper_sim/mean_thrust': node.create_publisher(
            WrenchStamped, '/flapper_sim/mean_thrust', qos),
        '/clock': node.create_publisher(Clock, '/clock', qos),
        '/diagnostics': node.create_publisher(DiagnosticArray, '/diagnostics', qos),
    }
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=_spin, args=(executor,), daemon=True)
    spinner.start()

    deadline = time.monotonic() + 60.0
    while any(p.get_subscription_count() < args.subscribers for p in publishers.values()):
        if time.monotonic() > deadline:
            print('timed out waiting for subscribers', flush=True)
            return 2
        time.sleep(0.01)
    print('matched', flush=True)
    while args.go and not os.path.exists(args.go):
        if time.monotonic() > deadline:
            print(f'timed out waiting for {args.go}', flush=True)
            return 2
        time.sleep(0.01)

    counts = dict.fromkeys(publishers, 0)
    names = [f'joint_{i}' for i in range(args.joints)]
    print('publishing', flush=True)
    period = 1.0 / args.rate
    start = time.monotonic()
    for tick in range(args.count):
        stamp = node.get_clock().now().to_msg()
        joint = JointState(name=names, position=[0.001 * tick] * args.joints,
                           velocity=[0.5] * args.joints)
        joint.header.stamp = stamp
        # effort stays empty: a trailing empty float64[] is where re-serialized CDR differs
        # from the wire bytes (ROSBAG2_MCAP.md section 5).
        messages = {'/joint_states': joint, '/clock': Clock(clock=stamp)}
        thrust = WrenchStamped()
        thrust.header.stamp = stamp
        thrust.header.frame_id = 'rod'
        thrust.wrench.force.x = float(tick)
        messages['/flapper_sim/thrust'] = thrust
        if tick % 10 == 0:
            messages['/flapper_sim/mean_thrust'] = thrust
        if tick % 100 == 0:
            status = DiagnosticStatus(name='flapper_sim', message=f'tick {tick}')
            messages['/diagnostics'] = DiagnosticArray(status=[status])
            messages['/diagnostics'].header.stamp = stamp
        for topic, message in messages.items():
            publishers[topic].publish(message)
            counts[topic] += 1
        delay = start + (tick + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - start
    acked = True
    for publisher in publishers.values():
        acked = publisher.wait_for_all_acked(Duration(seconds=args.ack_timeout)) and acked
    print(f'elapsed: {elapsed:.6f}', flush=True)
    print(f'acked: {str(acked).lower()}', flush=True)
    print('published: ' + json.dumps(counts, sort_keys=True), flush=True)
    try:
        while args.hold and rclpy.ok():
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        # Shut down first: that wakes the spinning thread, which must end before the node.
        rclpy.try_shutdown()
        spinner.join(timeout=10)
        node.destroy_node()
    return 0


def _spin(executor: SingleThreadedExecutor) -> None:
    try:
        executor.spin()
    except (ExternalShutdownException, KeyboardInterrupt):
        pass


if __name__ == '__main__':
    sys.exit(main())
