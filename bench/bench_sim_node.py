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

Run ``.venv/bin/python bench/bench_sim_node.py [--seconds 10] [--repeat 2]``.  Each case
starts a process and measures it from this one, with real subscriptions taken raw in
batches (the recorder's way): the rate at which messages arrive [Hz of wall time], the
gaps between their DDS reception times [ms], and the CPU the process uses [cores, from
/proc, all its threads].

1. baselines: a bare rclpy node publishing one ``JointState`` at 1 kHz, (1.) from a timer
   in the ``SingleThreadedExecutor``, (1b.) from one in rclpy's experimental
   ``EventsExecutor``, (1c.) from a thread that sleeps to each due instant (the sim's way);
2. ``sim`` publishing ``joint_states`` and ``~/thrust`` at 1 kHz in real time (issue 15:
   both at >= 99 % of 1 kHz, gaps p99 <= 2 ms, <= 0.3 core);
3. the core alone: ``Stepper.step(1 ms)`` in a loop, one Python call a step, what the
   issue's "core alone" was (steps per CPU second, so that the comparison with 4. holds on
   a loaded machine); and ``Stepper.advance(1 ms, 10)``, the compiled runs of steps the
   sim now takes to each message, the most it could do with nothing published;
4. ``sim`` with ``real_time_factor`` 0, 1 ms step, 100 Hz of simulated time (issue 15:
   >= 100x real time, >= 80 % of the core alone; and whether every message arrived,
   counted against the span of the ``joint_states`` stamps, exact on their 10 ms grid);
5., 6. the same two for the viscous fluid (``config/viscous.yaml``), whose core is cheaper;
7. a bare rclpy loop, no executor: the granular core advanced to each message as the sim
   does, publishing ``/clock``, ``joint_states`` and a ``WrenchStamped`` every 10 steps,
   as message objects (what a plain rclpy node does), serialised by the sim's
   ``CdrLayout``, serialised and published 100 at a time (the sim's outbox), and the same
   with ``/clock`` once per batch (the sim's way, unpaced).

``--cases 2,3,4`` runs only those (3 whenever 4 or 7 is asked for: their ratios).

Measured on a 2-core machine shared with other sessions, whose speed varied by 3-4x
within minutes (the core alone 26k-104k steps per CPU second): the ratios within a run
compare, wall rates are the scheduler's.  Micro-measurements: a publish of a message
object to a reader in another process cost 18-32 us of the thread's CPU (13 without a
reader), of which rclpy's conversion of the message is 9-13 us; the serialised bytes
10-19 us (3-5 without a reader); packing them 1-2 us.  Each publish woke the reader,
which preempted the publisher: 6.9 involuntary context switches per set of three
messages published one by one, 1.7 when published 100 at a time.  ``Stepper.step`` is
17-27 us of Python around 2-4 us of compiled code; ``Stepper.advance`` 1.9 us a step in
calls of 10, 6.4 us in calls of 1.

``--seconds 5 --repeat 2``, load average 4.9 then 5.4 (run 1 / run 2):

- 1 kHz, bare: rclpy timer 755 / 936 Hz at 0.21 / 0.26 core (gaps p99 8.5 / 3.7 ms);
  ``EventsExecutor`` 869 / 964 Hz at 0.13 / 0.16 core (p99 6.4 / 3.1 ms); a thread
  sleeping to each due instant 1000 / 1000 Hz at 0.10 / 0.10 core (p99 6.4 / 2.4 ms);
- 1 kHz, sim: 1000 / 1000 Hz on both topics at 0.17 / 0.14 core, gaps p50 1.00 / 1.00,
  p90 1.06 / 1.05, p99 2.9 / 1.6, max 8.1 / 5.5 ms (before the real-time priority and
  the compiled steps, the same day at load 1.7: p99 3.1 ms at 0.40 core);
- rtf 0, granular: the core alone 103k / 99k steps per CPU second (805k-837k in advance
  calls); the sim 117x / 325x real time on 0.57 / 1.15 core, 205k / 283k steps per CPU
  second, 198 % / 286 % of the core alone (24 % / 35 % of its advance calls), every
  message received; viscous 161x / 201x, 245 % / 249 %.  Bare loops, against the core
  alone: message objects 107 % / 113 %, serialised 142 % / 218 %, batched 159 % / 120 %,
  with /clock once per batch 179 % / 178 %: the sim is at the bound of publishing this
  way.  Before (Stepper.step per step, /clock with every set; the same day, load 1.7-4):
  7.8x real time, 32 % of the core alone; the bare loops 24-44 %.

``--repeat N`` runs the whole set N times, interleaved, for the spread on a loaded machine.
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
    if sys.argv[1:] == ['thread']:
        import threading
        import time

        def pace():
            # Sleeps to each due instant (time.sleep is clock_nanosleep to an absolute
            # deadline on CLOCK_MONOTONIC), publishes, and leaves the executor idle.
            due = time.monotonic()
            while rclpy.ok():
                due += 0.001
                delay = due - time.monotonic()
                if delay > 0.0:
                    time.sleep(delay)
                try:
                    tick()
                except Exception:
                    break
        threading.Thread(target=pace, daemon=True).start()
    else:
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
    import sys
    import rclpy
    from builtin_interfaces.msg import Time
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Stepper
    from flapper_ros.core.sim_readings import joint_values
    from flapper_ros.nodes.sim_messages import SimMessages
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    # objects, bytes (the sim's CDR packing), batch (and its outbox), or batch-clock (and
    # /clock once per batch, before it, as the sim does, not with every set).
    mode = sys.argv[1]
    rclpy.init()
    node = rclpy.create_node('bare_loop')
    clock_pub = node.create_publisher(Clock, '/clock', 1000)
    joint_pub = node.create_publisher(JointState, 'joint_states', 1000)
    thrust_pub = node.create_publisher(WrenchStamped, '/flapper_sim/thrust', 1000)
    clock, thrust = Clock(), WrenchStamped()
    joint = JointState(name=['hinge', 'drive'], position=[0.0, 0.0], velocity=[0.0, 0.0],
                       effort=[0.0, 0.0])
    packed = SimMessages('')
    names = ('hinge', 'drive')
    outbox = []
    stepper = Stepper(FlapperConfig())
    k = 0
    try:
        while True:
            k += stepper.advance(0.001, 10 - k % 10)  # the sim's call, to the next message
            if k % 10 == 0:
                ns = k * 1_000_000
                positions, velocities, efforts, w = joint_values(stepper)
                if mode == 'objects':
                    now = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
                    clock.clock = now
                    clock_pub.publish(clock)
                    joint.header.stamp = now
                    joint.position, joint.velocity, joint.effort = positions, velocities, efforts
                    joint_pub.publish(joint)
                    thrust.header.stamp = now
                    thrust.wrench.force.x, thrust.wrench.force.y = w.force_x, w.force_y
                    thrust_pub.publish(thrust)
                    continue
                if mode != 'batch-clock':
                    outbox.append((clock_pub, packed.clock(ns)))
                outbox += [(joint_pub, packed.joints(ns, names, positions, velocities, efforts)),
                           (thrust_pub, packed.wrench(ns, w))]
                if mode == 'bytes' or len(outbox) >= 100:
                    if mode == 'batch-clock':
                        clock_pub.publish(packed.clock(ns))
                    for publisher, message in outbox:
                        publisher.publish(message)
                    outbox.clear()
    except KeyboardInterrupt:
        pass
    """)


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


class Meter:
    """
    Raw subscriptions in this process that count what arrives and keep the last message.

    The messages are taken in batches straight from DDS (the recorder's way, without an
    executor round each), and each one's gap is from its DDS reception time: a Python
    callback per message could not keep up with 2 kHz on a loaded machine, and its wall
    times would measure this process, not the arrivals.
    """

    def __init__(self, context, topics) -> None:
        import rclpy
        from rclpy.qos import QoSProfile
        self.node = rclpy.create_node('bench_meter', context=context)
        self.kinds = dict(topics)
        self.counts = {topic: 0 for topic, _ in topics}
        self._last: dict[str, bytes | None] = {topic: None for topic, _ in topics}
        # DDS reception times of each topic's messages [s] (system clock).
        self.arrivals: dict[str, list[float]] = {topic: [] for topic, _ in topics}
        self._subscriptions = {
            topic: self.node.create_subscription(kind, topic, lambda msg: None,
                                                 QoSProfile(depth=1000), raw=True)
            for topic, kind in topics}

    def last(self, topic: str):
        from rclpy.serialization import deserialize_message
        return deserialize_message(self._last[topic], self.kinds[topic])

    def _take(self) -> None:
        from flapper_ros.nodes.rclpy_internals import take_raw
        for topic, subscription in self._subscriptions.items():
            taken = take_raw(subscription, self.kinds[topic], 10_000)
            if taken:
                self.counts[topic] += len(taken)
                self.arrivals[topic].extend(1e-9 * info['received_timestamp']
                                            for _, info in taken)
                self._last[topic] = taken[-1][0]

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            time.sleep(0.002)
            self._take()

    def wait_for_all(self, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while not all(self.counts.values()):
            if time.monotonic() > end:
                raise SystemExit(f'no messages on some topic: {self.counts}')
            time.sleep(0.01)
            self._take()

    def close(self) -> None:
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


def core_rate(seconds: float, medium: str, count: int = 0) -> tuple[float, float]:
    """
    Return steps per wall second and per CPU second of the core's stepper alone.

    ``Stepper.step(1 ms)`` one at a time, or with ``count``, ``Stepper.advance(1 ms,
    count)`` (the sim's call: as many steps as to its next message).
    """
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Stepper
    stepper = Stepper(FlapperConfig(medium=medium))
    stepper.advance(0.001, 2)  # its kernel loads
    start, cpu, steps = time.perf_counter(), time.process_time(), 0
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            if count:
                steps += stepper.advance(0.001, count)
            else:
                stepper.step(0.001)
                steps += 1
    return steps / (time.perf_counter() - start), steps / (time.process_time() - cpu)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measuring window [s]')
    parser.add_argument('--repeat', type=int, default=1, help='runs of the whole set')
    parser.add_argument('--cases', default='1,2,3,4,5,6,7',
                        help='the numbered cases to run, e.g. 2,3,4 (3 before 4: its ratio)')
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
    """Measure the chosen cases once, printing as they go."""
    from rosgraph_msgs.msg import Clock
    cases = set(args.cases.split(','))
    base_rate = base_cpu = None
    if '1' in cases:
        rates, cpu, _ = measure(context, [sys.executable, '-c', BASELINE], [joint],
                                args.seconds, env)
        base_rate, base_cpu = rates['/joint_states'], cpu
        print(f'1. bare rclpy 1 kHz timer: {base_rate:7.1f} Hz  {base_cpu:.3f} core; '
              f'{measure.gaps[joint[0]]}')
        rates, cpu, _ = measure(context, [sys.executable, '-c', BASELINE, 'events'], [joint],
                                args.seconds, env)
        print(f'1b. the same, EventsExecutor: {rates[joint[0]]:7.1f} Hz  {cpu:.3f} core; '
              f'{measure.gaps[joint[0]]}')
        rates, cpu, _ = measure(context, [sys.executable, '-c', BASELINE, 'thread'], [joint],
                                args.seconds, env)
        print(f'1c. the same, a thread sleeping to each due instant: {rates[joint[0]]:7.1f} '
              f'Hz  {cpu:.3f} core; {measure.gaps[joint[0]]}')

    if '2' in cases:
        rates, cpu, _ = measure(
            context, [sim, '--ros-args', '-p', 'publish_rate:=1000.0', '-p',
                      'time_step:=0.001'], [joint, thrust], args.seconds, env)
        against = (f', {rates[joint[0]] / base_rate:.2f}x baseline' if base_rate else '')
        print(f'2. sim at 1 kHz, real time: joint_states {rates[joint[0]]:7.1f} Hz '
              f'({rates[joint[0]] / 1000:.1%} of 1 kHz{against}), thrust '
              f'{rates[thrust[0]]:7.1f} Hz ({rates[thrust[0]] / 1000:.1%}); {cpu:.3f} core'
              + (f' ({cpu / base_cpu:.2f}x baseline)' if base_cpu else ''))
        print(f'   joint_states {measure.gaps[joint[0]]}; thrust {measure.gaps[thrust[0]]} '
              '(goal, issue 15: p99 <= 2 ms, <= 0.3 core)')

    clock = ('/clock', Clock)

    def sim_time(meter):
        # The newest joint_states' stamp: on the 10 ms grid, so the messages published in
        # the window are exactly its simulated span over 10 ms (/clock, which a reader is
        # there for too, goes out once per batch unpaced).
        stamp = meter.last('/joint_states').header.stamp
        return stamp.sec + 1e-9 * stamp.nanosec

    media = (('granular', 'flapper.yaml'), ('viscous', 'viscous.yaml'))
    granular_core = granular_calls = None
    for case, (medium, yaml) in enumerate(media):
        if not cases & {str(3 + 2 * case), str(4 + 2 * case), '7' if case == 0 else ''}:
            continue
        steps, steps_per_cpu = core_rate(min(args.seconds, 5.0), medium)
        _, calls_per_cpu = core_rate(min(args.seconds, 5.0), medium, count=10)
        print(f'{3 + 2 * case}. {medium} core alone: {steps:8.0f} steps/s of 1 ms = '
              f'{steps / 1000:.1f}x real time ({steps_per_cpu:.0f} steps per CPU second); '
              f'in calls of advance(1 ms, 10): {calls_per_cpu:.0f} steps per CPU second')
        if case == 0:
            granular_core, granular_calls = steps_per_cpu, calls_per_cpu
        if str(4 + 2 * case) not in cases:
            continue
        rates, cpu, rtf = measure(
            context, [sim, '--ros-args', '--params-file', str(CONFIG / yaml),
                      '-p', 'real_time_factor:=0.0'],
            [joint, thrust, clock], args.seconds, env, stamp_of=sim_time)
        expected = 100 * rtf
        # Per CPU second too, so that other load on the machine cancels out of the ratio.
        rate = rtf * 1000 / cpu
        print(f'{4 + 2 * case}. {medium} sim, real_time_factor 0, 1 ms step, 100 Hz: '
              f'{rtf:.1f}x real time on {cpu:.3f} core = {rate:.0f} steps per CPU second '
              f'({rate / steps_per_cpu:.0%} of the core alone, '
              f'{rate / calls_per_cpu:.0%} of its advance calls alone); '
              f'received joint_states {rates[joint[0]] / expected:.1%}, thrust '
              f'{rates[thrust[0]] / expected:.1%} of those published')
    if '7' not in cases:
        return
    for mode, label in (('objects', 'message objects'), ('bytes', 'serialised (CdrLayout)'),
                        ('batch', 'serialised, published 100 at a time (the outbox)'),
                        ('batch-clock', 'the same, /clock once per batch (the sim)')):
        rates, cpu, rtf = measure(context, [sys.executable, '-c', BARE_UNPACED, mode],
                                  [joint, thrust, clock], args.seconds, env, stamp_of=sim_time)
        rate = rtf * 1000 / cpu
        print(f'7. bare rclpy loop, granular, publishing every 10 steps, {label}: '
              f'{rtf:.1f}x real time on {cpu:.3f} core = {rate:.0f} steps per CPU second '
              f'({rate / granular_core:.0%} of the core alone, '
              f'{rate / granular_calls:.0%} of its advance calls)', flush=True)


if __name__ == '__main__':
    sys.exit(main())
