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
How fast the ``sim`` node runs, against baselines measured in the same run on this machine.

Run ``.venv/bin/python bench/bench_sim_node.py [--seconds 10]``.  Each case starts a process
and measures it from this one, with real subscriptions: the rate at which messages arrive
[Hz of wall time] and the CPU the process uses [cores, from /proc].

1. baseline: a bare rclpy node whose 1 kHz timer publishes one ``JointState`` per tick;
2. ``sim`` publishing ``joint_states`` and ``~/thrust`` at 1 kHz in real time (goal: both
   at >= 99 % of 1 kHz, using <= 0.5 core), and for both 1. and 2. the percentiles of the
   wall-clock gaps between messages as this process's callbacks see them (issue 15's goal:
   p99 <= 2 ms; the baseline shows what this subscriber itself adds);
3. the core alone: ``Stepper.step(1 ms)`` in a loop, the most ``sim`` can do at full speed
   (steps per CPU second, so that the comparison with 4. holds on a loaded machine);
4. ``sim`` with ``real_time_factor`` 0, 1 ms step, 100 Hz of simulated time (goal: >= 20x
   real time; also whether this subscriber received every message);
5., 6. the same two for the viscous fluid (``config/viscous.yaml``), whose core is cheaper.

The machine may be shared: the CPU figures are per process, and each case's ratio is to a
baseline measured minutes apart, so run it on a quiet machine for absolute numbers.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import textwrap
import time

from flapper_ros.nodes.domains import claim_domain

BIN = Path(sys.executable).parent
CONFIG = Path(__file__).resolve().parents[1] / 'config'
TICK = os.sysconf('SC_CLK_TCK')

BASELINE = textwrap.dedent("""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('bare_timer')
    pub = node.create_publisher(JointState, 'joint_states', 100)
    msg = JointState(name=['hinge'], position=[0.0], velocity=[0.0], effort=[0.0])
    def tick():
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
    node.create_timer(0.001, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    """)


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


