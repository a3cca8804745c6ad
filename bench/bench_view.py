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
Does ``flapper view`` slow the sim?  The sim's delivered rate and CPU, with and without it.

Run ``.venv/bin/python bench/bench_view.py [--seconds 10] [--rates 100,1000]``.  For each
publishing rate the sim runs in real time (``real_time_factor`` 1) as its own process, twice
in a row on a private ROS domain:

- without the view: the sim alone, this process reading its ``/diagnostics``;
- with it: the same, plus ``flapper view`` and a Foxglove WebSocket client (a process of
  its own over foxglove_client.py of the tests) subscribed to every topic, reading it all.

Over a window of ``--seconds`` wall seconds each case takes the sim's own figures: the rate
it published at [Hz of wall time] and how far its clock advanced per wall second (its
real-time factor as delivered); and the sim's CPU [cores] and per published message and,
with the view, the view's and the client's CPU and what the client got.  On a loaded machine
the view and its client take CPU from the sim as any two more processes would; the CPU per
message says whether the sim's own work grew.  Printed as ratios with/without; the machine
may be shared, so each ratio compares two runs made one after the other.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time

from flapper_ros.nodes.domains import claim_domain

BIN = Path(sys.executable).parent
TICK = os.sysconf('SC_CLK_TCK')
SERVING = re.compile(r'Foxglove WebSocket server on ws://127\.0\.0\.1:(\d+)')
# The Foxglove client, a process of its own as the app would be: subscribes to everything,
# reads all of it, prints what it got when SIGINT ends it.
CLIENT = textwrap.dedent("""
    import signal, sys, time
    sys.path.insert(0, sys.argv[2])
    from foxglove_client import FoxgloveClient
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    client = FoxgloveClient(int(sys.argv[1]))
    client.wait_for(lambda: {'/flapper_sim/markers', '/joint_states', '/flapper_sim/thrust',
                             '/clock'} <= set(client.by_topic), 'the advertise')
    client.subscribe()
    client.wait_for(lambda: client.count('/joint_states'), 'data')
    print('ready', flush=True)
    while not stop:
        time.sleep(0.05)
        print(len(client.received), flush=True)
    client.close()
    """)
TEST_DIR = str(Path(__file__).resolve().parents[1] / 'test')


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


class Counter:
    """
    The sim's own account of its progress: its ``/diagnostics``, taken in a thread.

    Once a wall second the sim reports the rate it achieved [Hz of wall time] and its clock
    [s of simulated time]: what it published, whoever keeps up with reading it.  (A counting
    subscriber in Python measures its own speed as much as the sim's on a loaded machine.)
    """

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from diagnostic_msgs.msg import DiagnosticArray

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('bench_counter', context=self.context)
        self.reports: list[tuple[float, float, float]] = []  # (wall, clock, achieved rate)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._take,
                                      QoSProfile(depth=100))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self._thread.start()

    def _take(self, message) -> None:
        for status in message.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'clock [s]' in values:
                self.reports.append((time.monotonic(), float(values['clock [s]']),
                                     float(values['publish rate achieved [Hz of wall time]'])))

    def _spin(self) -> None:
        while self._running:
            self.executor.spin_once(timeout_sec=0.05)

    def since(self, wall: float) -> list[tuple[float, float, float]]:
        return [r for r in self.reports if r[0] >= wall]

    def close(self) -> None:
        import rclpy
        self._running = False
        self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def received(log: Path) -> int:
    """Return the last count the client printed."""
    counts = [int(line) for line in log.read_text().split() if line.isdigit()]
    return counts[-1] if counts else 0


