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
Output files written whole or not at all.

:func:`write_output` writes a regular file through a temporary file beside it and a rename,
so a reader never sees it half written and a failure leaves the old content.  The new file
gets the permissions a plain ``open(path, 'w')`` would give: an existing file keeps its
mode, a new one gets ``0o666`` less the umask (``mkstemp`` alone would make it private).  A
symbolic link is followed (its target is replaced, the link stays); a FIFO, a terminal or
another non-regular file is written to as it is, since it cannot be replaced; ``-`` is
standard output.  No directory is made on the way: a missing parent directory is an error
naming it (a typo in a path would otherwise start a new tree), which
:func:`check_output` reports before any work is done.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
import stat
import sys
import tempfile

STDOUT = '-'


def _umask() -> int:
    # There is no call that reads the umask without setting it.
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_output(path: str | os.PathLike[str], *, directory: bool = False) -> None:
    """
    Check, before the work that makes it, that an output can be written where it is asked.

    :param directory: ``path`` is an output directory (``--plot DIR``), made if missing.
    :raises FileNotFoundError: naming the parent directory if it does not exist.
    :raises NotADirectoryError: if the parent (or, for a directory, ``path``) is not one.
    """
    if os.fspath(path) == STDOUT:
        return
    given = Path(path)
    parent = Path(os.path.realpath(given)).parent
    shown = given.parent if str(given.parent) else Path('.')
    if not parent.exists():
        raise FileNotFoundError(errno.ENOENT, f'the directory {shown} does not exist',
                                os.fspath(path))
    if not parent.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f'{shown} is not a directory', os.fspath(path))
    if directory and given.exists() and not given.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, 'it exists and is not a directory',
                                 os.fspath(path))


def make_output_directory(path: str | os.PathLike[str]) -> Path:
    """
    Make the output directory ``path`` if it is missing; its parent must exist.

    :raises OSError: as :func:`check_output`, or if it cannot be made.
    """
    check_output(path, directory=True)
    Path(path).mkdir(exist_ok=True)
    return Path(path)


def write_output(path: str | os.PathLike[str], data: bytes) -> None:
    """
    Write ``data`` to ``path``: atomically for a regular file, as a stream otherwise.

    :raises OSError: if it cannot be written (its directory is missing, say); a regular file
        is then left as it was.
    """
    if os.fspath(path) == STDOUT:
        sys.stdout.flush()
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    target = Path(os.path.realpath(path))  # through any symbolic links
    try:
        mode = os.stat(target).st_mode
    except FileNotFoundError:
        mode = None
    if mode is not None and not stat.S_ISREG(mode):
        with open(target, 'wb') as stream:  # a FIFO, a device: write into it
            stream.write(data)
        return
    check_output(path)
    handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=f'.{target.name}.')
    try:
        with os.fdopen(handle, 'wb') as out:
            out.write(data)
        os.chmod(temporary, stat.S_IMODE(mode) if mode is not None else 0o666 & ~_umask())
        os.replace(temporary, target)
    except BaseException:
        os.unlink(temporary)
        raise
