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
The first message of a fresh ``flapper sim``, cold and warm numba cache, against a baseline.

Run ``.venv/bin/python bench/bench_sim_start.py [--repeat 3] [--baseline COMMIT]`` (issue
23: the first message within 5 s on a cold cache, idle machine).  The baseline commit's
package is extracted by ``git archive`` and run from there (``PYTHONPATH`` and the working
directory, which ``python -c`` puts first on its path), beside this
tree's, in the same run, alternately.  Each start: a subscriber to ``/joint_states``
(reliable) is made first, then ``flapper sim`` with the defaults is spawned; the time to the
first message is taken, with the CPU time the sim process had used by then (``/proc``; a
child compiling in the background is not in it).  Cold: ``NUMBA_CACHE_DIR`` an empty
directory; warm: one per tree, filled once before the timed runs by stepping the one-link
stepper in a process of its own.  Then one ``flapper thrust -b 1 -K 1.3 --rtol 1e-4`` point
of each (issue 23: <= 0.6 s).  Prints every run, the medians and their ratios, and the load.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import uuid

from flapper_ros.nodes.domains import claim_domain
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

ROOT = Path(__file__).resolve().parents[1]
BASELINE = '7756239'  # main before the sim started on interpreted kernels
SIM = 'import sys; from flapper_ros.cli.main import main; sys.exit(main(sys.argv[1:]))'
WARM = ('from flapper_ros.core.commanded import CommandedStepper\n'
        'from flapper_ros.core.parameters import FlapperConfig\n'
        'from flapper_ros.core.stepper import Stepper\n'
        'for kind in (Stepper, CommandedStepper):\n'
        '    s = kind(FlapperConfig())\n'
        '    s.warm_up(1e-3)\n'
        '    s.advance(1e-3, 200)\n'
        '    s.step(1e-3)\n'
        '    s.sample()\n'
        '    s.wrench()\n')
TICKS = os.sysconf('SC_CLK_TCK')


def cpu_of(pid: int) -> float:
    """Return the user + system CPU seconds process ``pid`` has used."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def first_message(node, got: dict, tree: str, cache: str, env: dict) -> tuple[float, float]:
    """Spawn ``flapper sim`` of ``tree`` on ``cache``; return (wall, CPU) to its first message."""
    # Its own frame: a message of an earlier run, or of another sim in this domain, is not it.
    frame = f'bench_{uuid.uuid4().hex[:12]}'
    got.clear()
    env = dict(env, PYTHONPATH=tree, NUMBA_CACHE_DIR=cache)
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, '-c', SIM, 'sim', '--ros-args', '-p',
                             f'frame_id:={frame}'], env=env, cwd=tree,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while frame not in got and time.monotonic() - start < 300.0:
            rclpy.spin_once(node, timeout_sec=0.01)
        cpu = cpu_of(proc.pid)
    finally:
        proc.terminate()
        proc.wait()
    if frame not in got:
        raise RuntimeError(f'no message from the sim of {tree} in 300 s')
    return got[frame] - start, cpu


def thrust_point(tree: str, cache: str) -> tuple[float, float]:
    """Return (wall, CPU) of one ``flapper thrust`` point of ``tree``."""
    env = dict(os.environ, PYTHONPATH=tree, NUMBA_CACHE_DIR=cache)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, '-c', SIM, 'thrust', '-b', '1', '-K', '1.3', '--rtol',
                    '1e-4'], env=env, cwd=tree, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def extract(commit: str, folder: Path) -> str:
    """Extract ``commit``'s package into ``folder``; return it."""
    archive = subprocess.run(['git', '-C', str(ROOT), 'archive', commit, 'flapper_ros'],
                             check=True, capture_output=True).stdout
    folder.mkdir(parents=True)
    subprocess.run(['tar', '-x', '-C', str(folder)], input=archive, check=True)
    return str(folder)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3, help='runs of each case (default 3)')
    parser.add_argument('--baseline', default=BASELINE, help=f'commit (default {BASELINE})')
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix='bench_sim_start_'))
    trees = {'baseline': extract(args.baseline, work / 'baseline'), 'this tree': str(ROOT)}
    domain, lock = claim_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    warm = {}
    for name, tree in trees.items():
        warm[name] = str(work / f'warm-{len(warm)}')
        subprocess.run([sys.executable, '-c', WARM], check=True, cwd=tree,
                       env=dict(os.environ, PYTHONPATH=tree, NUMBA_CACHE_DIR=warm[name]))
    rclpy.init()
    node = rclpy.create_node('bench_sim_start')
    got: dict[str, float] = {}  # frame_id -> when its first message came

    def take(message: JointState) -> None:
        got.setdefault(message.header.frame_id, time.monotonic())
    node.create_subscription(JointState, '/joint_states', take,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    print(f'load before: {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f} '
          f'{os.getloadavg()[2]:.1f} (1, 5, 15 min)')
    runs: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for r in range(args.repeat):
        for case in ('cold', 'warm'):
            for name, tree in trees.items():
                cache = tempfile.mkdtemp(dir=work) if case == 'cold' else warm[name]
                wall, cpu = first_message(node, got, tree, cache, env)
                runs.setdefault((case, name), []).append((wall, cpu))
                print(f'  run {r + 1} {case} {name:<9}: first message after {wall:5.2f} s '
                      f'wall, sim process {cpu:5.2f} s CPU  (load {os.getloadavg()[0]:.1f})',
                      flush=True)
        for name, tree in trees.items():
            wall, cpu = thrust_point(tree, warm[name])
            runs.setdefault(('thrust', name), []).append((wall, cpu))
            print(f'  run {r + 1} thrust 1 point {name:<9}: {wall:5.2f} s wall, {cpu:5.2f} s '
                  'CPU', flush=True)
    node.destroy_node()
    rclpy.shutdown()
    lock.close()
    shutil.rmtree(work, ignore_errors=True)
    print(f'load after: {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f} '
          f'{os.getloadavg()[2]:.1f}')
    print(f'medians of {args.repeat} (baseline {args.baseline}):')
    for case in ('cold', 'warm', 'thrust'):
        medians = {name: (statistics.median(w for w, _ in runs[(case, name)]),
                          statistics.median(c for _, c in runs[(case, name)]))
                   for name in trees}
        (bw, bc), (tw, tc) = medians['baseline'], medians['this tree']
        what = 'flapper thrust, one point' if case == 'thrust' else f'first message, {case}'
        print(f'  {what:<26} baseline {bw:5.2f} s wall {bc:5.2f} s CPU | this tree {tw:5.2f} s '
              f'wall {tc:5.2f} s CPU | ratio {bw / tw:4.1f}x wall, {bc / max(tc, 1e-3):4.1f}x CPU')
    return 0


if __name__ == '__main__':
    sys.exit(main())
