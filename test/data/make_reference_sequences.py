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
Write the published sequences of the steppers, the reference test_reference_sequences holds.

Run ``.venv/bin/python test/data/make_reference_sequences.py [--commit REV] [--out F]``.
With ``--commit`` the package is taken from that commit (``git archive`` into a temporary
directory, run there); without it, the one installed.  Every case steps a stepper as a node
does (``advance`` in calls of a few steps, ``sample`` after each; a chain ``step``) and
records what the node publishes, after every tenth call: time, angles, rates, the hinge's
position and velocity, the wrench; at the end the last period's mean wrench and the
counters.  Floats are written with ``repr``, so they read back to the bit.

test_reference_sequences imports :data:`CASES` and :func:`run_case` from here, so the test
and this script step the same runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile
from typing import Any

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / 'reference_sequences.json'

# Rows kept: one call in this many (the state runs on through the others), for a small file.
RECORD_EVERY = 10
# name: (stepper kind, FlapperConfig fields, links, dt [s], calls, steps per call)
CASES: dict[str, tuple[str, dict[str, Any], int, float, int, int]] = {
    'granular-sine': ('waveform', {}, 1, 1e-3, 300, 7),
    'viscous-sine': ('waveform', {'medium': 'viscous'}, 1, 1e-3, 300, 7),
    'granular-tanh': ('waveform', {'waveform': 'tanh', 'waveform_shape': 3.0,
                                   'initial_angle': 0.4}, 1, 7e-4, 300, 5),
    'viscous-triangle': ('waveform', {'medium': 'viscous', 'waveform': 'triangle'}, 1,
                         1e-3, 300, 7),
    'granular-commanded': ('commanded', {}, 1, 1e-3, 600, 3),
    'viscous-commanded': ('commanded', {'medium': 'viscous'}, 1, 1e-3, 600, 3),
    'viscous-chain': ('chain', {'medium': 'viscous'}, 3, 1e-3, 200, 7),
    'granular-chain': ('chain', {}, 2, 1e-3, 200, 7),
}


def run_case(kind: str, fields: dict[str, Any], links: int, dt: float, calls: int,
             per_call: int) -> dict[str, Any]:
    """Step one case and return what it published (see the module docstring)."""
    from flapper_ros.core.parameters import FlapperConfig
    config = FlapperConfig(**fields, links=links)
    stepper: Any
    if kind == 'waveform':
        from flapper_ros.core.stepper import Stepper
        stepper = Stepper(config)
    elif kind == 'commanded':
        from flapper_ros.core.commanded import CommandedStepper
        stepper = CommandedStepper(config)
    else:
        from flapper_ros.core.chain import ChainStepper
        stepper = ChainStepper(config)
    rate, k = 200.0, 1  # a commanded sine as drive_sine sends it: 200 Hz, with velocities
    a, omega = config.amplitude, config.omega
    rows = []
    for call in range(calls):
        if kind == 'commanded':
            while k / rate <= stepper.time + 0.05:
                t = k / rate
                phase = omega * (t - 1.0 / rate)
                stepper.offer(t, a * math.sin(phase), a * omega * math.cos(phase))
                k += 1
        if kind == 'chain':
            for _ in range(per_call):
                stepper.step(dt)
            row = [stepper.time, *stepper.link_angles.tolist(), *stepper.link_rates.tolist(),
                   stepper.hinge_position, stepper.hinge_velocity, *stepper.wrench()]
        else:
            stepper.advance(dt, per_call)
            theta, theta_dot, position, velocity, torque, wrench = stepper.sample()
            row = [stepper.time, theta, theta_dot, position, velocity, torque, *wrench]
        if call % RECORD_EVERY == RECORD_EVERY - 1:
            rows.append([float(v) for v in row])
    mean = stepper.period_mean
    return {'rows': rows, 'period_mean': None if mean is None else [float(v) for v in mean],
            'periods': stepper.periods, 'steps': stepper.steps,
            'solver_iterations': stepper.solver_iterations}


def thrusts() -> dict[str, list[float]]:
    """Return the one-link orbit's ``(F, theta amplitude, error)`` at b = 2, K = 1."""
    from flapper_ros.core.thrust import mean_thrust
    found = {}
    for medium in ('granular', 'viscous'):
        state = mean_thrust(medium, 2.0, 1.0)
        found[medium] = [state.mean_thrust, state.theta_amplitude, state.error]
    return found


def generate() -> dict[str, Any]:
    """Return every case's sequence and the thrusts, from the package importable now."""
    return {'cases': {name: run_case(*case) for name, case in CASES.items()},
            'thrust': thrusts()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--commit', help='take the package from this commit')
    parser.add_argument('--out', type=Path, default=REFERENCE)
    args = parser.parse_args()
    if args.commit:
        root = subprocess.run(['git', 'rev-parse', '--show-toplevel'], cwd=HERE, check=True,
                              capture_output=True, text=True).stdout.strip()
        commit = subprocess.run(['git', 'rev-parse', args.commit], cwd=root, check=True,
                                capture_output=True, text=True).stdout.strip()
        with tempfile.TemporaryDirectory() as tmp:
            archive = subprocess.run(['git', 'archive', commit, 'flapper_ros'], cwd=root,
                                     check=True, capture_output=True).stdout
            subprocess.run(['tar', '-x', '-C', tmp], input=archive, check=True)
            env = dict(os.environ, PYTHONPATH=tmp, FLAPPER_REFERENCE_COMMIT=commit)
            return subprocess.run([sys.executable, __file__, '--out', str(args.out)],
                                  cwd=tmp, env=env).returncode
    data = generate()
    data['commit'] = os.environ.get('FLAPPER_REFERENCE_COMMIT', 'installed package')
    args.out.write_text(json.dumps(data, indent=None, separators=(',', ':')) + '\n')
    print(f'wrote {args.out} ({args.out.stat().st_size} bytes) from {data["commit"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
