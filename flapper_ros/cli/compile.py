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
``flapper compile``: compile the numerical kernels into numba's cache now, once.

numba compiles each kernel the first time it runs and caches the machine code on disk
(``__pycache__`` beside each module, or ``NUMBA_CACHE_DIR``), so the first ``flapper sim``
after an install spends seconds compiling before it publishes, and so does the first sweep.
Run this once after installing (``pip install -e .`` or ``colcon build``; neither runs a
step after the install for a pure Python package) and every later start finds the cache
warm: it runs a short workload through every path that compiles (the stepper in both media
and with each waveform, the steady-state solvers, the stroke method, the chain's stepper and
solver), the same calls that would otherwise compile on first use.

``--sim`` compiles only what a one-link sim steps with (the stepper in both media, plain
and commanded): what a ``flapper sim`` that finds numba's cache cold runs in a child
process of its own, while it steps on the interpreted kernels
(:mod:`flapper_ros.nodes.sim_kernels`).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from typing import Any, Callable

from flapper_ros.cli.exits import run_command, SUCCESS

PROG = 'flapper compile'


def _stepper(medium: str, wave: str, commanded: bool = False) -> None:
    """Step a one-link flapper as the sim does (its warm-up, steps, what it publishes)."""
    from flapper_ros.core.commanded import CommandedStepper
    from flapper_ros.core.parameters import FlapperConfig
    from flapper_ros.core.stepper import Stepper

    config = FlapperConfig(medium=medium, waveform=wave)
    run = CommandedStepper(config) if commanded else Stepper(config)
    run.warm_up(1e-3)
    run.advance(1e-3, 200)
    run.step(1e-3)
    run.sample()
    run.wrench()


def _sim_workload() -> list[tuple[str, Callable[[], Any]]]:
    """Return what a one-link sim compiles: the stepper in both media, plain and commanded."""
    return [(f'stepper {m} sine{" commanded" if c else ""}',
             functools.partial(_stepper, m, 'sine', c))
            for m in ('granular', 'viscous') for c in (False, True)]


def _workload(sim_only: bool = False) -> list[tuple[str, float]]:
    """Run every compiling path once (``sim_only``: the sim's); return names, CPU seconds."""
    from flapper_ros.core import chain
    from flapper_ros.core.stroke import stroke_thrust
    from flapper_ros.core.thrust import mean_thrust

    def chain_run() -> None:
        model = chain.chain_model('granular', 1.0, 1.0, 2)
        chain.chain_mean_thrust(model, rtol=1e-3)

    jobs = _sim_workload()
    if not sim_only:
        jobs += [(f'stepper {m} {w}', functools.partial(_stepper, m, w))
                 for m in ('granular', 'viscous') for w in ('triangle', 'tanh')]
        jobs += [
            ('mean_thrust granular', lambda: mean_thrust('granular', 1.0, 1.3, rtol=1e-4)),
            ('mean_thrust viscous', lambda: mean_thrust('viscous', 1.0, 1.3, rtol=1e-4)),
            ('stroke_thrust', lambda: stroke_thrust(1.3, [0.5, 1.0], rtol=1e-4)),
            ('chain mean_thrust', chain_run)]
    done = []
    for name, job in jobs:
        start = time.process_time()
        job()
        done.append((name, time.process_time() - start))
    return done


def _run(args: argparse.Namespace) -> int:
    from flapper_ros.core import jit

    if not jit.ENABLED:
        print('numba is not installed or FLAPPER_NO_JIT is set: nothing to compile')
        return SUCCESS
    for name, seconds in _workload(args.sim):
        if not args.quiet:
            print(f'{name:<28} {seconds:6.2f} s CPU')
    return SUCCESS


def main(argv: list[str] | None = None) -> int:
    """Run ``flapper compile``; return the exit status."""
    summary = __doc__.strip().splitlines()[0].replace('``', '')  # plain text, no reST
    parser = argparse.ArgumentParser(prog=PROG, description=summary)
    parser.add_argument('-q', '--quiet', action='store_true', help='print nothing')
    parser.add_argument('--sim', action='store_true',
                        help="only what a one-link sim steps with (what the sim's first "
                             'run compiles in the background)')
    args = parser.parse_args(argv)
    return run_command(PROG, lambda: _run(args))


if __name__ == '__main__':
    sys.exit(main())
