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
The commanded drive's cost per step against the waveform stepper's, in the same run.

Run ``.venv/bin/python bench/bench_commanded.py [--steps 20000]``.  Each medium at the
defaults, 1 ms steps: the waveform :class:`Stepper` (compiled runs of plain steps), and the
:class:`CommandedStepper` fed a sine as ``drive_sine`` sends it (200 samples a second with
velocities, Hermite) and as bare positions at 1 kHz (lines).  Printed: CPU microseconds per
step, the ratio to the waveform's, the share of a core that a sim at ``real_time_factor`` 1
spends stepping, and the relative difference of the last period means (the accuracy bought).
"""

from __future__ import annotations

import argparse
import math
import time

from flapper_ros.core.commanded import CommandedStepper
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper

DT = 1e-3


def waveform(config: FlapperConfig, steps: int) -> tuple[float, float]:
    stepper = Stepper(config)
    stepper.advance(DT, 10)  # compiled kernels loaded
    start, done = time.process_time(), 0
    while done < steps:
        done += stepper.advance(DT, steps - done)
    return (time.process_time() - start) / steps, stepper.period_mean.force_x


def commanded(config: FlapperConfig, steps: int, rate: float, velocities: bool
              ) -> tuple[float, float]:
    stepper = CommandedStepper(config)
    a, omega, k = config.amplitude, config.omega, 1

    def feed() -> None:
        nonlocal k
        while k / rate <= stepper.time + 0.05:
            t = k / rate
            phase = omega * (t - 1.0 / rate)
            stepper.offer(t, a * math.sin(phase),
                          a * omega * math.cos(phase) if velocities else None)
            k += 1
    feed()
    stepper.step(DT)
    start = time.process_time()
    for _ in range(steps):
        feed()
        stepper.step(DT)
    return (time.process_time() - start) / steps, stepper.period_mean.force_x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=20000)
    args = parser.parse_args()
    for medium in ('granular', 'viscous'):
        config = FlapperConfig(medium=medium)
        base, reference = waveform(config, args.steps)
        print(f'{medium}: waveform {base * 1e6:.1f} us/step')
        for label, rate, velocities in (('hermite 200 Hz', 200.0, True),
                                        ('linear 1 kHz', 1000.0, False)):
            cost, mean = commanded(config, args.steps, rate, velocities)
            print(f'  commanded, {label}: {cost * 1e6:.1f} us/step, {cost / base:.1f}x the '
                  f'waveform, {cost / DT:.1%} of a core at real_time_factor 1; period mean '
                  f'{mean / reference - 1:+.1e} from the waveform')


if __name__ == '__main__':
    main()
