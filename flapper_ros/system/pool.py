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
A process pool whose workers leave Ctrl-C to their parent and die with it.

:func:`process_pool` starts it the safest fast way; :func:`stop_pool` ends running tasks at once.
The sweeps and the figures use it.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
import gc
import multiprocessing
import os
import signal
import threading

from flapper_ros.system.children import die_with_parent


def _start_worker(parent: int | None) -> None:
    """Prepare a pool worker: it ends with its parent, and leaves Ctrl-C to the parent."""
    # A terminal's Ctrl-C reaches the whole process group; the parent decides what it means
    # (stop_pool) and a worker must not print a KeyboardInterrupt traceback meanwhile.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    # A parent killed outright cannot stop its workers; the kernel does it then.
    die_with_parent(signal.SIGKILL, parent)


class _Pool(ProcessPoolExecutor):
    """A process pool that keeps the heap its forked workers share frozen until shut down."""

    frozen = False

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        super().shutdown(wait=wait, cancel_futures=cancel_futures)
        if self.frozen:
            self.frozen = False
            gc.unfreeze()  # what became garbage meanwhile is collected again


def process_pool(workers: int) -> ProcessPoolExecutor:
    """
    Return a process pool of ``workers`` processes, started the safest fast way.

    Its workers ignore SIGINT and die with the process that forked them (this one, or the
    forkserver, which ends with this one); :func:`stop_pool` ends them at once.  Under fork,
    the objects alive now are frozen (:func:`gc.freeze`) until the pool is shut down.
    """
    # fork is fastest, but forking a process that runs other threads (a progress bar's
    # monitor, a ROS executor) can deadlock a child; then start workers from a clean server.
    method = 'fork' if threading.active_count() == 1 and os.name == 'posix' else None
    if method is None and 'forkserver' in multiprocessing.get_all_start_methods():
        method = 'forkserver'
    context = multiprocessing.get_context(method)
    # Under fork the workers' parent is this process: a worker that finds another parent
    # was orphaned before it could ask for the parent-death signal.
    parent = os.getpid() if method == 'fork' else None
    pool = _Pool(max_workers=workers, mp_context=context, initializer=_start_worker,
                 initargs=(parent,))
    if method == 'fork':
        # Python's advice for fork without exec: the collector, in the workers and here, then
        # leaves alone the heap they share (numba's, scipy's and matplotlib's objects, the
        # most of it).  It walked that heap at every full collection, and so wrote to every
        # page of it, which each worker then copied: flapper figures took 0.4 to 0.8 s
        # longer here.
        gc.freeze()
        pool.frozen = True
    return pool


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """End a pool's workers now, running tasks and all, and shut it down."""
    # ProcessPoolExecutor has no public way to end running tasks before Python 3.14
    # (terminate_workers); its table of worker processes is the one handle on them.
    workers = getattr(pool, '_processes', None) or {}
    for process in list(workers.values()):
        if process.is_alive():
            process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)
