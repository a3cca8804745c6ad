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
The sim's compiled kernels, made ready in the background while it steps on the Python ones.

Importing numba and loading the kernels from its cache take a second or more of CPU time,
compiling them on a cold cache (the first run after an install) ten; the interpreted core
steps a one-link flapper at some 20,000 steps per CPU second, 20 times what the default
1 kHz of steps in real time asks.  So ``flapper sim`` imports the core with its kernels
deferred (:func:`flapper_ros.core.jit.defer`): the node starts and publishes on the
interpreted kernels, and this thread meanwhile imports numba and loads the kernels from its
cache; where the cache lacks the stepper's (cold), a child process compiles them into it
(``flapper compile --sim``; numba cannot compile in this process while the Python kernels are
bound), and they are loaded after it.  Then, under the node's lock, the compiled kernels
take the interpreted ones' place (:meth:`flapper_ros.core.jit.Swap.install`).  Both give the
same numbers (to the bit on this machine, ``test_jit.py``), so the published sequence does
not depend on when that happens; only the CPU time per step does.  A chain's kernels are
tens of times dearer interpreted: a chain's stepper is built on
compiling ones (:func:`flapper_ros.core.jit.compile_now`), as without this, once these are in
place (:meth:`SimKernels.wait`).  Earlier, every kernel's dispatcher would take its place at
once, and the one-link stepper still running would compile its own, uncached, in its ticks:
a second of the pacing thread's CPU, the stream stalled meanwhile.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import threading
from typing import Callable

from flapper_ros.core import jit, rod_kernels, stepper

# The kernels a one-link stepper calls at every tick: loaded, the cache holds the sim's.
ENTRY = tuple(jit.qualified(f) for f in (
    stepper._plain_steps, stepper._sample, rod_kernels.rod_step, rod_kernels.balance_rate))
COMPILE = [sys.executable, '-m', 'flapper_ros.cli.compile', '--sim', '--quiet']
# How often the thread looks up from waiting for the child, to stop when the node does [s].
POLL = 0.1


class SimKernels:
    """
    Puts the compiled kernels in place of the interpreted ones, in a thread of its own.

    :param lock: held while they are swapped (the node's, which the steps hold).
    :param log: where to say what happens when the cache is cold (the node's info logger).
    """

    def __init__(self, lock: threading.RLock, log: Callable[[str], object]) -> None:
        self._lock = lock
        self._log = log
        self._stopped = threading.Event()
        self._child: subprocess.Popen[bytes] | None = None
        self._thread: threading.Thread | None = None

    @property
    def state(self) -> str:
        """Say what the stepper runs on: ``compiled``, ``interpreted`` or ``compiling``."""
        if not jit.ENABLED:
            return 'interpreted'
        if not jit.deferred():
            return 'compiled'
        return 'interpreted, compiling' if self._child is not None else 'interpreted, loading'

    def start(self) -> None:
        """Start making the kernels ready, if they are deferred (else they are already)."""
        if jit.deferred():
            self._thread = threading.Thread(target=self._run, name='sim kernels', daemon=True)
            self._thread.start()

    def wait(self, called_off: Callable[[], bool]) -> None:
        """
        Wait until the compiled kernels are in place, or will not be (started or not).

        A chain's kernels must not be put in place before these: a one-link stepper would
        then compile these, uncached, in its ticks (:func:`flapper_ros.core.jit.compile_now`
        binds every kernel).  ``called_off``: checked every :data:`POLL` s, ends the wait.
        """
        thread = self._thread
        while thread is not None and thread.is_alive() and not called_off():
            thread.join(POLL)

    def stop(self) -> None:
        """Stop the child compiling, if any, and wait for the thread."""
        self._stopped.set()
        child = self._child
        if child is not None and child.poll() is None:
            child.terminate()
        # Not left to run on: a daemon thread inside numba as the process exits can crash it.
        # It is loading from the cache (a second of CPU or so) or waiting on the child.
        if self._thread is not None:
            self._thread.join()

    def _run(self) -> None:
        swap = jit.prepare()
        if not swap.ready(ENTRY) and not self._stopped.is_set():
            self._log('numba has not compiled the kernels yet (the first run after an install): '
                      'compiling them in a child process, about 10 s of CPU time, while the '
                      'sim steps on the interpreted kernels')
            if not self._compile():
                return
            swap = jit.prepare()
            if not swap.ready(ENTRY):
                self._log('the compiled kernels did not load: the sim goes on interpreted')
                return
            with self._lock:
                swap.install()
            self._log('the sim steps on the compiled kernels from now on')
            return
        with self._lock:
            swap.install()

    def _compile(self) -> bool:
        """Run ``flapper compile --sim`` in a child; return whether it succeeded."""
        with tempfile.TemporaryFile() as errors:
            try:
                self._child = subprocess.Popen(COMPILE, stdin=subprocess.DEVNULL,
                                               stdout=subprocess.DEVNULL, stderr=errors)
            except OSError as err:
                self._log(f'cannot compile the kernels ({err}): the sim goes on interpreted')
                return False
            while not self._stopped.is_set():
                try:
                    self._child.wait(POLL)
                    break
                except subprocess.TimeoutExpired:
                    continue
            if self._stopped.is_set():
                return False
            errors.seek(0)
            error = errors.read().decode(errors='replace').strip().splitlines()
        if self._child.returncode != 0:
            self._log(f'compiling the kernels failed ({error[-1] if error else "no reason"}): '
                      'the sim goes on interpreted')
            return False
        return True
