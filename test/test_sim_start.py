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
``flapper sim`` on a cold numba cache: it steps interpreted, then on the compiled kernels.

The sim starts on the Python kernels and swaps in the compiled ones once numba has them
(:mod:`flapper_ros.nodes.sim_kernels`); the published stream must not show where.
"""

from __future__ import annotations

import copy
import hashlib
from pathlib import Path
import shutil
import subprocess
import sys

from flapper_ros.cli.compile import _sim_workload
from flapper_ros.core import jit, stepper as stepper_module
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.sim_readings import advance, joint_values, warm_up
from flapper_ros.core.sim_settings import SimSettings
from flapper_ros.core.stepper import Stepper
from flapper_ros.nodes.sim_parameters import PARAMETERS
from probes import diagnostics_values, FAST, log_match, nanoseconds
import pytest

CORE = Path(stepper_module.__file__).resolve().parent


def _numba_subpath(directory: Path) -> str:
    # Where numba puts a module's cache under NUMBA_CACHE_DIR (its _CacheLocator's rule).
    return f'{directory.name}_{hashlib.sha1(str(directory).encode()).hexdigest()}'


def _cache_without_the_stepper(tmp_path: Path) -> Path:
    """Return a NUMBA_CACHE_DIR holding this tree's cache of the core less stepper.py's."""
    for _, job in _sim_workload():
        job()  # compiled here, so the tree's own cache holds them (loaded, if it did)
    source = CORE / '__pycache__'
    if not list(source.glob('stepper._plain_steps-*.nbi')):
        pytest.skip(f'numba does not cache beside the modules here ({source})')
    cache = tmp_path / 'numba'
    target = cache / _numba_subpath(CORE)
    target.mkdir(parents=True)
    for path in source.iterdir():
        if path.suffix in ('.nbi', '.nbc') and not path.name.startswith('stepper.'):
            shutil.copy2(path, target / path.name)
    return cache


def _with_the_chains(cache: Path) -> None:
    """Add this tree's cache of the chain's kernels to ``cache``, compiling them if need be."""
    settings = SimSettings.from_values({**{row.name: row.default for row in PARAMETERS},
                                        'links': 2})
    chain = settings.stepper()  # its orbit: the chain's solver
    try:
        warm_up(copy.deepcopy(chain), settings.time_step)
        for _ in range(200):
            advance(chain, settings.time_step, 1)
            joint_values(chain)
    finally:
        chain.close()
    source = CORE / 'chain' / '__pycache__'
    target = cache / _numba_subpath(CORE / 'chain')
    target.mkdir(parents=True)
    for path in source.iterdir():
        if path.suffix in ('.nbi', '.nbc'):
            shutil.copy2(path, target / path.name)


def _statuses(probe) -> list[tuple[str, str]]:
    """Return the (clock, kernels) of every diagnostics status of the simulation received."""
    found = []
    for array in probe.received['/diagnostics']:
        for status in array.status:
            if status.name == 'flapper_sim: simulation':
                values = {kv.key: kv.value for kv in status.values}
                found.append((values['clock [s]'], values['kernels']))
    return found


@pytest.mark.skipif(not jit.ENABLED, reason='numba not installed or disabled')
def test_a_cold_cache_steps_interpreted_then_compiled_to_the_same_bits(
        spawn, probe, ros_env, tmp_path):
    cache = _cache_without_the_stepper(tmp_path)
    env = dict(ros_env, NUMBA_CACHE_DIR=str(cache))
    proc = spawn('sim', '--ros-args', *FAST, env=env)
    # Importing numba, loading the cache, then the child compiling the stepper's kernels:
    # seconds of CPU time, ten times that in wall time on a loaded machine.
    for line in ('compiling them in a child process',
                 'steps on the compiled kernels from now on'):
        probe.spin_until(lambda: log_match(proc, line) or proc.poll() is not None, line,
                         timeout=600.0)
        assert proc.poll() is None, proc.log_path.read_text()
    after = len(probe.received['/diagnostics'])

    def compiled_for_a_while():
        values = diagnostics_values(probe, after)
        return values['kernels'] == 'compiled' and values
    last = probe.spin_until(compiled_for_a_while)
    swapped = 1e9 * float(last['clock [s]'])
    probe.spin_until(lambda: nanoseconds(probe.received['/joint_states'][-1].header.stamp)
                     > swapped + 5e9)
    # The child compiled into the cache given: the stepper's kernels are there now.
    assert list((cache / _numba_subpath(CORE)).glob('stepper._plain_steps-*.nbi'))

    # Every state received, interpreted and compiled, is the core's at its step, to the bit.
    states = sorted(probe.received['/joint_states'], key=lambda m: nanoseconds(m.header.stamp))
    stamps = [nanoseconds(m.header.stamp) for m in states]
    interpreted = [1e9 * float(clock) for clock, kernels in _statuses(probe)
                   if kernels.startswith('interpreted')]
    assert interpreted and any(0 < s <= max(interpreted) for s in stamps), interpreted
    reference, index = Stepper(FlapperConfig()), 0
    for message, stamp in zip(states, stamps):
        steps = stamp // 1_000_000
        while index < steps:
            index += reference.advance(1e-3, steps - index)
        values = joint_values(reference)
        assert (list(message.position), list(message.velocity), list(message.effort)) == (
            values.positions, values.velocities, values.efforts), stamp


def test_deferred_kernels_are_python_until_installed_then_compiled():
    code = ('from flapper_ros.core import jit\n'
            'assert jit.defer()\n'
            'from flapper_ros.core import granular, rod_kernels\n'
            'import sys\n'
            "assert 'numba' not in sys.modules\n"
            'python = rod_kernels.torque_kernel\n'
            'value = python(0.3, 0.2, 0.5, 1.0, True)\n'
            'assert not jit.compiled(python) and jit.deferred()\n'
            'swap = jit.prepare(load=False)\n'
            'swap.install()\n'
            'assert not jit.deferred()\n'
            'assert rod_kernels.torque_kernel is granular.torque_kernel\n'
            'assert rod_kernels.torque_kernel is not python\n'
            'assert rod_kernels.torque_kernel(0.3, 0.2, 0.5, 1.0, True) == value\n'
            'assert jit.compiled(granular.torque_kernel)\n'
            "print('ok')\n")
    if not jit.ENABLED:
        pytest.skip('numba not installed or disabled')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == 'ok', out.stderr


@pytest.mark.skipif(not jit.ENABLED, reason='numba not installed or disabled')
def test_a_chain_asked_for_while_the_kernels_compile_waits_for_them(
        spawn, probe, ros_env, tmp_path):
    # A links change while the child compiles the stepper's kernels (the cache lacks only
    # those): the chain's search put every kernel's dispatcher in place at once, and the
    # one-link stepper, still running, then compiled its kernels in its ticks, seconds of
    # the pacing thread's CPU (3 to 4 s measured, with the stream stalled).  It waits for
    # the sim's own kernels now, and the chain starts after them.
    cache = _cache_without_the_stepper(tmp_path)
    _with_the_chains(cache)
    env = dict(ros_env, NUMBA_CACHE_DIR=str(cache))
    proc = spawn('sim', '--ros-args', '-p', 'real_time_factor:=1.0', env=env)
    probe.spin_until(lambda: log_match(proc, 'compiling them in a child process')
                     or proc.poll() is not None, timeout=600.0)
    assert proc.poll() is None, proc.log_path.read_text()
    result = probe.set_parameter('links', 2, timeout=600.0)
    assert result.successful, result.reason
    log = proc.log_path.read_text()
    swapped = log.find('steps on the compiled kernels from now on')
    changed = log.find('links 1 -> 2')
    assert 0 <= swapped < changed, log
    after = len(probe.received['/diagnostics'])

    def on_the_chain():
        values = diagnostics_values(probe, after)
        return values['links'] == '2' and values
    values = probe.spin_until(on_the_chain, timeout=600.0)
    # The pacing thread's own CPU time (see test_sim_chain): a tick that compiled the
    # stepper's kernels took 1.3 s of it with two busy processes beside; the longest tick
    # here, interpreted or compiled, one link or two, takes about 5 ms.
    assert float(values['longest tick CPU [ms]']) < 100.0, {
        k: values[k] for k in ('kernels', 'longest tick CPU [ms]', 'steps', 'lag [s]')}
