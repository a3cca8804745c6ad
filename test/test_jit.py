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

"""The compiled kernels give the pure-Python ones' results, up to rounding."""

import json
import os
from pathlib import Path
import subprocess
import sys

from flapper_ros.core import jit
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper
from flapper_ros.core.thrust import mean_thrust
import pytest

SCRIPT = """
import json
from flapper_ros.core import jit
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.stepper import Stepper
from flapper_ros.core.thrust import mean_thrust
stepper = Stepper(FlapperConfig())
for _ in range(1500):
    stepper.step(1e-3)
print(json.dumps({'jit': jit.ENABLED, 'theta': stepper.theta,
                  'wrench': list(stepper.wrench()),
                  'granular': mean_thrust('granular', 1.0, 1.3, rtol=1e-6).mean_thrust,
                  'viscous': mean_thrust('viscous', 1.0, 0.3, rtol=1e-6).mean_thrust}))
"""


def test_without_numba_the_same_numbers_come_out():
    if not jit.ENABLED:
        pytest.skip('numba is not installed: only the Python kernels exist')
    env = dict(os.environ, FLAPPER_NO_JIT='1')
    result = subprocess.run([sys.executable, '-c', SCRIPT], env=env, capture_output=True,
                            text=True, timeout=300, cwd=Path(__file__).parent)
    assert result.returncode == 0, result.stderr
    python = json.loads(result.stdout)
    assert python['jit'] is False
    stepper = Stepper(FlapperConfig())
    for _ in range(1500):
        stepper.step(1e-3)
    # Different libm roundings, then a few hundred implicit steps: agreement to ~1e-12.
    assert stepper.theta == pytest.approx(python['theta'], rel=1e-10, abs=1e-12)
    assert list(stepper.wrench()) == pytest.approx(python['wrench'], rel=1e-9, abs=1e-12)
    assert mean_thrust('granular', 1.0, 1.3, rtol=1e-6).mean_thrust == pytest.approx(
        python['granular'], rel=1e-9)
    assert mean_thrust('viscous', 1.0, 0.3, rtol=1e-6).mean_thrust == pytest.approx(
        python['viscous'], rel=1e-9)


def test_compiled_says_whether_a_kernel_has_run_here():
    def twice(x: float) -> float:
        return 2.0 * x

    function = jit.kernel(twice)
    # Without numba a kernel is plain Python: always ready.
    assert jit.compiled(function) is not jit.ENABLED
    assert function(1.5) == 3.0
    assert jit.compiled(function)