def wait(condition, what: str, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise SystemExit(f'bench_view: timed out waiting for {what}')
        time.sleep(0.05)


def run(rate: float, seconds: float, with_view: bool, env: dict, domain: int,
        logs: Path) -> dict[str, float]:
    """Measure one case; return its figures."""
    started = []
    log = open(logs / f'sim-{rate:g}-{with_view}.log', 'w')
    sim = subprocess.Popen([str(BIN / 'sim'), '--ros-args', '-p', f'publish_rate:={rate}'],
                           env=env, stdout=log, stderr=subprocess.STDOUT)
    started.append(sim)
    counter = Counter(domain)
    client = view = None
    try:
        wait(lambda: counter.reports, 'the sim')
        if with_view:
            view_log = logs / f'view-{rate:g}.log'
            view = subprocess.Popen([str(BIN / 'view'), '--port', '0'], env=env,
                                    stdout=open(view_log, 'w'), stderr=subprocess.STDOUT)
            started.append(view)
            wait(lambda: SERVING.search(view_log.read_text()), 'the view')
            port = int(SERVING.search(view_log.read_text()).group(1))
            client_log = logs / f'client-{rate:g}.log'
            client = subprocess.Popen([sys.executable, '-c', CLIENT, str(port), TEST_DIR],
                                      stdout=open(client_log, 'w'), stderr=subprocess.STDOUT)
            started.append(client)
            wait(lambda: 'ready' in client_log.read_text(), 'the client to get data')
        time.sleep(1.0)  # past the start
        cpu0 = cpu_seconds(sim.pid)
        view0 = cpu_seconds(view.pid) if view else 0.0
        client0 = cpu_seconds(client.pid) if client else 0.0
        got0 = received(client_log) if client else 0
        wall0 = time.monotonic()
        time.sleep(seconds)
        wall = time.monotonic() - wall0
        sim_cpu = (cpu_seconds(sim.pid) - cpu0) / wall
        wait(lambda: len(counter.since(wall0)) >= 3, 'the diagnostics of the window')
        reports = counter.since(wall0)
        figures = {
            'rate': sum(r[2] for r in reports) / len(reports),
            'rtf': (reports[-1][1] - reports[0][1]) / (reports[-1][0] - reports[0][0]),
            'sim_cpu': sim_cpu,
        }
        if view:
            figures['view_cpu'] = (cpu_seconds(view.pid) - view0) / wall
            figures['client_cpu'] = (cpu_seconds(client.pid) - client0) / wall
            figures['client_rate'] = (received(client_log) - got0) / wall
        return figures
    finally:
        counter.close()
        for proc in reversed(started):
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--rates', default='100,1000')
    args = parser.parse_args()
    domain, lock = claim_domain()
    with lock:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        logs = Path(os.environ.get('TMPDIR', '/tmp'), f'bench_view_{os.getpid()}')
        logs.mkdir(parents=True, exist_ok=True)
        print(f'{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; '
              f'{args.seconds:g} s windows; logs in {logs}')
        for rate in (float(r) for r in args.rates.split(',')):
            without = run(rate, args.seconds, False, env, domain, logs)
            with_view = run(rate, args.seconds, True, env, domain, logs)
            print(f'\npublish_rate {rate:g} Hz (load average {os.getloadavg()[0]:.1f})')
            print(f'  published /joint_states: {without["rate"]:8.1f} /s without the view, '
                  f'{with_view["rate"]:8.1f} /s with it: ratio '
                  f'{with_view["rate"] / without["rate"]:.3f}')
            print(f'  delivered real-time factor: {without["rtf"]:.3f} without, '
                  f'{with_view["rtf"]:.3f} with: ratio {with_view["rtf"] / without["rtf"]:.3f}')
            print(f'  sim CPU: {without["sim_cpu"]:.3f} cores without, '
                  f'{with_view["sim_cpu"]:.3f} with: ratio '
                  f'{with_view["sim_cpu"] / without["sim_cpu"]:.3f}')
            per = [case['sim_cpu'] / case['rate'] * 1e6 for case in (without, with_view)]
            print(f'  sim CPU per published message: {per[0]:.0f} us without, {per[1]:.0f} us '
                  f'with: ratio {per[1] / per[0]:.3f}')
            print(f'  the view: {with_view["view_cpu"]:.3f} cores, its client '
                  f'{with_view["client_cpu"]:.3f} cores and '
                  f'{with_view["client_rate"]:.0f} messages/s (every topic)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
