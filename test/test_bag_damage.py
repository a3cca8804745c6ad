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
Bag tools never hang, never trace back and never mislabel damage (issue 25, items 4-6, 10).

Each case runs a ``flapper`` command on a damaged bag: a FIFO named like a bag file, a huge
or non-map metadata.yaml, an alias bomb, a flipped bit in the summary, a message index or
chunk with a damaged length, a file path outside the bag, a repair killed while it keeps its
backup, and outputs into missing directories.  The cases that could hang (FIFOs, a huge
metadata.yaml) run the installed command as a process with a deadline, as do a killed
repair and the replays; the others run its ``main`` in this process (a process each cost a
second of start-up, most of this file's time).  Each must give its exit
status (1 for a bag that cannot be read, 0 once repaired) and a one-line reason, never a
traceback; a repair rebuilds what the data still holds, as mcap's and rosbags' readers
agree.  Last, the seeded fuzz run of ``bag_fuzz`` (random damage of bytes and metadata).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path
import random
import shutil
import signal
import struct
import subprocess
import sys
import time

from bag_fuzz import make_base, NAME
from bag_readers import readers_agree
from executables import executable
from flapper_ros.cli import main
from mcap.reader import make_reader
import pytest

DEADLINE = 120.0  # s; a hang is a failure, however loaded the machine


def flapper(*args: str, process: bool = False) -> tuple[int, str, str]:
    """
    Run ``flapper ARGS``; return (status, stdout, stderr); fail on a hang or traceback.

    :param process: run the installed command, with a deadline (a case that could hang);
        else its ``main`` here, where an error it lets out fails the test as it raises.
    """
    if not process:
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main.main([str(a) for a in args])
            except SystemExit as exited:  # argparse's usage errors
                status = exited.code
        assert 'Traceback' not in err.getvalue(), err.getvalue()
        return status, out.getvalue(), err.getvalue()
    try:
        done = subprocess.run([executable('flapper'), *map(str, args)], capture_output=True,
                              text=True, timeout=DEADLINE)
    except subprocess.TimeoutExpired:
        pytest.fail(f'flapper {" ".join(map(str, args))} hung for {DEADLINE} s')
    assert 'Traceback' not in done.stderr, done.stderr
    return done.returncode, done.stdout, done.stderr


def one_error(err: str, prog: str) -> str:
    """Return the error line of ``err``, asserting there is exactly one such line."""
    lines = [line for line in err.splitlines() if ': error: ' in line]
    assert len(lines) == 1 and lines[0].startswith(f'{prog}: error: '), err
    return lines[0]


@pytest.fixture(scope='module')
def base(tmp_path_factory) -> Path:
    return make_base(tmp_path_factory.mktemp('base'))


@pytest.fixture
def bag(base, tmp_path) -> Path:
    copy = tmp_path / NAME
    shutil.copytree(base, copy)
    return copy


def file_of(bag: Path) -> Path:
    return bag / f'{NAME}_0.mcap'


def the_readers_agree_after_repair(bag: Path, base: Path) -> None:
    """Repair ``bag``; then bag info passes and every reader counts what ``base`` holds."""
    status, _, err = flapper('bag', 'repair', bag)
    assert status == 0, err
    status, _, err = flapper('bag', 'info', bag)
    assert status == 0, err
    assert readers_agree(bag) == readers_agree(base)


def test_a_fifo_named_like_a_bag_file_is_refused_not_waited_on(bag, base, tmp_path):
    fifo = tmp_path / 'named.mcap'
    os.mkfifo(fifo)
    for command in (['bag', 'info'], ['bag', 'repair', '--check'], ['bag', 'repair'],
                    ['analyze']):
        status, _, err = flapper(*command, fifo, process=True)
        assert status == 1
        assert 'is neither a bag directory nor a regular file' in one_error(
            err, f'flapper {command[0]}' if command[0] == 'analyze' else
            f'flapper bag {command[1]}')
    # Listed by metadata.yaml as the bag's file.
    os.mkfifo(bag / f'{NAME}_1.mcap')
    metadata = bag / 'metadata.yaml'
    metadata.write_text(metadata.read_text().replace(f'path: {NAME}_0.mcap',
                                                     f'path: {NAME}_1.mcap'))
    for command, prog in ((['bag', 'info'], 'flapper bag info'),
                          (['analyze'], 'flapper analyze')):
        status, _, err = flapper(*command, bag, process=True)
        assert status == 1
        assert 'is not a regular file (a FIFO)' in one_error(err, prog)
    status, out, _ = flapper('bag', 'repair', '--check', bag, process=True)
    assert status == 1 and 'not a regular file; a repair rebuilds it' in out
    the_readers_agree_after_repair(bag, base)
    assert (bag / f'{NAME}_1.mcap').is_fifo()  # not touched


def test_metadata_yaml_as_a_fifo_is_refused(bag):
    (bag / 'metadata.yaml').unlink()
    os.mkfifo(bag / 'metadata.yaml')
    status, _, err = flapper('bag', 'info', bag, process=True)
    assert status == 1
    assert 'metadata.yaml is not a regular file (a FIFO)' in one_error(err, 'flapper bag info')
    status, _, err = flapper('bag', 'repair', bag, process=True)
    assert status == 1 and 'is not a regular file' in one_error(err, 'flapper bag repair')


def test_a_huge_metadata_yaml_is_refused_before_it_is_read(bag, base):
    (bag / 'metadata.yaml').write_text('x: "' + 'a' * 20_000_000 + '"\n')
    for command, prog in ((['bag', 'info'], 'flapper bag info'),
                          (['analyze'], 'flapper analyze')):
        status, _, err = flapper(*command, bag, process=True)
        assert status == 1
        assert 'more than bag metadata may be (1048576 bytes)' in one_error(err, prog)
    status, out, _ = flapper('bag', 'repair', '--check', bag, process=True)
    assert status == 1 and 'a repair rebuilds it' in out
    the_readers_agree_after_repair(bag, base)


BOMB = ('a: &a ["lol", "lol"]\nb: &b [*a, *a, *a, *a]\nc: &c [*b, *b, *b, *b]\n'
        'd: &d [*c, *c, *c, *c]\nrosbag2_bagfile_information: {custom_data: {x: *d}}\n')


@pytest.mark.parametrize('text, reason', [
    ('- a\n- b\n', 'its top level is a sequence, not a map'),
    ('just text\n', 'its top level is a str scalar, not a map'),
    ('', 'its top level is empty, not a map'),
    ('rosbag2_bagfile_information: [1, 2]\n', 'holds no rosbag2_bagfile_information map'),
    ('rosbag2_bagfile_information: {custom_data: [1]}\n', 'not rosbag2 bag metadata'),
    (BOMB, 'holds a YAML alias (*a)'),
])
def test_metadata_that_is_not_a_map_is_an_error_that_repair_fixes(bag, base, spawn, text,
                                                                  reason):
    (bag / 'metadata.yaml').write_text(text)
    for command, prog in ((['bag', 'info'], 'flapper bag info'),
                          (['analyze'], 'flapper analyze')):
        status, _, err = flapper(*command, bag)
        assert status == 1
        line = one_error(err, prog)
        assert reason in line and 'flapper bag repair' in line
    status, out, _ = flapper('bag', 'repair', '--check', bag)
    assert status == 1 and 'a repair rebuilds it' in out
    replay = spawn('replay', str(bag))
    assert replay.wait(timeout=DEADLINE) == 1
    log = replay.log_path.read_text()
    assert reason in log and 'Traceback' not in log and len(log.splitlines()) == 1
    the_readers_agree_after_repair(bag, base)


def chunks_end(data: bytes) -> int:
    """Return where the chunks and their message indexes end (the rest is rewritten)."""
    at = 8
    while True:
        opcode, length = struct.unpack_from('<BQ', data, at)
        if opcode not in (0x01, 0x03, 0x04, 0x06, 0x07):  # header, schema, channel, chunk
            return at
        at += 9 + length


def summary_start(data: bytes) -> int:
    return struct.unpack_from('<Q', data, len(data) - 8 - 29 + 9)[0]


@pytest.mark.parametrize('seed', range(4))
def test_a_flipped_bit_in_the_summary_is_caught_and_rebuilt_from_the_data(bag, base, seed):
    file = file_of(bag)
    data = bytearray(file.read_bytes())
    rng = random.Random(seed)
    offset = rng.randrange(summary_start(data), len(data) - 8)
    data[offset] ^= 1 << rng.randrange(8)
    file.write_bytes(bytes(data))
    status, _, err = flapper('bag', 'info', bag)
    assert status == 1
    assert 'is damaged' in one_error(err, 'flapper bag info')
    status, out, _ = flapper('bag', 'repair', '--check', bag)
    assert status == 1 and 'damaged (' in out and 'a repair rebuilds its summary' in out
    status, _, err = flapper('analyze', bag)
    assert status == 1 and 'flapper bag repair' in one_error(err, 'flapper analyze')
    the_readers_agree_after_repair(bag, base)
    assert (bag / f'{NAME}_0.mcap.orig').read_bytes() == bytes(data)
    # Only the summary was rebuilt: the chunks and indexes are the writer's, byte for byte.
    original = file_of(base).read_bytes()
    assert file.read_bytes()[:chunks_end(original)] == original[:chunks_end(original)]


def chunk_indexes(file: Path):
    with open(file, 'rb') as handle:
        return sorted(make_reader(handle).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)


@pytest.mark.parametrize('record', ['message index', 'chunk'])
def test_a_record_with_a_huge_length_is_read_around_and_repaired(bag, base, spawn, record):
    file = file_of(bag)
    data = bytearray(file.read_bytes())
    chunk = chunk_indexes(file)[1]
    at = (min(chunk.message_index_offsets.values()) if record == 'message index'
          else chunk.chunk_start_offset)
    data[at + 1:at + 9] = struct.pack('<Q', 2**62)
    file.write_bytes(bytes(data))
    status, _, err = flapper('bag', 'info', bag)
    assert status == 1 and 'damaged' in one_error(err, 'flapper bag info')
    status, out, _ = flapper('bag', 'repair', '--check', bag)
    assert status == 1 and 'a damaged record length or message index' in out
    if record == 'message index':
        # The chunk itself is intact: the readers find its messages without the index.
        status, _, err = flapper('analyze', bag)
        assert status == 0, err
        replay = spawn('replay', str(bag), '--rate', '1000')
        assert replay.wait(timeout=DEADLINE) == 0
        assert 'Traceback' not in replay.log_path.read_text()
    the_readers_agree_after_repair(bag, base)
    # The damaged bytes were written anew in place: the file reads as it was written.
    original = file_of(base).read_bytes()
    assert file.read_bytes()[:chunks_end(original)] == original[:chunks_end(original)]


def test_the_bad_chunk_message_names_the_cause_once(bag):
    file = file_of(bag)
    chunk = chunk_indexes(file)[1]
    data = bytearray(file.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0x10
    file.write_bytes(bytes(data))
    status, _, err = flapper('bag', 'info', bag)
    assert status == 1
    line = one_error(err, 'flapper bag info')
    assert line.count('is corrupt') == 1 and 'is corrupt: CRC 0x' in line
    assert ': .:' not in line and f'the chunk at byte {chunk.chunk_start_offset}' in line


@pytest.mark.parametrize('path', ['/etc/passwd', '../outside.mcap', 'link.mcap'])
def test_metadata_paths_must_stay_inside_the_bag(bag, tmp_path, path):
    shutil.copy(file_of(bag), tmp_path / 'outside.mcap')
    (bag / 'link.mcap').symlink_to(tmp_path / 'outside.mcap')
    metadata = bag / 'metadata.yaml'
    metadata.write_text(metadata.read_text().replace(f'path: {NAME}_0.mcap', f'path: {path}'))
    for command, prog in ((['bag', 'info'], 'flapper bag info'),
                          (['analyze'], 'flapper analyze')):
        status, _, err = flapper(*command, bag)
        assert status == 1
        assert f"lists the file '{path}', which is not inside the bag directory" in one_error(
            err, prog)
    status, out, err = flapper('bag', 'repair', '--check', bag)
    # The link beside the bag's file is refused too, before metadata.yaml is looked at.
    assert status == 1 and 'not inside the bag directory' in out + err


@pytest.mark.parametrize('metadata', [True, False])
def test_a_bag_file_that_links_out_of_the_bag_is_refused(bag, tmp_path, metadata):
    # A symbolic link named like the bag's own file, to a bag file elsewhere: neither read
    # nor rebuilt into metadata.yaml, and repair writes nothing through it.
    outside = tmp_path / 'elsewhere.mcap'
    shutil.move(file_of(bag), outside)
    file_of(bag).symlink_to(outside)
    if not metadata:
        (bag / 'metadata.yaml').unlink()
    before = outside.read_bytes()
    for command, prog in ((['bag', 'info'], 'flapper bag info'),
                          (['analyze'], 'flapper analyze'),
                          (['bag', 'repair'], 'flapper bag repair'),
                          (['bag', 'repair', '--in-place'], 'flapper bag repair')):
        status, out, err = flapper(*command, bag)
        assert status == 1, (command, out, err)
        line = one_error(err, prog)
        # Without metadata.yaml, bag info says that first.
        assert 'not inside the bag directory' in line or (
            command[1:] == ['info'] and 'metadata.yaml does not exist' in line)
    assert outside.read_bytes() == before
    assert sorted(p.name for p in bag.iterdir()) == sorted(
        [file_of(bag).name] + (['metadata.yaml'] if metadata else []))


def unfinished(bag: Path) -> bytes:
    """Cut the bag's file inside its last chunk (its writer was killed); return the bytes."""
    file = file_of(bag)
    last = chunk_indexes(file)[-1]
    data = file.read_bytes()[:last.chunk_start_offset + last.chunk_length // 2]
    file.write_bytes(data)
    return data


def test_an_incomplete_backup_is_said_and_made_anew(bag):
    data = unfinished(bag)
    backup = bag / f'{NAME}_0.mcap.orig'
    backup.write_bytes(data[:len(data) // 3])  # an older repair killed while copying
    status, _, err = flapper('bag', 'repair', bag)
    assert status == 0, err
    assert f'{backup} was incomplete' in err and 'made anew' in err
    assert backup.read_bytes() == data


def test_another_backup_is_kept_and_the_repair_refused(bag):
    data = unfinished(bag)
    backup = bag / f'{NAME}_0.mcap.orig'
    backup.write_bytes(b'something else')
    status, _, err = flapper('bag', 'repair', bag)
    assert status == 1
    line = one_error(err, 'flapper bag repair')
    assert 'exists and is not a copy' in line and 'move it away' in line
    assert backup.read_bytes() == b'something else' and file_of(bag).read_bytes() == data


def test_a_repair_killed_anywhere_leaves_no_short_backup(bag):
    data = unfinished(bag)
    backup = bag / f'{NAME}_0.mcap.orig'
    for delay in (0.0, 0.05, 0.1, 0.2, 0.3, 0.5):
        repair = subprocess.Popen([executable('flapper'), 'bag', 'repair', str(bag)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)  # not a wait for an event: any moment is a case
        repair.send_signal(signal.SIGKILL)
        repair.wait(timeout=DEADLINE)
        # Either no backup yet, or a whole one; never a short one that looks complete.
        assert not backup.exists() or backup.read_bytes() == data
        if file_of(bag).read_bytes() != data:
            break  # this one got as far as repairing
    status, _, err = flapper('bag', 'repair', bag)
    assert status == 0, err
    assert backup.read_bytes() == data
    assert not list(bag.glob('.*partial'))


@pytest.mark.parametrize('option', ['--csv', '--json', '--report', '--plot'])
def test_analyze_outputs_into_a_missing_directory_are_errors_naming_it(bag, tmp_path, option):
    target = tmp_path / 'missing' / 'out'
    status, out, err = flapper('analyze', bag, option, target)
    assert status == 1 and out == ''
    assert f'the directory {tmp_path / "missing"} does not exist' in one_error(
        err, 'flapper analyze')
    assert not (tmp_path / 'missing').exists()


def test_plot_makes_its_own_directory_but_not_its_parent(bag, tmp_path):
    status, _, err = flapper('analyze', bag, '--plot', tmp_path / 'plots')
    assert status == 0, err
    assert any((tmp_path / 'plots').glob('*.png'))


@pytest.mark.parametrize('command', [
    ['figures', '--quick', '--out'],
    ['sweep', '--medium', 'viscous', '-b', '1', '-K', '10', '--workers', '1', '--no-progress',
     '--out'],
])
def test_other_outputs_into_a_missing_directory_are_an_error_naming_it(tmp_path, command):
    target = tmp_path / 'missing' / 'out'
    status, _, err = flapper(*command, target)
    assert status == 1
    assert f'the directory {tmp_path / "missing"} does not exist' in one_error(
        err, f'flapper {command[0]}')
    assert not (tmp_path / 'missing').exists()


def test_the_seeded_fuzz_run_finds_nothing(tmp_path):
    """Random damage of bag bytes and metadata (``bag_fuzz``): 25 cases, 5 of each kind."""
    script = Path(__file__).resolve().parent / 'bag_fuzz.py'
    try:
        done = subprocess.run([sys.executable, str(script), '--seed', '25', '--cases', '25'],
                              capture_output=True, text=True, timeout=10 * DEADLINE,
                              cwd=tmp_path)
    except subprocess.TimeoutExpired:
        pytest.fail('the fuzz run hung')
    assert 'Traceback' not in done.stderr, done.stderr
    result = json.loads(done.stdout)
    assert result['failures'] == [] and done.returncode == 0
    assert result['cases'] == 25
    kinds = {name.split(':')[0] for name in result['outcomes']}
    assert kinds == {'flip', 'summary_flip', 'truncate', 'length', 'metadata'}


# The Header record after the magic: opcode, length (8 bytes), then the profile's length (4)
# and 'ros2', the library's length (4) and the library.
HEADER_LENGTHS = {'profile': 17, 'library': 25}


# Flips that make a length longer (4 -> 5 or 20, 31 -> 63, 2**24 + 31 or 2**31 + 31); one
# that makes it shorter leaves a header every reader reads.
@pytest.mark.parametrize('string, bit', [('profile', 0), ('profile', 4), ('library', 5),
                                         ('library', 24), ('library', 31)])
def test_a_flipped_bit_in_a_header_strings_length_is_repaired(bag, base, string, bit):
    # Found by bench/fuzz_bags.py (seed 2506, a flip at byte 28): the scan read the header
    # by its record's length, mcap's reader by the string's, on into the chunks; the repair
    # said it had finished the file, and bag info still failed (UnicodeDecodeError).
    file = file_of(bag)
    data = bytearray(file.read_bytes())
    offset = HEADER_LENGTHS[string] + bit // 8
    data[offset] ^= 1 << bit % 8
    file.write_bytes(bytes(data))
    status, _, err = flapper('bag', 'info', bag)
    assert status == 1 and 'is damaged' in one_error(err, 'flapper bag info')
    the_readers_agree_after_repair(bag, base)
    with open(file, 'rb') as handle:
        assert make_reader(handle).get_header().profile == 'ros2'
    assert file.with_name(file.name + '.orig').read_bytes() == bytes(data)
