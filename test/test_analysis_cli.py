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

"""``flapper analyze``: its outputs, and bad bags (a clear message, status 1, nothing written)."""

from __future__ import annotations

import csv
import io
import json
import shutil
import subprocess

from executables import executable
from flapper_ros.cli.analyze import main
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from synthetic_bags import run_messages, STORE, Stretch, write_bag

RUN = [Stretch(1.0, 6, 1.5), Stretch(2.0, 8, 1.0, {'stiffness': 0.52, 'frequency': 2.0})]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp('bags') / 'run', run_messages(RUN))


def run(capsys, *args: str) -> tuple[int, str, str]:
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def test_table_json_csv_plots_and_report(bag, tmp_path, capsys):
    status, out, err = run(capsys, bag, '--csv', tmp_path / 'out.csv', '--plot',
                           tmp_path / 'figures', '--report', tmp_path / 'report.html')
    assert status == 0, err
    assert 'F model [N]' in out and 'segment 1 starts with stiffness = 0.52' in out
    rows = list(csv.DictReader(io.StringIO((tmp_path / 'out.csv').read_text())))
    assert [float(r['mean_thrust']) for r in rows] == pytest.approx([1.5, 1.0], rel=1e-12)
    assert rows[1]['stiffness'] == '0.52'
    pngs = sorted(p.name for p in (tmp_path / 'figures').iterdir())
    assert pngs == ['overview.png', 'segment_0.png', 'segment_1.png']
    for name in pngs:
        assert (tmp_path / 'figures' / name).read_bytes().startswith(b'\x89PNG')
    page = (tmp_path / 'report.html').read_text()
    assert page.count('data:image/png;base64,') == 3 and '<table>' in page

    status, out, _ = run(capsys, bag, '--json')
    assert status == 0
    segments = json.loads(out)['segments']
    assert [s['mean_thrust'] for s in segments] == pytest.approx([1.5, 1.0], rel=1e-12)
    assert segments[1]['t_start'] == pytest.approx(6.005)


def test_installed_executable(bag):
    # Generous: on a fresh clone under load this process may compile the model's kernels.
    done = subprocess.run([executable('analyze'), str(bag), '--json'], capture_output=True,
                          text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert len(json.loads(done.stdout)['segments']) == 2


def empty_bag(path):
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=STORE)
        writer.add_connection('/flapper_sim/thrust', 'geometry_msgs/msg/WrenchStamped',
                              typestore=STORE)
    return path


def truncated_bag(path, source):
    shutil.copytree(source, path)
    mcap = next(path.glob('*.mcap'))
    size = mcap.stat().st_size
    with open(mcap, 'r+b') as handle:
        handle.truncate(size * 6 // 10)
    return path


def theta_only_bag(path):
    messages = ((t, ns, m) for t, ns, m in run_messages(RUN[:1]) if t == '/joint_states')
    return write_bag(path, messages)


@pytest.mark.parametrize('make, message', [
    (lambda tmp, bag: tmp / 'nowhere', 'nowhere does not exist'),
    (lambda tmp, bag: empty_bag(tmp / 'empty'), 'holds no messages on /joint_states, '
                                                '/flapper_sim/thrust'),
    (lambda tmp, bag: truncated_bag(tmp / 'cut', bag), 'is truncated or was not closed'),
    (lambda tmp, bag: theta_only_bag(tmp / 'theta'), 'lacks /flapper_sim/mean_thrust'),
])
def test_bad_bag_writes_nothing(bag, tmp_path, capsys, make, message):
    bad = make(tmp_path, bag)
    out_dir = tmp_path / 'out'
    out_dir.mkdir()
    status, out, err = run(capsys, bad, '--json', out_dir / 'a.json', '--csv',
                           out_dir / 'a.csv', '--plot', out_dir / 'plots', '--report',
                           out_dir / 'r.html')
    assert status == 1
    assert message in err and err.startswith('flapper analyze: error: ')
    assert out == '' and list(out_dir.iterdir()) == []


def test_both_formats_on_stdout_is_a_usage_error(bag, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(bag), '--csv', '--json'])
    assert exit_info.value.code == 2
