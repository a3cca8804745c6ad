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
How long a sim started beside a subscriber takes to reach it, by the subscriber's profile.

Run ``.venv/bin/python bench/bench_discovery.py [--starts 10]``.  For each of Fast DDS's
default participant and the package's (``dds_profile.participant_profile``, announcing every
0.5 s), a child process loads that profile and subscribes to ``/joint_states``, then starts
``flapper sim`` ``--starts`` times, one after another, each on a domain of its own, and times
its first message from the start.  Prints each time, and how many took more than 2 s: the
newcomer that missed the subscriber's first answer waits for its next announcement.
Last figures (idle 2-core machine, 12 then 20 starts): default 0 of 12 and 4 of 20 over 2 s
(those at 3.6-3.7 s, the others 0.5-0.8 s); package 0 of 12 and 0 of 20 (at most 1.7 s).
"""

from __future__ import annotations

import argparse
import subprocess
import sys

# One subscriber process: its profile, then the sim's starts; prints each first message [s].
SUBSCRIBER = """
import os, signal, subprocess, sys, time
from flapper_ros.nodes import dds_profile
from flapper_ros.nodes.domains import claim_domain
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
path = dds_profile.use_participant_profile() if sys.argv[1] == 'package' else None
flapper = os.path.join(os.path.dirname(sys.executable), 'flapper')
for start in range(int(sys.argv[2])):
    domain, lock = claim_domain()
    with lock:
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        node = rclpy.create_node('bench_discovery', context=context)
        if path is not None:  # read with the first participant; the sim chooses its own
            os.environ.pop(dds_profile.PROFILE_VARIABLES[0])
            path.unlink()
            path = None
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        got = []
        node.create_subscription(JointState, '/joint_states',
                                 lambda m: got.append(time.monotonic()), 10)
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        started = time.monotonic()
        sim = subprocess.Popen([flapper, 'sim'], env=env, stderr=subprocess.DEVNULL)
        while not got and time.monotonic() - started < 30:
            executor.spin_once(timeout_sec=0.01)
        sim.send_signal(signal.SIGINT)
        sim.wait()
        print(f'{got[0] - started:.2f}' if got else 'nan', flush=True)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--starts', type=int, default=10, help='sim starts per profile')
    args = parser.parse_args()
    for profile in ('default', 'package'):
        done = subprocess.run([sys.executable, '-c', SUBSCRIBER, profile, str(args.starts)],
                              capture_output=True, text=True, timeout=60 * args.starts)
        if done.returncode != 0:
            sys.stderr.write(done.stderr)
            return 1
        times = [float(t) for t in done.stdout.split()]
        late = sum(not t <= 2.0 for t in times)
        print(f'{profile:8s} first message [s]: {" ".join(f"{t:.2f}" for t in times)}; '
              f'{late} of {len(times)} over 2 s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
