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
The ``sim`` node with N links (issue 14), against its one-link run measured in the same run.

Run ``.venv/bin/python bench/bench_sim_chain.py [--seconds 8] [--links 1 5 20]``.  For each
medium and N:

1. the core alone: one 1 ms step of the stepper the node runs (``Stepper`` for N = 1,
   ``ChainStepper`` beyond) [us of CPU per step], and its ratio to N = 1;
2. ``sim`` as a process at 1 ms steps publishing at 1 kHz of simulated time, in real time
   (``real_time_factor`` 1) and as fast as it goes (0): the real-time factor it achieves, from
   its own ``/diagnostics`` (``real-time factor achieved``, the last window), and the
   simulated time it gave up (``slipped``).

The machine may be shared: each figure is for this run only; compare the ratios.

``--soft SECONDS`` instead (issue 23): the soft granular chain, ``links 10``, ``K_g 0.1``, at
``real_time_factor`` 1 and 100 Hz, for ``SECONDS`` of wall time, once on today's path
(``FLAPPER_CHAIN_BASELINE=1``: every snap worked out in the tick that meets it) and once with
the snaps worked out ahead; ``--busy N`` runs N busy processes beside it.  Per run: the gaps
between the ``/joint_states`` messages as received (the largest, the 99th percentile, and
how many exceed 50 ms), the simulated time the sim gave up (``slipped``) and its pacing
thread's longest tick in CPU time, from its own ``/diagnostics``; then each as a ratio of the
new path to today's.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import subprocess
import sys
import time

from flapper_ros.core.chain import ChainStepper
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import SolverError, Stepper
from flapper_ros.nodes.domains import claim_domain

BIN = Path(sys.executable).parent
VISCOUS = Path(__file__).resolve().parents[1] / 'config' / 'viscous.yaml'


def step_cost(medium: str, links: int, seconds: float) -> float:
    """Return the CPU time of one 1 ms step [us], stepping for about ``seconds``."""
    config = FlapperConfig(medium=medium, stiffness=0.26 if medium == 'granular' else 4.19e-3,
                           links=links)
    stepper = Stepper(config) if links == 1 else ChainStepper(config)
    stepper.step(1e-3)
    start, steps = time.process_time(), 0
    while time.process_time() - start < seconds:
        for _ in range(100):
            stepper.step(1e-3)
        steps += 100
    return (time.process_time() - start) / steps * 1e6


