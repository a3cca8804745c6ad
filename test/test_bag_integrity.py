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
Bags that report their own damage: torn chunks salvaged, flipped bits caught, every reader.

Bags are written with our writer (chunk CRCs set, as libmcap's default does) from the
synthetic runs of ``synthetic_bags``, whose period means are known exactly; damage is done
to the bytes on disk, and every front end must notice it.
"""

from __future__ import annotations

import json
from pathlib import Path
import shutil
import struct
import time

from bag_readers import readers_agree
from flapper_ros.analysis.errors import AnalysisError
from flapper_ros.analysis.periods import analyze
from flapper_ros.bag import BagWriter, TopicInfo
from flapper_ros.bag.format import PARAMETERS_RECORD
from flapper_ros.bag.reader import _message_index, BadChunk, read_messages
from flapper_ros.bag.repair import repair_bag
from flapper_ros.bag.scan import scan_file
from flapper_ros.cli.analyze import main as analyze_main
from flapper_ros.cli.bag import main as bag_main
from mcap.reader import make_reader
import pytest
from synthetic_bags import EPOCH, parameter_event, run_messages, STORE, Stretch
import yaml

TYPES = {'/joint_states': 'sensor_msgs/msg/JointState',
         '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
         '/flapper_sim/parameters': 'rcl_interfaces/msg/ParameterEvent'}
RUN = [Stretch(1.0, 8, 1.5), Stretch(1.0, 8, 1.0, {'stiffness': 0.52})]


def write(path: Path, messages, *, chunk_size: int = 64 * 1024, compression: str = '',
          snapshot: tuple[int, dict] | None = None) -> Path:
    """Write ``(topic, stamp ns, message)`` with our writer; received at EPOCH + stamp."""
    with BagWriter(path, chunk_size=chunk_size, compression=compression) as bag:
        if snapshot is not None:
            when, values = snapshot
            bag.add_metadata(PARAMETERS_RECORD, {
                'node': '/flapper_sim', 'time_ns': str(when), 'params_file': yaml.safe_dump(
                    {'/flapper_sim': {'ros__parameters': values}})})
        for topic, ns, message in messages:
            kind = TYPES.get(topic, 'geometry_msgs/msg/WrenchStamped')
            bag.add_topic(TopicInfo(topic, kind))
            bag.write(topic, bytes(STORE.serialize_cdr(message, kind)), EPOCH + ns, EPOCH + ns)
    return path


def payload_offset(file: Path, topic: str, index: int) -> int:
    """Return the file offset of message ``index`` of ``topic``'s payload (uncompressed)."""
    with open(file, 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        channel = next(i for i, c in summary.channels.items() if c.topic == topic)
        seen = 0
        for chunk in summary.chunk_indexes:
            if channel not in chunk.message_index_offsets:
                continue
            handle.seek(chunk.message_index_offsets[channel] + 9 + 2 + 4)
            entries = []
            while True:
                entry = handle.read(16)
                if len(entry) < 16:
                    break
                entries.append(struct.unpack('<QQ', entry))
                if len(entries) == 1:
                    handle.seek(chunk.message_index_offsets[channel] + 9 + 2)
                    size, = struct.unpack('<I', handle.read(4))
                    count = size // 16
                    handle.seek(chunk.message_index_offsets[channel] + 9 + 6 + 16)
                if len(entries) == count:
                    break
            if seen + len(entries) > index:
                _, offset = entries[index - seen]
                records = chunk.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + 8
                return records + offset + 9 + 2 + 4 + 8 + 8 + 4 + 8
            seen += len(entries)
    raise AssertionError(f'no message {index} on {topic}')


def flip_bit(file: Path, offset: int) -> None:
    with open(file, 'r+b') as handle:
        handle.seek(offset)
        byte = handle.read(1)[0]
        handle.seek(offset)
        handle.write(bytes([byte ^ 0x10]))


@pytest.fixture
def bag(tmp_path):
    return write(tmp_path / 'run', run_messages(RUN))


def test_a_flipped_bit_is_reported_by_every_front_end(bag, tmp_path, capsys):
    good = analyze(bag)
    file = bag / 'run_0.mcap'
    flip_bit(file, payload_offset(file, '/flapper_sim/mean_thrust', 5))
    with pytest.raises(AnalysisError, match=r'run_0.mcap: the chunk at byte \d+ holding \d+ '
                                            r'messages received from [\d.]+ to [\d.]+ s .* is '
                                            'corrupt: CRC'):
        analyze(bag)
    assert analyze_main([str(bag)]) == 1
    err = capsys.readouterr().err
    assert 'is corrupt: CRC' in err and '--skip-bad-chunks' in err
    # Told to, it analyses the rest, and says what that cost.
    skipped = analyze(bag, skip_bad_chunks=True)
    assert skipped.skipped_messages > 0 and len(skipped.skipped) == 1
    assert any('skipped a corrupt chunk' in w for w in skipped.warnings)
    assert len(skipped.periods) < len(good.periods)
    assert json.loads(skipped.to_json())['skipped_messages'] == skipped.skipped_messages
    assert analyze_main([str(bag), '--skip-bad-chunks']) == 0
    assert 'warning: skipped a corrupt chunk' in capsys.readouterr().err
    # bag info checks every chunk.
    assert bag_main(['info', str(bag)]) == 1
    assert 'is corrupt: CRC' in capsys.readouterr().err
    with pytest.raises(BadChunk):
        list(read_messages(bag, decode=False))


def test_info_on_an_unfinished_or_empty_file_says_so(tmp_path, bag, capsys):
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    assert bag_main(['info', str(empty)]) == 1
    assert 'empty.mcap is empty' in capsys.readouterr().err
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes((bag / 'run_0.mcap').read_bytes()[:-200])
    assert bag_main(['info', str(cut)]) == 1
    assert 'cut.mcap is unfinished' in capsys.readouterr().err
    assert bag_main(['info', str(bag)]) == 0


@pytest.mark.parametrize('compression', ['', 'zstd'])
def test_a_torn_chunk_is_salvaged_and_the_original_kept(tmp_path, compression, capsys):
    # One big chunk that the writer never finished: cut it in the middle.
    whole = write(tmp_path / 'whole', run_messages(RUN), chunk_size=10**8,
                  compression=compression)
    sent = [m.data for m in read_messages(whole, decode=False)]
    data = (whole / 'whole_0.mcap').read_bytes()
    with open(whole / 'whole_0.mcap', 'rb') as handle:
        (chunk,) = make_reader(handle).get_summary().chunk_indexes
    cut = chunk.chunk_start_offset + chunk.chunk_length // 2
    bag = tmp_path / 'torn'
    bag.mkdir()
    (bag / 'torn_0.mcap').write_bytes(data[:cut])
    # --check reports and changes nothing.
    assert bag_main(['repair', '--check', str(bag)]) == 1
    report = capsys.readouterr().out
    assert 'unfinished; a repair keeps' in report
    assert (bag / 'torn_0.mcap').read_bytes() == data[:cut]
    assert not (bag / 'metadata.yaml').exists()
    assert bag_main(['repair', str(bag)]) == 0
    assert (bag / 'torn_0.mcap.orig').read_bytes() == data[:cut]
    kept = [m.data for m in read_messages(bag, decode=False)]
    assert kept == sent[:len(kept)]
    if compression == '':
        # Every message whose record lies wholly before the cut: none is lost.
        assert len(kept) == len(whole_records_before(whole / 'whole_0.mcap', chunk, cut))
        assert len(kept) > len(sent) // 3
        assert scan_file(bag / 'torn_0.mcap').message_count == len(kept)
    assert readers_agree(bag) == _counts(kept, bag)
    # A second repair finds it complete; --in-place keeps no copy.
    again = tmp_path / 'again'
    again.mkdir()
    (again / 'again_0.mcap').write_bytes(data[:cut])
    repair_bag(again, in_place=True)
    assert not (again / 'again_0.mcap.orig').exists()
    assert [m.data for m in read_messages(again, decode=False)] == kept


def whole_records_before(file: Path, chunk, cut: int) -> list[int]:
    """Return the end offsets of the chunk's message records that end at or before ``cut``."""
    records = chunk.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + 8
    ends = []
    with open(file, 'rb') as handle:
        size = handle.seek(0, 2)
        for channel, offset in chunk.message_index_offsets.items():
            for _, position in _message_index(handle, offset, channel, size):
                handle.seek(records + position)
                _, length = struct.unpack('<BQ', handle.read(9))
                ends.append(records + position + 9 + length)
    return [end for end in ends if end <= cut]


def _counts(kept, bag) -> dict[str, int]:
    counts: dict[str, int] = {}
    for message in read_messages(bag, decode=False):
        counts[message.topic] = counts.get(message.topic, 0) + 1
    assert sum(counts.values()) == len(kept)
    return counts


def test_chunks_are_written_after_the_interval(tmp_path):
    bag = BagWriter(tmp_path / 'timed', chunk_interval=0.05)
    bag.create()
    bag.add_topic(TopicInfo('/clock', 'rosgraph_msgs/msg/Clock'))
    file = tmp_path / 'timed' / 'timed_0.mcap'
    payload = b'\x00\x01\x00\x00' + bytes(8)
    bag.write('/clock', payload, EPOCH)
    size = file.stat().st_size
    bag.flush_due()
    # Still in memory: the interval has not passed (nothing is written early).
    assert file.stat().st_size == size
    deadline = time.monotonic() + 0.05
    while time.monotonic() <= deadline:
        time.sleep(0.01)
    bag.flush_due()
    # The chunk is on disk now: a copy of the unfinished file repairs to one message.
    copy = tmp_path / 'copy'
    copy.mkdir()
    shutil.copy(file, copy / 'copy_0.mcap')
    assert repair_bag(copy, in_place=True).message_count == 1
    bag.close()


def test_a_jump_with_no_parameter_change_is_split_and_warned(tmp_path):
    run = [Stretch(1.0, 8, 1.5), Stretch(1.0, 8, 1.2)]
    analysis = analyze(write(tmp_path / 'jump', run_messages(run)))
    first, second = analysis.segments
    assert first.mean_thrust == pytest.approx(1.5, rel=1e-9)
    assert second.mean_thrust == pytest.approx(1.2, rel=1e-9)
    assert second.t_start == pytest.approx(8.0) and second.parameters == first.parameters
    assert 'no parameter change behind it' in second.warnings[0]
    assert any('no parameter change' in w for w in json.loads(analysis.to_json())['warnings'])
    assert 'warning: segment 1: the steady period mean changed' in analysis.table()


def test_a_transient_longer_than_the_models_is_warned(tmp_path):
    run = [Stretch(1.0, 40, 1.5, transient=0.5, decay=4.0)]
    analysis = analyze(write(tmp_path / 'slow', run_messages(run)))
    (segment,) = analysis.segments
    assert segment.transient > 10
    assert any('longer than the model needs from rest' in w for w in segment.warnings)


def test_a_snapshot_taken_after_a_change_does_not_relabel_the_run(tmp_path):
    # The recorder's snapshot arrived after stiffness went from 0.26 to 0.52 at t = 8 s; it
    # holds 0.52, which must not be taken for the first segment's value.
    snapshot = (EPOCH + 9_500_000_000, {'stiffness': 0.52, 'medium': 'granular'})
    bag = write(tmp_path / 'late', run_messages(RUN), snapshot=snapshot)
    analysis = analyze(bag)
    assert analysis.parameters_source == 'recorded in the bag by the recorder'
    first, second = analysis.segments
    assert first.parameters['stiffness'] == 0.26 and second.parameters['stiffness'] == 0.52
    assert first.t_end == second.t_start == pytest.approx(8.0, abs=0.011)
    # A snapshot from before the change is the start, as before.
    early = write(tmp_path / 'early', run_messages(RUN),
                  snapshot=(EPOCH + 1, {'stiffness': 0.26}))
    assert [s.parameters['stiffness'] for s in analyze(early).segments] == [0.26, 0.52]


def test_parameters_topic_takes_precedence(tmp_path):
    # ~/parameters says stiffness 0.4 from t = 0 and 0.6 from t = 4 s; /parameter_events
    # (and its change at 8 s) are not what the simulator ran with here.
    messages = list(run_messages(RUN))
    for stamp, value in ((0, 0.4), (4_000_000_000, 0.6)):
        event = parameter_event(stamp, '/flapper_sim', new={'stiffness': value})
        messages.append(('/flapper_sim/parameters', stamp, event))
    messages.sort(key=lambda m: m[1])
    analysis = analyze(write(tmp_path / 'both', iter(messages)))
    assert analysis.parameters_source.startswith("the simulator's /flapper_sim/parameters")
    assert [s.parameters['stiffness'] for s in analysis.segments][:2] == [0.4, 0.6]
    assert analysis.segments[1].t_start == 4.0


def test_the_first_parameters_label_the_start_also_when_received_after_data(tmp_path):
    # A recorder that matched the sim late gets the history of its topics in no set order:
    # here ~/parameters, stamped 0 (stiffness 0.4), arrives after 1.5 s of data.
    messages = list(run_messages(RUN[:1]))
    event = parameter_event(0, '/flapper_sim', new={'stiffness': 0.4})
    messages.append(('/flapper_sim/parameters', 1_500_000_000, event))
    messages.sort(key=lambda m: m[1])
    (segment,) = analyze(write(tmp_path / 'late', iter(messages))).segments
    assert segment.t_start == 0.0 and segment.parameters['stiffness'] == 0.4
    assert segment.mean_thrust == pytest.approx(1.5, rel=1e-9)


def test_replay_stops_at_a_corrupt_chunk_and_names_it(bag, spawn):
    file = bag / 'run_0.mcap'
    flip_bit(file, payload_offset(file, '/joint_states', 900))
    replay = spawn('replay', str(bag), '--rate', '100')
    assert replay.wait(timeout=120) == 1
    log = replay.log_path.read_text()
    assert 'run_0.mcap: the chunk at byte' in log and 'is corrupt: CRC' in log
    assert 'Traceback' not in log
    # Said once, as the one-line error every bag tool gives, after the summary line.
    errors = [line for line in log.splitlines() if 'is corrupt' in line]
    assert len(errors) == 1 and errors[0].startswith('replay: error: '), log
