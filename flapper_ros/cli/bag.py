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
an ``.mcap`` file's summary, and checks every chunk's CRC; an unfinished, empty or corrupt
file is reported (naming the file and the time span of a bad chunk) with exit status 1.
``flapper bag repair BAG`` finishes ``.mcap`` files whose writer was killed (SIGKILL, power
loss, full disk), keeping every complete message, and rebuilds metadata.yaml from them; each
file it changes is first copied to ``NAME_N.mcap.orig`` unless ``--in-place``.  ``--check``
only reports what a repair would do.
"""

from __future__ import annotations

import argparse
from datetime import datetime
from pathlib import Path
import sys

from flapper_ros.bag.format import (BagError, METADATA_FILE, NEVER, read_metadata_yaml,
                                    storage_files, STORAGE_ID)
from flapper_ros.bag.reader import (BadChunk, bag_files, read_messages, unfinished_reason)
from flapper_ros.bag.repair import keep_original, repair_bag, repair_file
from flapper_ros.bag.scan import scan_file
from flapper_ros.bag.summary import McapScan, metadata_from_scans


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='flapper bag', description='Inspect a bag (info: what ros2 bag info shows, and '
        'every chunk checked) or repair one after a crash (finish its files, rebuild '
        'metadata.yaml).',
        epilog='exit status: 0 a sound bag (or repaired), 1 a bag that cannot be read or '
        'needs a repair (the reason in one line), 2 a usage error.')
    commands = parser.add_subparsers(dest='command', required=True)
    info = commands.add_parser('info', help='show files, duration and counts per topic; '
                                            'check the chunk CRCs')
    info.add_argument('bag', type=Path, help='bag directory or .mcap file')
    repair = commands.add_parser(
        'repair', help='finish unfinished .mcap files; rebuild metadata.yaml')
    repair.add_argument('bag', type=Path, help='bag directory or .mcap file')
    repair.add_argument('--in-place', action='store_true',
                        help='change the files without keeping NAME_N.mcap.orig copies')
    repair.add_argument('--check', action='store_true',
                        help='only report what a repair would do; change nothing')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.command == 'info':
            text, problems = format_info(args.bag), check_files(args.bag)
            sys.stdout.write(text)
            for problem in problems:
                sys.stderr.write(f'flapper bag info: error: {problem}\n')
            return 1 if problems else 0
        if args.check:
            report, needed = check_repair(args.bag)
            sys.stdout.write(report)
            return 1 if needed else 0
        sys.stdout.write(_repair(args.bag, in_place=args.in_place))
    except BagError as err:
        sys.stderr.write(f'flapper bag {args.command}: error: {err}\n')
        return 1
    return 0


def format_info(path: Path) -> str:
    """
    Describe a bag like ``ros2 bag info``: files, size, times, counts per topic.

    :raises BagError: if it is not a bag directory with metadata.yaml nor an ``.mcap`` file,
        or a file is unfinished or empty.
    """
    path = Path(path)
    if path.is_dir():
        metadata = read_metadata_yaml(path)
        files = bag_files(path)
    elif path.is_file():
        scan = scan_file(path)
        if not scan.complete:
            raise BagError(_unfinished(path, scan))
        metadata = metadata_from_scans([scan])
        files = [path]
    else:
        bag_files(path)  # says what it is instead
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


def check_files(path: Path) -> list[str]:
    """
    Return what is wrong with a bag's files: unfinished, empty, missing, bad chunk CRCs.

    Every chunk is read and its CRC checked (when its writer set one).
    """
    problems = []
    files = bag_files(path)
    for file in files:
        if not file.exists():
            problems.append(f'{file} is listed in metadata.yaml but missing')
            continue
        scan = scan_file(file)
        if not scan.complete:
            problems.append(_unfinished(file, scan))
            continue
        if not scan.message_count:
            problems.append(f'{file} holds no messages')
        bad: list[BadChunk] = []
        indexes: list[str] = []
        for _ in read_messages(file, decode=False, on_bad_chunk=bad.append,
                               on_bad_index=indexes.append):
            pass
        problems.extend(str(b) for b in bad)
        problems.extend(indexes)
    return problems


def check_repair(path: Path) -> tuple[str, bool]:
    """Report, file by file, what a repair would keep; True if one is needed."""
    path = Path(path)
    if path.is_dir():
        files = storage_files(path)
    elif path.is_file():
        files = [path]
    else:
        bag_files(path)  # a FIFO or the like: says what it is
        files = []
    if not files:
        raise BagError(f'{path} is neither an .mcap file nor a bag directory with .mcap files')
    lines, needed = [], False
    for file in files:
        scan = scan_file(file, verify=True)
        if scan.complete:
            lines.append(f'{file}: complete, {scan.message_count} messages')
        elif scan.damage:
            needed = True
            lines.append(f'{file}: damaged ({scan.damage}); a repair rebuilds its summary and '
                         f'indexes from its data, keeping {scan.message_count} messages')
        else:
            needed = True
            lines.append(f'{file}: unfinished; a repair keeps {scan.message_count} messages')
    if path.is_dir():
        metadata = path / METADATA_FILE
        if not (metadata.exists() or metadata.is_symlink()):
            needed = True
            lines.append(f'{path}: no metadata.yaml; a repair writes it')
        else:
            try:
                for listed in bag_files(path):
                    if not listed.is_file():
                        what = 'missing' if not listed.exists() else 'not a regular file'
                        raise BagError(f'{METADATA_FILE} lists {listed.name}, which is {what}; '
                                       'a repair rebuilds it')
            except BagError as err:
                needed = True
                lines.append(f'{path}: {err}'.replace(
                    f'`flapper bag repair {path}` rebuilds it', 'a repair rebuilds it'))
    return '\n'.join(lines) + '\n', needed


def _unfinished(file: Path, scan: McapScan) -> str:
    what = (unfinished_reason(file, scan) if scan.damage or file.stat().st_size == 0 else
            'is unfinished (its writer was killed?)')
    return f'{file} {what}; `flapper bag repair` recovers what it holds'


def _repair(path: Path, *, in_place: bool = False) -> str:
    notes: list[str] = []
    if path.is_dir():
        metadata = repair_bag(path, in_place=in_place, notes=notes)
        text = (f'repaired {path}: {metadata.message_count} messages in '
                f'{len(metadata.files)} file(s); wrote {path / "metadata.yaml"}\n')
    else:
        bag_files(path)  # a FIFO, or missing: says so
        scan = scan_file(path, verify=True)
        copy = None
        if not scan.complete and not in_place:
            copy = keep_original(path, notes)
        after = repair_file(path, verify=True)
        verdict = 'was complete' if scan.complete else 'repaired'
        kept = f'; the original is kept as {copy}' if copy else ''
        text = f'{path} {verdict}: {after.message_count} messages{kept}\n'
    for note in notes:
        sys.stderr.write(f'flapper bag repair: {note}\n')
    return text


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
