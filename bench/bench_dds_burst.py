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
Bursts through Fast DDS's shared-memory transport: its defaults against ``dds_profile``'s.

Run ``.venv/bin/python bench/bench_dds_burst.py [--bursts 6] [--size 5000] [--pairs 2]``.
A writer process (the sim's writer profile) sends ``--bursts`` bursts of ``--size``
serialized ``joint_states``, each as fast as it can, into a reader process (the recorder's
reader profile) that takes them as they come; the reader prints how many arrived, at what
rate, how late (each message's receive time against its source time) and its CPU per
message.  Each pair runs once with Fast DDS's shared-memory transport as it comes (the
profiles without their transports: 512 messages a port, a 512 kB segment) and once with
``dds_profile``'s, interleaved, so the load is the same for both.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import textwrap

from flapper_ros.nodes import dds_profile
from flapper_ros.nodes.domains import claim_domain

READER = textwrap.dedent("""
    import json, sys, time
    from flapper_ros.nodes import dds_profile
    total = int(sys.argv[1])
    dds_profile.use_reader_profile(1000000)
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from flapper_ros.nodes.rclpy_internals import take_raw
    rclpy.init()
    node = rclpy.create_node('burst_reader')
    subscription = node.create_subscription(JointState, '/burst', lambda data: None,
                                            QoSProfile(depth=10000), raw=True)
    print('ready', flush=True)
    late = []
    end = time.monotonic() + 120
    while len(late) < total and time.monotonic() < end:
        taken = take_raw(subscription, JointState, 1000)
        if taken and not late:
            wall, cpu = time.monotonic(), time.process_time()
        late.extend((info['received_timestamp'] - info['source_timestamp']) / 1e6
                    for _, info in taken)
        if not taken:
            time.sleep(0.001)
    wall, cpu = time.monotonic() - wall, time.process_time() - cpu
    late.sort()
    print(json.dumps({'received': len(late), 'rate': len(late) / wall,
                      'median_ms': late[len(late) // 2], 'max_ms': late[-1],
                      'cpu_us': 1e6 * cpu / len(late)}), flush=True)
    """)

WRITER = textwrap.dedent("""
    import sys, time
    from flapper_ros.nodes import dds_profile
    bursts, size = int(sys.argv[1]), int(sys.argv[2])
    dds_profile.use_writer_profile()
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('burst_writer')
    publisher = node.create_publisher(JointState, '/burst', QoSProfile(depth=10000))
    data = serialize_message(JointState(name=['hinge', 'drive'], position=[0.1, 0.2],
                                        velocity=[0.3, 0.4], effort=[0.5, 0.6]))
    while publisher.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(1.0)
    send = publisher.handle.publish_raw
    for _ in range(bursts):
        for _ in range(size):
            send(data)
    print('acked', publisher.wait_for_all_acked(Duration(seconds=60)), flush=True)
    """)


def run(env: dict[str, str], bursts: int, size: int) -> dict:
    reader = subprocess.Popen([sys.executable, '-c', READER, str(bursts * size)], env=env,
                              text=True, stdout=subprocess.PIPE)
    try:
        if reader.stdout.readline().strip() != 'ready':
            raise SystemExit('the reader did not start')
        subprocess.run([sys.executable, '-c', WRITER, str(bursts), str(size)], env=env,
                       check=True, capture_output=True, timeout=300)
        return json.loads(reader.stdout.readline())
    finally:
        if reader.poll() is None:
            reader.kill()
        reader.wait()


def stale_ports(domain: int) -> list[Path]:
    """
    Return the shared-memory port files of ``domain``'s first participants already there.

    Fast DDS opens a port file that exists with the capacity it was made with; one is left
    behind by a process killed while using it (``fastdds shm clean`` removes those).
    """
    base = 7400 + 250 * domain
    return [path for k in range(20)
            if (path := Path(f'/dev/shm/fastrtps_port{base + 10 + k}')).exists()]


def claim_clean_domain():
    """Return a claimed ROS domain (and its lock) with no port file left behind, if any."""
    held = []
    domain, lock = claim_domain()
    while stale_ports(domain) and len(held) < 50:
        held.append(lock)
        domain, lock = claim_domain()
    for other in held:
        other.close()
    if stale_ports(domain):
        print(f'warning: domain {domain} has port files left by killed processes: '
              f'{", ".join(p.name for p in stale_ports(domain))}; their capacity holds')
    return domain, lock


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--bursts', type=int, default=6)
    parser.add_argument('--size', type=int, default=5000)
    parser.add_argument('--pairs', type=int, default=2)
    args = parser.parse_args()
    domain, lock = claim_clean_domain()
    env = {k: v for k, v in os.environ.items() if k not in dds_profile.PROFILE_VARIABLES}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    # The same profiles without their transports: Fast DDS's built-in ones.
    defaults = dds_profile.PROFILES.format(transports='', body='\n'.join((
        dds_profile.READER.format(samples=1000000),
        dds_profile.WRITER.format(suppression_ns=dds_profile.NACK_SUPPRESSION_NS))))
    with tempfile.TemporaryDirectory() as work:
        profile = Path(work) / 'defaults.xml'
        profile.write_text(defaults)
        cases = {'Fast DDS transports': dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile)),
                 'dds_profile': env}
        print(f'{args.bursts} bursts of {args.size} joint_states, writer process to reader '
              'process')
        for _ in range(args.pairs):
            for name, case_env in cases.items():
                r = run(case_env, args.bursts, args.size)
                print(f'   {name:20s} received {r["received"]:6d}  {r["rate"]:7.0f} msgs/s  '
                      f'late: median {r["median_ms"]:7.1f} ms, max {r["max_ms"]:7.1f} ms  '
                      f'reader {r["cpu_us"]:5.1f} us CPU a message  (load '
                      f'{os.getloadavg()[0]:.1f})', flush=True)
    lock.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
