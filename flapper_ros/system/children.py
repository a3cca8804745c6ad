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
Child processes that die with their parent.

A child left behind by a parent that was killed (SIGKILL leaves the parent no chance to clean
up) would run on for ever: a recorder recording, a pool worker computing.  Linux's
parent-death signal (``prctl(PR_SET_PDEATHSIG)``) makes the kernel signal the child when its
parent ends, however it ends; a process group would need the parent alive to signal it, and
a child of ours in a session of its own (which keeps a terminal's Ctrl-C for the parent to
handle) is outside our group anyway.  The signal is requested in the child, before it runs
anything, and survives ``exec``.  Elsewhere (not Linux) it is a no-op.

The request is tied to the parent *thread* that forked the child: start children from a
thread that lives as long as the process (the main thread).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
from typing import Any, Sequence

PR_SET_PDEATHSIG = 1

# Loaded here, in the parent: a forked child then only calls it (loading a library between
# fork and exec could deadlock on a lock another thread held at the fork).
_LIBC = ctypes.CDLL(ctypes.util.find_library('c') or None, use_errno=True) \
    if sys.platform.startswith('linux') else None


def die_with_parent(signum: int = signal.SIGKILL, parent: int | None = None) -> None:
    """
    Have the kernel send ``signum`` to this process when its parent ends.

    :param parent: the parent's pid, if known: if that parent ended before the request
        took effect (the child then belongs to a reaper), this process exits at once.
    :raises OSError: if the kernel refuses the request.
    """
    if _LIBC is not None and _LIBC.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) != 0:
        error = ctypes.get_errno()
        raise OSError(error, f'prctl(PR_SET_PDEATHSIG): {os.strerror(error)}')
    if parent is not None and os.getppid() != parent:
        os._exit(1)  # what the signal would have ended, before it could be asked for


def start_child(command: Sequence[str], *, death_signal: int = signal.SIGINT,
                **popen: Any) -> subprocess.Popen[Any]:
    """
    Start ``command`` as a child that receives ``death_signal`` when this process ends.

    SIGINT by default, on which the package's nodes stop cleanly (a recorder finalizes its
    bag).  The child runs in a session of its own, so that a terminal's Ctrl-C reaches only
    this process, which then stops the child in its own time.

    :param popen: further arguments of :class:`subprocess.Popen`.
    """
    parent = os.getpid()

    def request() -> None:
        die_with_parent(death_signal, parent)

    return subprocess.Popen(list(command), start_new_session=True, preexec_fn=request, **popen)