def node_rtf(context, medium: str, links: int, rtf: float, seconds: float, env) -> str:
    """Run ``sim`` for ``seconds``; return its achieved real-time factor and slip."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    args = [str(BIN / 'sim'), '--ros-args', '-p', f'links:={links}', '-p',
            f'real_time_factor:={rtf}', '-p', 'publish_rate:=1000.0']
    if medium == 'viscous':
        args[2:2] = ['--params-file', str(VISCOUS)]
    node = rclpy.create_node('bench_chain', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    found: list[dict[str, str]] = []

    def keep(msg) -> None:
        for status in msg.status:
            if status.name == 'flapper_sim: simulation':
                found.append({kv.key: kv.value for kv in status.values})
    node.create_subscription(DiagnosticArray, '/diagnostics', keep, 10)
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        while not [v for v in found if float(v['steps']) > 0] and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        start = len(found)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        window = found[start:] or found[-1:]
        if not window:
            return 'no diagnostics'
        achieved = sorted(float(v['real-time factor achieved']) for v in window)
        return (f'rtf {achieved[len(achieved) // 2]:7.3f} (median of {len(window)} s), '
                f'slipped {float(window[-1]["slipped [s]"]):.3g} s')
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        executor.shutdown()
        node.destroy_node()


def soft_run(context, seconds: float, env, baseline: bool) -> dict[str, float]:
    """Run the soft chain for ``seconds`` of wall time; return its gaps, slip and ticks."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    soft = FlapperConfig().with_dimensionless(1.0, 0.1).stiffness
    args = [str(BIN / 'sim'), '--orbit-time-limit', '600', '--ros-args', '-p', 'links:=10',
            '-p', f'stiffness:={soft}', '-p', 'real_time_factor:=1.0',
            '-p', 'publish_rate:=100.0']
    if baseline:
        env = dict(env, FLAPPER_CHAIN_BASELINE='1')
    node = rclpy.create_node('bench_soft_chain', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    found: list[dict[str, str]] = []
    arrivals: list[float] = []

    def keep(msg) -> None:
        for status in msg.status:
            if status.name == 'flapper_sim: simulation':
                found.append({kv.key: kv.value for kv in status.values})

    def arrived(msg) -> None:
        if len(msg.name) == 11:
            arrivals.append(time.monotonic())
    node.create_subscription(DiagnosticArray, '/diagnostics', keep, 10)
    node.create_subscription(JointState, '/joint_states', arrived, 100)
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 600.0
        while len(arrivals) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        first = len(arrivals)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        gaps = sorted(b - a for a, b in zip(arrivals[first:], arrivals[first + 1:]))
        last = found[-1] if found else {}
        return {
            'messages': float(len(gaps) + 1),
            'largest gap [ms]': 1e3 * gaps[-1] if gaps else math.nan,
            'p99 gap [ms]': 1e3 * gaps[int(0.99 * (len(gaps) - 1))] if gaps else math.nan,
            'gaps > 50 ms': float(sum(g > 0.05 for g in gaps)),
            'slipped [s]': float(last.get('slipped [s]', math.nan)),
            'longest tick CPU [ms]': float(last.get('longest tick CPU [ms]', math.nan)),
        }
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        executor.shutdown()
        node.destroy_node()


def soft(context, seconds: float, env, busy: int, only_new: bool = False) -> None:
    """Print the soft chain's runs, today's path and the new one, and their ratios."""
    hogs = [subprocess.Popen([sys.executable, '-c', 'while 1: pass']) for _ in range(busy)]
    try:
        print(f'soft chain, links 10, K_g 0.1, rtf 1, 100 Hz, {seconds:g} s each, '
              f'{busy} busy processes beside it', flush=True)
        runs = {}
        paths = (('snaps ahead', False),) if only_new else (
            ("today's path", True), ('snaps ahead', False))
        for name, baseline in paths:
            runs[name] = soft_run(context, seconds, env, baseline)
            print(f'  {name:13} ' + ', '.join(f'{k} {v:.4g}' for k, v in runs[name].items()),
                  flush=True)
        if only_new:
            return
        old, new = runs["today's path"], runs['snaps ahead']
        print('  ratio new / today: ' + ', '.join(
            f'{k} {new[k] / old[k]:.3g}' if old[k] else f'{k} {new[k]:.3g} / 0'
            for k in old if k != 'messages'), flush=True)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=8.0, help='measuring window [s]')
    parser.add_argument('--links', type=int, nargs='+', default=[1, 5, 20])
    parser.add_argument('--soft', type=float, metavar='SECONDS',
                        help="the soft chain at rtf 1 for SECONDS a run, against today's path")
    parser.add_argument('--busy', type=int, default=0, help='busy processes beside --soft')
    parser.add_argument('--only-new', action='store_true',
                        help="--soft without today's path beside it (the issue's 10-minute run)")
    args = parser.parse_args()
    import rclpy
    from rclpy.context import Context

    domain, lock = claim_domain()
    with lock:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        if args.soft is not None:
            try:
                soft(context, args.soft, env, args.busy, args.only_new)
            finally:
                rclpy.try_shutdown(context=context)
            return 0
        try:
            for medium in ('viscous', 'granular'):
                base = math.nan
                for links in args.links:
                    try:
                        cost = step_cost(medium, links, min(2.0, args.seconds))
                    except SolverError as err:
                        print(f'{medium:8} N = {links:2}: the core fails: {err}')
                        continue
                    if links == 1:
                        base = cost
                    print(f'{medium:8} N = {links:2}: core {cost:8.1f} us/step '
                          f'({cost / base:5.2f} x N = 1)', flush=True)
                    for rtf in (1.0, 0.0):
                        result = node_rtf(context, medium, links, rtf, args.seconds, env)
                        print(f'{"":8}         sim at 1 kHz, real_time_factor {rtf:g}: {result}',
                              flush=True)
        finally:
            rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
