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
Compile the numerical kernels to machine code with numba, when it is installed.

The kernels are plain Python on floats; ``numba.njit`` makes them some 10 to 50 times
faster, which is what lets a node step in microseconds and a sweep run in seconds.  Without
numba (``FLAPPER_NO_JIT=1``, or not installed) the same functions run as Python, with the
same results (to the bit on this machine; up to libm's rounding elsewhere).

A process that must answer before numba could start (the sim: importing numba and loading
the kernels from its cache take a second or more, compiling them on a cold cache ten) calls
:func:`defer` before the core is imported: the kernels are then bound as the Python
functions they are, and :func:`prepare` (in a worker thread) makes their numba dispatchers
and loads what numba's cache holds for them, after which :meth:`Swap.install` puts the
dispatchers in place of the Python functions in every module that holds them.  Code calls
kernels through module globals, looked up at each call, so from then on it runs machine
code; a call between the two finds either, to the same numbers.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
from typing import Any, Callable, cast, Iterable, TypeVar

F = TypeVar('F', bound=Callable[..., Any])

ENABLED = not os.environ.get('FLAPPER_NO_JIT') and importlib.util.find_spec('numba') is not None

_njit: Callable[..., Any] | None = None  # numba.njit, once imported
_deferred = False
# While deferred: the kernels made, as Python, and their dispatchers once made.
_python: list[Callable[..., Any]] = []
_dispatchers: dict[Callable[..., Any], Any] = {}
_installed = False
_lock = threading.RLock()


def _numba_njit() -> Callable[..., Any] | None:
    global _njit, ENABLED
    if _njit is None and ENABLED:
        try:
            from numba import njit
        except ImportError:
            ENABLED = False
        else:
            _njit = njit
    return _njit


def _dispatcher(function: Callable[..., Any]) -> Any:
    njit = _numba_njit()
    if njit is None:
        return function
    return njit(cache=True, nogil=True)(function)


def kernel(function: F) -> F:
    """Compile ``function`` with ``numba.njit`` (cached on disk), or return it unchanged."""
    with _lock:
        if not ENABLED:
            return function
        if _deferred and not _installed:
            _python.append(function)
            return function
    # A numba dispatcher is called as the function it compiles, with the same signature.
    return cast(F, _dispatcher(function))


def compiled(function: Callable[..., Any]) -> bool:
    """Whether calling a :func:`kernel` now runs machine code already in this process."""
    return not ENABLED or bool(getattr(function, 'signatures', ()))


def defer() -> bool:
    """
    Bind the kernels made from now on as Python, until :meth:`Swap.install`.

    :return: whether they are deferred: not if numba is missing or disabled, or if a kernel
        was already compiled in this process (the core is imported: nothing to defer).
    """
    global _deferred
    with _lock:
        if ENABLED and _njit is None:
            _deferred = True
        return _deferred


def deferred() -> bool:
    """Whether kernels run as Python now, awaiting :meth:`Swap.install`."""
    return _deferred and not _installed and ENABLED


class Swap:
    """
    The deferred kernels' dispatchers, made by :func:`prepare`, to put in their place.

    :ivar loaded: the qualified names of the kernels with machine code loaded.
    """

    def __init__(self, loaded: set[str]) -> None:
        self.loaded = loaded

    def ready(self, names: Iterable[str]) -> bool:
        """Whether each kernel named (``module.name``) has machine code loaded."""
        return set(names) <= self.loaded

    def install(self) -> None:
        """Bind the dispatchers in place of the Python kernels, in every module of ours."""
        global _installed
        with _lock:
            if _installed:
                return
            # By identity: a module's other globals need not be hashable.
            swaps = {id(f): (f, d) for f, d in _dispatchers.items()}
            for name, module in list(sys.modules.items()):
                if module is None or not name.startswith('flapper_ros.'):
                    continue
                namespace = vars(module)
                for key, value in list(namespace.items()):
                    function, dispatcher = swaps.get(id(value), (None, None))
                    if function is value:
                        namespace[key] = dispatcher
            _installed = True


def qualified(function: Callable[..., Any]) -> str:
    """Return ``module.name`` of a kernel, as :meth:`Swap.ready` takes it."""
    function = getattr(function, 'py_func', function)
    return f'{function.__module__}.{function.__qualname__}'


def prepare(load: bool = True) -> Swap:
    """
    Make the deferred kernels' dispatchers and load what numba's cache holds for each.

    Loading takes machine code from the cache only (a miss is skipped, not compiled: the
    kernels a dispatcher calls are still Python functions until :meth:`Swap.install`, which
    numba cannot compile against); another process running them compiled (``flapper
    compile --sim``) fills the cache.  ``load`` False makes the dispatchers only, which
    then compile on first call.
    """
    with _lock:
        for function in _python:
            if function not in _dispatchers:
                _dispatchers[function] = _dispatcher(function)
        made = list(_dispatchers.items())
    loaded = set()
    for function, dispatcher in made:
        if dispatcher is function:
            continue  # numba failed to import: nothing to load
        if load:
            for signature in _cached_signatures(dispatcher):
                try:
                    dispatcher.compile(signature)
                except Exception:  # noqa: B902 (gone from the cache since: left to compile)
                    pass
        if dispatcher.signatures:
            loaded.add(qualified(function))
    return Swap(loaded)


def _cached_signatures(dispatcher: Any) -> list[Any]:
    """Return the signatures numba's cache holds, fresh, for ``dispatcher``."""
    # numba's own cache objects (numba.core.caching.Cache): no public call lists them.
    try:
        cache = dispatcher._cache
        index = cache._cache_file._load_index()
        codegen = dispatcher.targetctx.codegen()
        return [key[0] for key in index
                if key == cache._index_key(key[0], codegen)]
    except Exception:  # noqa: B902 (another numba: then nothing is taken from its cache)
        return []


def compile_now() -> None:
    """
    Put the deferred kernels' dispatchers in place now (as if not deferred).

    What numba's cache holds is loaded first, here: else a kernel another thread calls next
    (the sim's one-link stepper, at its next tick) would load it in that call.  The rest
    compile on first call.
    """
    with _lock:
        if deferred():
            prepare().install()
