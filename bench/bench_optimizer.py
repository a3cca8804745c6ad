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
What the ``optimizer`` node reaches, and in how many periods, against the core's optimum.

Run ``.venv/bin/python bench/bench_optimizer.py [--seeds 5]``.  At ``b = 1`` (the defaults of
``config/flapper.yaml``) the optimum ``K_g`` is located by the core (scipy's
``minimize_scalar`` on ``-steady_mean_thrust``).  Then, starting from ``K_g = 0.1`` and from
``K_g = 10``, the optimizer runs with its default parameters and ``--once`` against:

1. the real ``sim`` node at ``real_time_factor`` 0 (goal: within 2 % in <= 80 periods);
2. ``test/noisy_target.py``, the core with 1 % of ``F`` of Gaussian noise per period, for
   ``--seeds`` seeds (goal: within 5 % in <= 80 periods).

Each line gives the value reached as ``K_g``, its error, the periods used and whether it
converged (exit code 0) or spent its budget (1).  Processes run on a private ROS domain.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys

from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.thrust import steady_mean_thrust
from flapper_ros.nodes.domains import claim_domain
from scipy.optimize import minimize_scalar

BIN = Path(sys.executable).parent
NOISY = Path(__file__).resolve().parents[1] / 'test' / 'noisy_target.py'
STARTS = (0.1, 10.0)


def core_optimum(config: FlapperConfig) -> float:
    """Return the K_g of the most thrust at ``config``'s b, located by the core."""
    found = minimize_scalar(
        lambda u: -steady_mean_thrust(config.with_dimensionless(config.b, math.exp(u))),
        bracket=(math.log(0.5), math.log(1.3), math.log(3.0)), tol=1e-8)
    return math.exp(found.x)


def optimize(env: dict[str, str], target: list[str], node: str) -> tuple[dict, int]:
    """Start ``target``, run ``optimizer --once`` on ``node``; return its JSON and exit code."""
    proc = subprocess.Popen(target, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        run = subprocess.run(
            [str(BIN / 'optimizer'), '--once', '--ros-args', '-p', f'target_node:={node}',
             '-p', f'thrust_topic:={node}/mean_thrust'],
            env=env, capture_output=True, text=True, timeout=600)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    return json.loads(run.stdout.strip().splitlines()[-1]), run.returncode


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=5, help='seeds of the noisy cases')
    args = parser.parse_args()
    config = FlapperConfig()
    optimum = core_optimum(config)
    scale = config.torque_scale
    print(f'core optimum at b = {config.b:g}: K_g = {optimum:.6f} '
          f'(stiffness {optimum * scale:.6g} N*m/rad)')
    domain, lock = claim_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    cases = [('sim, rtf 0', [str(BIN / 'sim'), '--ros-args', '-p', 'real_time_factor:=0.0'],
              '/flapper_sim')]
    cases += [(f'noisy 1 %, seed {seed}', [sys.executable, str(NOISY), '--seed', str(seed),
                                           '--ros-args'], '/noisy_target')
              for seed in range(args.seeds)]
    with lock:
        for name, target, node in cases:
            for start in STARTS:
                result, code = optimize(env, [*target, '-p', f'stiffness:={start * scale!r}'],
                                        node)
                k = result['value'] / scale
                print(f'{name:<20} from K_g = {start:<4g}: K_g = {k:.4f}, error '
                      f'{100 * (k / optimum - 1):+.2f} %, {result["periods"]} periods, '
                      f'{"converged" if code == 0 else "budget spent"}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
