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
``flapper bag``: ``info`` (what ``ros2 bag info`` shows) and ``repair`` (after a crash).

``flapper bag info BAG`` reads a bag directory's metadata.yaml, as ``ros2 bag info`` does, or
an ``.mcap`` file's summary.  ``flapper bag repair BAG`` finishes ``.mcap`` files whose writer
was killed (SIGKILL, power loss, full disk) and rebuilds metadata.yaml from them.
"""

from __future__ import annotations

import argparse
from datetime import datetime
from pathlib import Path
import sys

from flapper_ros.bag.format import BagError, NEVER, read_metadata_yaml, STORAGE_ID
from flapper_ros.bag.repair import metadata_from_scans, repair_bag, repair_file, scan_file


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='flapper bag', description=__doc__.strip().split(
        '\n')[0].strip('`'))
    commands = parser.add_subparsers(dest='command', required=True)
    info = commands.add_parser('info', help='show files, duration and counts per topic')
    info.add_argument('bag', type=Path, help='bag directory or .mcap file')
    repair = commands.add_parser(
        'repair', help='finish unfinished .mcap files; rebuild metadata.yaml')
    repair.add_argument('bag', type=Path, help='bag directory or .mcap file')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.command == 'info':
            sys.stdout.write(format_info(args.bag))
        else:
            sys.stdout.write(_repair(args.bag))
    except BagError as err:
        sys.stderr.write(f'flapper bag {args.command}: error: {err}\n')
        return 1
    return 0


def format_info(path: Path) -> str:
    """
    Describe a bag like ``ros2 bag info``: files, size, times, counts per topic.

    :raises BagError: if it is not a bag directory with metadata.yaml nor an ``.mcap`` file.
    """
    path = Path(path)
    if path.is_dir():
        metadata = read_metadata_yaml(path)
        files = [path / f.path for f in metadata.files]
    elif path.is_file():
        metadata = metadata_from_scans([scan_file(path)])
        files = [path]
    else:
        raise BagError(f'{path} does not exist')
    size = sum(f.stat().st_size for f in files if f.exists())
    start = metadata.starting_time
    rows = [
        ('Files', [f.name for f in files] or ['']),
        ('Bag size', [_size(size)]),
        ('Storage id', [STORAGE_ID]),
        ('ROS Distro', [metadata.ros_distro]),
        ('Duration', [f'{metadata.duration / 1e9:.9f}s']),
        ('Start', [_time(start) if start != NEVER else '']),
        ('End', [_time(start + metadata.duration) if start != NEVER else '']),
        ('Messages', [str(metadata.message_count)]),
        ('Topic information', [
            f'Topic: {t.name} | Type: {t.msgtype} | '
            f'Count: {metadata.message_counts.get(t.name, 0)} | '
            f'Serialization Format: {t.serialization_format}'
            for t in metadata.topics] or ['']),
    ]
    lines = []
    for label, values in rows:
        for index, value in enumerate(values):
            lines.append(f'{label + ":" if index == 0 else "":<19}{value}'.rstrip())
    return '\n'.join(lines) + '\n'


def _repair(path: Path) -> str:
    if path.is_dir():
        metadata = repair_bag(path)
        return (f'repaired {path}: {metadata.message_count} messages in '
                f'{len(metadata.files)} file(s); wrote {path / "metadata.yaml"}\n')
    if not path.is_file():
        raise BagError(f'{path} does not exist')
    was_complete = scan_file(path).complete
    scan = repair_file(path)
    verdict = 'was complete' if was_complete else 'repaired'
    return f'{path} {verdict}: {scan.message_count} messages\n'


def _size(size: float) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return f'{size:.1f} {unit}' if unit != 'B' else f'{size} B'
        size /= 1024
    return ''


def _time(ns: int) -> str:
    seconds, fraction = divmod(ns, 1_000_000_000)
    stamp = datetime.fromtimestamp(seconds).strftime('%b %d %Y %H:%M:%S')
    return f'{stamp}.{fraction:09d} ({seconds}.{fraction:09d})'


if __name__ == '__main__':
    sys.exit(main())
