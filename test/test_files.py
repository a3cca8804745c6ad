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

"""Output files: whole or not at all for regular files; links followed; streams written to."""

from __future__ import annotations

import csv
import os
from pathlib import Path
import stat
import subprocess
import sys
import threading

from flapper_ros.system.files import write_output
import pytest


def mode(path: Path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_a_new_file_gets_the_mode_of_a_plain_open_under_the_umask(tmp_path):
    previous = os.umask(0o027)
    try:
        write_output(tmp_path / 'new.json', b'{}')
        with open(tmp_path / 'plain.json', 'w'):
            pass
    finally:
        os.umask(previous)
    assert (tmp_path / 'new.json').read_bytes() == b'{}'
    assert mode(tmp_path / 'new.json') == mode(tmp_path / 'plain.json') == 0o640


def test_an_existing_file_is_replaced_keeping_its_mode_and_nothing_else_is_left(tmp_path):
    path = tmp_path / 'out.csv'
    path.write_bytes(b'old')
    os.chmod(path, 0o604)
    write_output(path, b'new')
    assert path.read_bytes() == b'new' and mode(path) == 0o604
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.csv']


def test_a_failed_write_leaves_the_old_content_and_no_temporary_file(tmp_path):
    path = tmp_path / 'out.csv'
    path.write_bytes(b'old')

    with pytest.raises(TypeError):
        write_output(path, 'not bytes')  # type: ignore[arg-type]
    assert path.read_bytes() == b'old'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.csv']


def test_a_missing_directory_is_an_error_naming_it(tmp_path):
    with pytest.raises(FileNotFoundError, match=f'the directory {tmp_path}/a/b does not exist'):
        write_output(tmp_path / 'a' / 'b' / 'out.txt', b'x')
    assert list(tmp_path.iterdir()) == []


def test_a_symbolic_link_is_followed_and_stays_a_link(tmp_path):
    target = tmp_path / 'data' / 'report.html'
    target.parent.mkdir()
    target.write_bytes(b'old')
    link = tmp_path / 'report.html'
    link.symlink_to(target)
    write_output(link, b'new')
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_bytes() == b'new'


def test_a_dangling_link_gets_its_target_written(tmp_path):
    target = tmp_path / 'later.json'
    link = tmp_path / 'link.json'
    link.symlink_to(target)
    write_output(link, b'[]')
    assert link.is_symlink() and target.read_bytes() == b'[]'


def test_a_fifo_is_written_into_not_replaced(tmp_path):
    fifo = tmp_path / 'pipe'
    os.mkfifo(fifo)
    received: list[bytes] = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()))
    reader.start()
    write_output(fifo, b'through the pipe')
    reader.join(timeout=60)
    assert received == [b'through the pipe']
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['pipe']


def test_dash_is_standard_output(tmp_path):
    code = ('import sys; from flapper_ros.system.files import write_output; '
            "print('text first'); write_output('-', b'bytes after\\n')")
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, cwd=tmp_path,
                          check=True)
    assert done.stdout == b'text first\nbytes after\n'
    assert list(tmp_path.iterdir()) == []


# --- flapper sweep --out: a file to resume, or a stream ----------------------------------

def test_sweep_writes_csv_to_dash_and_into_a_fifo(tmp_path, capsys):
    from flapper_ros.cli.sweep import main

    argv = ['--medium', 'viscous', '-b', '1', '-K', '10', '--no-progress', '--workers', '1']
    assert main([*argv, '--out', '-']) == 0
    to_stdout = capsys.readouterr().out
    assert to_stdout.startswith('medium,b,K,') and len(to_stdout.splitlines()) == 2
    fifo = tmp_path / 'rows.csv'
    os.mkfifo(fifo)
    received: list[bytes] = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()))
    reader.start()
    assert main([*argv, '--out', str(fifo)]) == 0
    reader.join(timeout=60)
    (into_fifo,) = received

    def rows(text: str) -> list[dict[str, str]]:  # all but the run time of each
        return [{k: v for k, v in row.items() if k != 'seconds'}
                for row in csv.DictReader(text.splitlines())]

    assert rows(into_fifo.decode()) == rows(to_stdout)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
