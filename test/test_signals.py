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
Long-running commands end cleanly on signals and leave no process behind.

SIGINT (once or twice) and SIGTERM end them with status 128+N and no traceback; SIGKILL of
the command itself leaves none of its children running.

Each command runs in a session of its own, and signals go to its process alone (as ``kill``
sends them), so the command itself has to pass them on.  A test waits for the command to be
at work (its children started, rows or segments under way) before signalling; the deadlines
only bound how long a test waits for what must happen, they time nothing.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Callable

from executables import executable
import pytest

DEADLINE = 120.0  # wall seconds before a wait counts as failed
INTERRUPTS = {
    'SIGINT': (signal.SIGINT,),
    'SIGINT twice': (signal.SIGINT, signal.SIGINT),
    'SIGTERM': (signal.SIGTERM,),
}


def _stat(pid: int) -> tuple[str, int] | None:
    """Return the state and parent pid of a process, or None if it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(')') + 2:].split()  # the name in () may hold spaces
    return fields[0], int(fields[1])


def alive(pid: int) -> bool:
    state = _stat(pid)
    return state is not None and state[0] not in ('Z', 'X')


def descendants(pid: int) -> set[int]:
    """Return the live processes below ``pid``."""
    parents: dict[int, int] = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit() and (state := _stat(int(entry))) is not None:
            parents[int(entry)] = state[1]
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return {p for p in found if alive(p)}


def wait_for(condition: Callable[[], bool], what: str, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + DEADLINE
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f'the command exited ({proc.returncode}) before {what}')
        if time.monotonic() > deadline:
            pytest.fail(f'timed out waiting for {what}')
        time.sleep(0.05)


def wait_gone(pids: set[int]) -> set[int]:
    """Wait until none of ``pids`` runs; return those still running at the deadline."""
    deadline = time.monotonic() + DEADLINE
    while (left := {p for p in pids if alive(p)}) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def start(tmp_path: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    log = open(tmp_path / 'stderr.log', 'w')
    proc = subprocess.Popen([executable('flapper'), *args], stdout=subprocess.DEVNULL,
                            stderr=log, stdin=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    proc.log_path = tmp_path / 'stderr.log'
    return proc


def stderr_of(proc: subprocess.Popen) -> str:
    return proc.log_path.read_text()


def interrupt(proc: subprocess.Popen, signals: tuple[int, ...]) -> int:
    assert proc.poll() is None, f'the command ended ({proc.returncode}) before the signal'
    for signum in signals:
        proc.send_signal(signum)
    try:
        return proc.wait(timeout=DEADLINE)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# --- flapper sweep and flapper figures: a process pool --------------------------------------

def start_sweep(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    # Far more work than a test waits for: 400 single points at a tight rtol, on 2 workers.
    out = tmp_path / 'grid.csv'
    proc = start(tmp_path, 'sweep', '-b', '0.5', '-K', '0.05:20:400:log', '--method', 'core',
                 '--rtol', '1e-9', '--workers', '2', '--no-progress', '--out', str(out))
    wait_for(lambda: len(descendants(proc.pid)) >= 2, 'the pool workers', proc)
    wait_for(lambda: out.exists() and len(out.read_text().splitlines()) >= 2,
             'the first row', proc)
    return proc, out


@pytest.mark.parametrize('name', INTERRUPTS)
def test_sweep_stops_its_workers_on_a_signal(tmp_path, name):
    proc, out = start_sweep(tmp_path)
    workers = descendants(proc.pid)
    signals = INTERRUPTS[name]
    assert interrupt(proc, signals) == 128 + signals[0], stderr_of(proc)
    err = stderr_of(proc)
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert f'flapper sweep: interrupted by {signal.Signals(signals[0]).name}' in err
    assert not {p for p in workers if alive(p)}, 'pool workers left running'
    # What was computed stays, in whole rows, for a later run to resume from.
    lines = out.read_text().splitlines()
    assert len(lines) >= 2 and all(line.count(',') == lines[0].count(',') for line in lines)


def test_sweep_killed_leaves_no_worker(tmp_path):
    proc, _ = start_sweep(tmp_path)
    workers = descendants(proc.pid)
    proc.kill()
    proc.wait()
    assert not wait_gone(workers), 'pool workers outlived their killed parent'


@pytest.mark.parametrize('name', INTERRUPTS)
def test_figures_stops_its_workers_on_a_signal(tmp_path, name):
    # The full figures, not --quick: minutes of work, which a signal must cut short.
    proc = start(tmp_path, 'figures', '--out', str(tmp_path / 'figures'), '--workers', '2',
                 '--no-progress')
    wait_for(lambda: len(descendants(proc.pid)) >= 2, 'the pool workers', proc)
    workers = descendants(proc.pid)
    signals = INTERRUPTS[name]
    assert interrupt(proc, signals) == 128 + signals[0], stderr_of(proc)
    err = stderr_of(proc)
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert not {p for p in workers if alive(p)}, 'pool workers left running'


def test_figures_killed_leaves_no_worker(tmp_path):
    # The full figures, not --quick: minutes of work, which a signal must cut short.
    proc = start(tmp_path, 'figures', '--out', str(tmp_path / 'figures'), '--workers', '2',
                 '--no-progress')
    wait_for(lambda: len(descendants(proc.pid)) >= 2, 'the pool workers', proc)
    workers = descendants(proc.pid)
    proc.kill()
    proc.wait()
    assert not wait_gone(workers), 'pool workers outlived their killed parent'


# --- flapper demo and flapper analyze --live: node processes --------------------------------

def start_demo(tmp_path: Path, ros_env: dict[str, str], domain: int,
               *extra: str) -> tuple[subprocess.Popen, Path]:
    # Periods enough to outlast any test: the run is stopped long before its end.
    proc = start(tmp_path, 'demo', '--periods', '1000000', '--domain-id', str(domain), *extra,
                 env=ros_env)
    wait_for(lambda: 'segment 0' in stderr_of(proc), 'the first segment', proc)
    work = re.search(r'logs in (\S+)', stderr_of(proc))
    assert work is not None, stderr_of(proc)
    return proc, Path(work.group(1))


@pytest.mark.parametrize('name', INTERRUPTS)
def test_demo_stops_its_nodes_and_finalizes_the_bag_on_a_signal(tmp_path, ros_env, ros_domain,
                                                                name):
    bag = tmp_path / 'bag'
    proc, work = start_demo(tmp_path, ros_env, ros_domain, '--output', str(bag))
    children = descendants(proc.pid)
    assert len(children) >= 2, children  # the simulator and the recorder
    signals = INTERRUPTS[name]
    assert interrupt(proc, signals) == 128 + signals[0], stderr_of(proc)
    err = stderr_of(proc)
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert not {p for p in children if alive(p)}, 'node processes left running'
    assert (bag / 'metadata.yaml').exists(), 'the recorder did not finalize the bag'
    assert not work.exists(), f'{work} left behind'


def test_demo_killed_leaves_no_node(tmp_path, ros_env, ros_domain):
    proc, _ = start_demo(tmp_path, ros_env, ros_domain)
    children = descendants(proc.pid)
    assert len(children) >= 2, children
    proc.kill()
    proc.wait()
    assert not wait_gone(children), 'node processes outlived their killed parent'


def test_analyze_live_killed_leaves_no_recorder(tmp_path, ros_env):
    proc = start(tmp_path, 'analyze', '--live', '--keep', str(tmp_path / 'live'), env=ros_env)
    wait_for(lambda: len(descendants(proc.pid)) >= 1 and (tmp_path / 'live').exists(),
             'the recorder', proc)
    recorder = descendants(proc.pid)
    proc.kill()
    proc.wait()
    assert not wait_gone(recorder), 'the recorder outlived its killed parent'
    # It got SIGINT from the kernel, and finalized the bag as on Ctrl-C.
    assert (tmp_path / 'live' / 'metadata.yaml').exists()


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_analyze_live_stops_recording_on_a_signal_and_analyses(tmp_path, ros_env, signum):
    # During --live the first signal means "stop recording and analyse": with nothing
    # published the bag has no periods, which is a runtime failure (1), said in one line.
    proc = start(tmp_path, 'analyze', '--live', '--keep', str(tmp_path / 'live'), env=ros_env)
    wait_for(lambda: len(descendants(proc.pid)) >= 1 and (tmp_path / 'live').exists(),
             'the recorder', proc)
    recorder = descendants(proc.pid)
    assert interrupt(proc, (signum,)) == 1, stderr_of(proc)
    err = stderr_of(proc)
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert err.rstrip().splitlines()[-1].startswith('flapper analyze: error: '), err
    assert not {p for p in recorder if alive(p)}, 'the recorder left running'
    assert (tmp_path / 'live' / 'metadata.yaml').exists()


# --- flapper thrust: a signal in compiled code ------------------------------------------------

def cpu_seconds(pid: int) -> float:
    """Return the CPU time a process has used (user + system) [s]."""
    text = Path(f'/proc/{pid}/stat').read_text()
    fields = text[text.rindex(')') + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


HALF_MADE = """
import sys
from flapper_ros.cli.exits import run_command
from {module} import {name}


