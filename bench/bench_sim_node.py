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

1. baseline: a bare rclpy node whose 1 kHz timer publishes one ``JointState`` per tick,
   spun by the ``SingleThreadedExecutor`` the node uses and (1b.) by rclpy's experimental
   ``EventsExecutor``, the alternative issue 15 measured;
2. ``sim`` publishing ``joint_states`` and ``~/thrust`` at 1 kHz in real time (goal: both
   at >= 99 % of 1 kHz, using <= 0.5 core), and for both 1. and 2. the percentiles of the
   wall-clock gaps between messages as this process's callbacks see them (issue 15's goal:
   p99 <= 2 ms; the baseline shows what this subscriber itself adds);
3. the core alone: ``Stepper.step(1 ms)`` in a loop, the most ``sim`` can do at full speed
   (steps per CPU second, so that the comparison with 4. holds on a loaded machine);
4. ``sim`` with ``real_time_factor`` 0, 1 ms step, 100 Hz of simulated time (goal: >= 20x
   real time; also whether this subscriber received every message);
5., 6. the same two for the viscous fluid (``config/viscous.yaml``), whose core is cheaper;
7. a bare rclpy loop, no executor: the granular core stepped 1 ms at a time, publishing
   ``/clock``, ``joint_states`` and a ``WrenchStamped`` every 10 steps as the node does, the
   most any rclpy node publishing these messages could reach (issue 15's goal for 4.:
   >= 100x real time, >= 80 % of the core alone).

``--repeat N`` runs the whole set N times, interleaved, for medians on a loaded machine.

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
    import sys
    import rclpy
    import rclpy.executors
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
    if sys.argv[1:] == ['events']:
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():  # EventsExecutor.spin() neither published nor stopped on SIGINT
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    """)


BARE_UNPACED = textwrap.dedent("""
    import rclpy
    from builtin_interfaces.msg import Time
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Stepper
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('bare_loop')
    clock_pub = node.create_publisher(Clock, '/clock', 10)
    joint_pub = node.create_publisher(JointState, 'joint_states', 100)
    thrust_pub = node.create_publisher(WrenchStamped, '/flapper_sim/thrust', 100)
    clock, thrust = Clock(), WrenchStamped()
    joint = JointState(name=['hinge', 'drive'], position=[0.0, 0.0], velocity=[0.0, 0.0],
                       effort=[0.0, 0.0])
    stepper = Stepper(FlapperConfig())
    k = 0
    try:
        while True:
            stepper.step(0.001)
            k += 1
            if k % 10 == 0:
                ns = k * 1_000_000
                now = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
                w = stepper.wrench()
                clock.clock = now
                clock_pub.publish(clock)
                joint.header.stamp = now
                joint.position[0], joint.velocity[0] = stepper.theta, stepper.theta_dot
                joint.effort[1] = -w.force_y
                joint_pub.publish(joint)
                thrust.header.stamp = now
                thrust.wrench.force.x, thrust.wrench.force.y = w.force_x, w.force_y
                thrust_pub.publish(thrust)
    except KeyboardInterrupt:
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
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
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
    parser.add_argument('--repeat', type=int, default=1, help='runs of the whole set')
    args = parser.parse_args()

    domain, lock = claim_domain()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env = dict(os.environ)
    import rclpy
    from rclpy.context import Context
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    joint, thrust = ('/joint_states', JointState), ('/flapper_sim/thrust', WrenchStamped)
    sim = str(BIN / 'sim')
    try:
        for run in range(args.repeat):
            print(f'run {run + 1} of {args.repeat}; load average {os.getloadavg()}', flush=True)
            one_run(context, sim, joint, thrust, args, env)
    finally:
        rclpy.try_shutdown(context=context)
        lock.close()
    return 0


def one_run(context, sim, joint, thrust, args, env) -> None:
    """Measure every case once, printing as it goes."""
    from rosgraph_msgs.msg import Clock
    rates, cpu, _ = measure(context, [sys.executable, '-c', BASELINE], [joint],
                            args.seconds, env)
    base_rate, base_cpu = rates['/joint_states'], cpu
    print(f'1. bare rclpy 1 kHz timer: {base_rate:7.1f} Hz  {base_cpu:.3f} core; '
          f'{measure.gaps[joint[0]]}')
    rates, cpu, _ = measure(context, [sys.executable, '-c', BASELINE, 'events'], [joint],
                            args.seconds, env)
    print(f'1b. the same, EventsExecutor: {rates[joint[0]]:7.1f} Hz  {cpu:.3f} core; '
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
          '(goal, issue 15: p99 <= 2 ms, <= 0.3 core)')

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
        if medium == 'granular':
            granular_core = steps_per_cpu
    rates, cpu, rtf = measure(context, [sys.executable, '-c', BARE_UNPACED],
                              [joint, thrust, clock], args.seconds, env, stamp_of=sim_time)
    print(f'7. bare rclpy loop, granular, publishing every 10 steps: {rtf:.1f}x real time '
          f'on {cpu:.3f} core = {rtf * 1000 / cpu:.0f} steps per CPU second '
          f'({rtf * 1000 / cpu / granular_core:.0%} of the core alone)', flush=True)


if __name__ == '__main__':
    sys.exit(main())