class Meter:
    """Subscriptions in this process that count what arrives and keep the last stamp."""

    def __init__(self, context, topics) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        self.node = rclpy.create_node('bench_meter', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.counts = {topic: 0 for topic, _ in topics}
        self.last = {topic: None for topic, _ in topics}
        # Wall times at which each message reached its callback (a Python controller's view).
        self.arrivals: dict[str, list[float]] = {topic: [] for topic, _ in topics}
        for topic, kind in topics:
            self.node.create_subscription(kind, topic, self._counter(topic),
                                          QoSProfile(depth=1000))

    def _counter(self, topic):
        arrivals = self.arrivals[topic]

        def count(msg):
            arrivals.append(time.monotonic())
            self.counts[topic] += 1
            self.last[topic] = msg
        return count

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def wait_for_all(self, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while not all(self.counts.values()):
            if time.monotonic() > end:
                raise SystemExit(f'no messages on some topic: {self.counts}')
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def measure(context, command, topics, seconds, env, stamp_of=None):
    """Start ``command``; after 2 s of warm-up measure rates, CPU, and simulated time."""
    meter = Meter(context, topics)
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        meter.wait_for_all()
        meter.spin_for(2.0)
        for arrivals in meter.arrivals.values():
            arrivals.clear()
        counts0, cpu0, wall0 = dict(meter.counts), cpu_seconds(proc.pid), time.monotonic()
        sim0 = stamp_of(meter) if stamp_of else None
        meter.spin_for(seconds)
        wall = time.monotonic() - wall0
        cpu = (cpu_seconds(proc.pid) - cpu0) / wall
        rates = {t: (meter.counts[t] - counts0[t]) / wall for t in meter.counts}
        sim = (stamp_of(meter) - sim0) / wall if stamp_of else None
        measure.gaps = {t: gap_percentiles(a) for t, a in meter.arrivals.items()}
    finally:
        proc.send_signal(2)
        proc.wait(timeout=20)
        meter.close()
    return rates, cpu, sim


def gap_percentiles(arrivals: list[float]) -> str:
    """Say the p50, p90, p99 and largest inter-arrival gaps [ms] of a topic's messages."""
    gaps = sorted(b - a for a, b in zip(arrivals, arrivals[1:]))
    if not gaps:
        return 'no gaps'

    def at(q: float) -> float:
        return 1e3 * gaps[min(len(gaps) - 1, int(q * len(gaps)))]
    return (f'gaps p50 {at(0.5):.2f} ms, p90 {at(0.9):.2f} ms, p99 {at(0.99):.2f} ms, '
            f'max {1e3 * gaps[-1]:.2f} ms')


def core_rate(seconds: float, medium: str) -> tuple[float, float]:
    """Return steps per wall second and per CPU second of the core's stepper alone."""
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Stepper
    stepper = Stepper(FlapperConfig(medium=medium))
    start, cpu, steps = time.perf_counter(), time.process_time(), 0
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            stepper.step(0.001)
        steps += 100
    return steps / (time.perf_counter() - start), steps / (time.process_time() - cpu)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measuring window [s]')
    args = parser.parse_args()

    domain, lock = claim_domain()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env = dict(os.environ)
    import rclpy
    from rclpy.context import Context
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    joint, thrust = ('/joint_states', JointState), ('/flapper_sim/thrust', WrenchStamped)
    sim = str(BIN / 'sim')
    try:
        rates, cpu, _ = measure(context, [sys.executable, '-c', BASELINE], [joint],
                                args.seconds, env)
        base_rate, base_cpu = rates['/joint_states'], cpu
        print(f'1. bare rclpy 1 kHz timer: {base_rate:7.1f} Hz  {base_cpu:.3f} core; '
              f'{measure.gaps[joint[0]]}')

        rates, cpu, _ = measure(
            context, [sim, '--ros-args', '-p', 'publish_rate:=1000.0', '-p', 'time_step:=0.001'],
            [joint, thrust], args.seconds, env)
        print(f'2. sim at 1 kHz, real time: joint_states {rates[joint[0]]:7.1f} Hz '
              f'({rates[joint[0]] / 1000:.1%} of 1 kHz, {rates[joint[0]] / base_rate:.2f}x '
              f'baseline), thrust {rates[thrust[0]]:7.1f} Hz '
              f'({rates[thrust[0]] / 1000:.1%}); {cpu:.3f} core '
              f'({cpu / base_cpu:.2f}x baseline)')
        print(f'   joint_states {measure.gaps[joint[0]]}; thrust {measure.gaps[thrust[0]]} '
              '(goal, issue 15: p99 <= 2 ms)')

        clock = ('/clock', Clock)

        def sim_time(meter):
            msg = meter.last['/clock']
            return msg.clock.sec + 1e-9 * msg.clock.nanosec

        media = (('granular', 'flapper.yaml'), ('viscous', 'viscous.yaml'))
        for case, (medium, yaml) in enumerate(media):
            steps, steps_per_cpu = core_rate(min(args.seconds, 5.0), medium)
            print(f'{3 + 2 * case}. {medium} core alone: {steps:8.0f} steps/s of 1 ms = '
                  f'{steps / 1000:.1f}x real time ({steps_per_cpu:.0f} steps per CPU second)')
            rates, cpu, rtf = measure(
                context, [sim, '--ros-args', '--params-file', str(CONFIG / yaml),
                          '-p', 'real_time_factor:=0.0'],
                [joint, thrust, clock], args.seconds, env, stamp_of=sim_time)
            expected = 100 * rtf
            # Per CPU second too, so that other load on the machine cancels out of the ratio.
            print(f'{4 + 2 * case}. {medium} sim, real_time_factor 0, 1 ms step, 100 Hz: '
                  f'{rtf:.1f}x real time on {cpu:.3f} core = {rtf * 1000 / cpu:.0f} steps per '
                  f'CPU second ({rtf * 1000 / cpu / steps_per_cpu:.0%} of the core alone); '
                  f'received joint_states {rates[joint[0]] / expected:.1%}, thrust '
                  f'{rates[thrust[0]] / expected:.1%} of those published')
    finally:
        rclpy.try_shutdown(context=context)
        lock.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
