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
What a bag's bytes must pass before anything read from them is used.

- :func:`open_regular`: a bag's files are opened only if they are regular files (a FIFO
  named like one would block the reader forever), and at most ``limit`` bytes are read.
- :func:`load_yaml`: the YAML of a bag (metadata.yaml, QoS profiles, parameter snapshots)
  is size-capped and refused if it holds an alias (rosbag2 never writes one, and a few
  nested aliases expand to gigabytes: a "billion laughs").
- :func:`summary_damage`: an MCAP file's summary is used only if the footer's CRC over it
  matches (when the writer set one) and every offset and length it gives lies inside the
  file; otherwise the file is treated as one whose summary is lost, and rebuilt from its
  data by a repair.
"""

from __future__ import annotations

import os
from pathlib import Path
import stat
import struct
from typing import Any, BinaryIO, IO
import zlib

from flapper_ros.bag.errors import BagError
import yaml

# The most bytes of YAML a bag's metadata may hold: metadata.yaml of a bag of thousands of
# split files, with a parameter snapshot, is a few hundred KiB.
YAML_LIMIT = 1 << 20
MAGIC = b'\x89MCAP0\r\n'
FOOTER_OPCODE = 0x02
# opcode, length (20), summary_start, summary_offset_start, summary_crc; then the magic.
_FOOTER = struct.Struct('<BQQQI')
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def open_regular(path: str | os.PathLike[str]) -> BinaryIO:
    """
    Open ``path`` for reading in binary, if it is a regular file (symbolic links followed).

    Opened without blocking first, so that a FIFO is refused rather than waited on.

    :raises BagError: if it is not a regular file.
    :raises OSError: if it cannot be opened.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise BagError(f'{path} is not a regular file ({_kind(mode)}); a bag holds only '
                           'regular files')
        os.set_blocking(fd, True)
        return os.fdopen(fd, 'rb')
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | os.PathLike[str], limit: int) -> bytes:
    """
    Return the bytes of a regular file of at most ``limit`` bytes.

    :raises BagError: if it is not a regular file or is larger.
    :raises OSError: if it cannot be read.
    """
    with open_regular(path) as handle:
        size = os.fstat(handle.fileno()).st_size
        data = handle.read(limit + 1) if size <= limit else b''
        if size > limit or len(data) > limit:
            raise BagError(f'{path} is {max(size, len(data))} bytes, more than bag metadata '
                           f'may be ({limit} bytes)')
        return data


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, 'a FIFO'), (stat.S_ISDIR, 'a directory'),
                       (stat.S_ISCHR, 'a character device'), (stat.S_ISBLK, 'a block device'),
                       (stat.S_ISSOCK, 'a socket')):
        if test(mode):
            return name
    return 'not a plain file'


def load_yaml(text: str | bytes, what: str, *, limit: int = YAML_LIMIT) -> Any:
    """
    Parse one YAML document of a bag, refusing a large one or one that holds an alias.

    :param what: what the text is, for the error (``'/bag/metadata.yaml'``).
    :raises BagError: if it is longer than ``limit``, holds an alias, or is not YAML.
    """
    if len(text) > limit:
        raise BagError(f'{what} is {len(text)} bytes, more than bag metadata may be '
                       f'({limit} bytes)')
    try:
        # The events first, cheaply: an alias is refused before anything is built from it.
        for event in yaml.parse(text, Loader=_YAML_LOADER):
            if isinstance(event, yaml.AliasEvent):
                raise BagError(f'{what} holds a YAML alias (*{event.anchor}); bag metadata '
                               'never does, and aliases can expand without bound')
        return yaml.load(text, Loader=_YAML_LOADER)
    except (yaml.YAMLError, UnicodeDecodeError, ValueError) as err:
        # ValueError: for example a YAML int too large for the C loader's conversions.
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise BagError(f'{what} is not valid YAML: {reason}') from err


def summary_damage(handle: IO[bytes]) -> tuple[bool, str, int]:
    """
    Check an MCAP file's footer and summary before they are trusted.

    :return: ``(has_footer, reason, data_end)``: ``has_footer`` False if the file does not
        end with a footer and the magic (unfinished); ``reason`` is empty if the summary may
        be used, else why not (its CRC, an offset outside the file); ``data_end`` where the
        data section ends (the summary's start).
    """
    size = handle.seek(0, os.SEEK_END)
    if size < 2 * len(MAGIC) + _FOOTER.size:
        return False, '', size
    footer_at = size - len(MAGIC) - _FOOTER.size
    handle.seek(footer_at)
    tail = handle.read(_FOOTER.size + len(MAGIC))
    if tail[_FOOTER.size:] != MAGIC:
        return False, '', size
    opcode, length, start, offsets, crc = _FOOTER.unpack_from(tail)
    if opcode != FOOTER_OPCODE or length != _FOOTER.size - 9:
        return False, '', size
    data_end = start or footer_at
    if start and not len(MAGIC) < start <= footer_at:
        return True, f'its footer puts the summary at byte {start}, outside the file', size
    if offsets and not (start or len(MAGIC)) <= offsets <= footer_at:
        return (True, f'its footer puts the summary offsets at byte {offsets}, outside the '
                'file', size)
    if crc:
        actual = 0
        if start:
            handle.seek(start)
            left = footer_at - start
            while left:
                piece = handle.read(min(left, 1 << 20))
                if not piece:
                    return True, 'its summary ends early', size
                actual = zlib.crc32(piece, actual)
                left -= len(piece)
        actual = zlib.crc32(tail[:_FOOTER.size - 4], actual)
        if actual != crc:
            return True, (f'its summary fails its CRC ({actual:#010x}, '
                          f'{crc:#010x} recorded)'), data_end
    return True, '', data_end


def index_damage(summary: Any, data_end: int) -> str:
    """
    Check the offsets and lengths of a parsed summary against the data section.

    :param summary: ``mcap.reader`` Summary.
    :param data_end: where the data section ends (the summary's start, or the file size).
    :return: empty if every chunk, message index, attachment and metadata record the
        summary points at lies inside the data section; else what does not.
    """
    for chunk in summary.chunk_indexes:
        end = chunk.chunk_start_offset + chunk.chunk_length
        if chunk.chunk_start_offset < len(MAGIC) or end > data_end:
            return (f'its chunk index puts a chunk at bytes {chunk.chunk_start_offset} to '
                    f'{end}, outside the data')
        for channel, offset in chunk.message_index_offsets.items():
            if not end <= offset < data_end or channel not in summary.channels:
                return (f'its chunk index puts the message index of channel {channel} at '
                        f'byte {offset}, outside the data after its chunk')
    for index in (*summary.attachment_indexes, *summary.metadata_indexes):
        if index.offset < len(MAGIC) or index.offset + index.length > data_end:
            return f'its index puts a record at byte {index.offset}, outside the data'
    return ''


def inside(bag_dir: Path, name: str) -> Path:
    """
    Return ``bag_dir/name`` for a file name read from a bag's metadata.

    :raises BagError: if the name is absolute or leads outside ``bag_dir`` (``..``, a
        symbolic link out of it): metadata never sends a reader elsewhere.
    """
    path = Path(bag_dir) / name
    base = os.path.realpath(bag_dir)
    if (not name or os.path.isabs(name)
            or os.path.commonpath([base, os.path.realpath(path)]) != base):
        raise BagError(f'{Path(bag_dir) / "metadata.yaml"} lists the file {name!r}, which is '
                       f'not inside the bag directory; `flapper bag repair {bag_dir}` '
                       'rebuilds it from the .mcap files')
    return path