def body():
    half = {name}.__new__({name})  # as a signal in its __init__ leaves it
    raise KeyboardInterrupt


sys.exit(run_command('probe', body))
"""


@pytest.mark.parametrize('module, name', [
    # Seen on a fresh clone (cold cache): SIGINT while numba compiled the chain's kernels.
    ('llvmlite.binding.ffi', 'ObjectRef'),
    # flapper demo interrupted as it makes its executor (the optimizer node's CI failure).
    ('rclpy.executors', 'SingleThreadedExecutor'),
])
def test_an_interrupt_exits_without_a_half_made_objects_teardown_traceback(module, name):
    # Its __del__ then fails as the process exits: "Exception ignored in" and a traceback
    # after the one line.
    done = subprocess.run([sys.executable, '-c', HALF_MADE.format(module=module, name=name)],
                          capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stderr) == (130, 'probe: interrupted by SIGINT\n')


@pytest.mark.parametrize('spent', [2.5, 3.0, 3.5, 4.0, 4.5, 5.0])
def test_sigint_during_a_chains_computation_exits_130_without_a_traceback(tmp_path, spent):
    # Issue 25: Ctrl-C during a chain's computation printed "SystemError:
    # CPUDispatcher(<function chain_radau>) returned a result with an exception set" (5 of 6
    # tries): the interrupt is raised where a compiled kernel had called back into Python.
    # A soft chain computes for minutes; the signal comes after `spent` s of CPU, in it.
    proc = start(tmp_path, 'thrust', '--links', '10', '-b', '5', '-K', '0.01',
                 '--time-limit', '600')
    wait_for(lambda: cpu_seconds(proc.pid) >= spent, f'{spent} s of CPU time', proc)
    assert interrupt(proc, (signal.SIGINT,)) == 128 + signal.SIGINT, stderr_of(proc)
    assert stderr_of(proc) == 'flapper thrust: interrupted by SIGINT\n'
