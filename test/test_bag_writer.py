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
The bag layer on its own (no ROS processes): schemas, metadata, splits, repair, full disk.

Payloads are CDR made by rosbags' serializer, so these tests need no rclpy; the recorder
tests check the same things on bytes taken off the wire.
"""

from __future__ import annotations

from pathlib import Path
import resource
import shutil
import subprocess
import sys
import textwrap

from bag_readers import readers_agree
from flapper_ros.bag import BagError, BagWriter, TopicInfo
from flapper_ros.bag.definitions import message_definition
from flapper_ros.bag.format import (dump_qos_profiles, load_qos_profiles, qos_profile,
                                    read_metadata_yaml)
from flapper_ros.bag.reader import read_messages
from flapper_ros.bag.repair import repair_bag
from flapper_ros.bag.scan import scan_file
from flapper_ros.cli.bag import main as bag_main
from mcap.reader import make_reader
import numpy as np
import pytest
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml

JAZZY = get_typestore(Stores.ROS2_JAZZY)
JOINT = 'sensor_msgs/msg/JointState'
WRENCH = 'geometry_msgs/msg/WrenchStamped'
TYPES = (JOINT, WRENCH, 'rosgraph_msgs/msg/Clock', 'diagnostic_msgs/msg/DiagnosticArray',
         'rcl_interfaces/msg/ParameterEvent', 'rcl_interfaces/msg/Log')
SHARE = Path(sys.prefix) / 'share'


def joint_state(i: int, joints: int = 1) -> bytes:
    cls = JAZZY.types[JOINT]
    header = JAZZY.types['std_msgs/msg/Header'](
        stamp=JAZZY.types['builtin_interfaces/msg/Time'](sec=i, nanosec=0), frame_id='')
    msg = cls(header=header, name=[f'j{k}' for k in range(joints)],
              position=np.full(joints, 0.1 * i), velocity=np.ones(joints),
              effort=np.zeros(0))
    return bytes(JAZZY.serialize_cdr(msg, JOINT))


def topic(name: str = '/joint_states', msgtype: str = JOINT) -> TopicInfo:
    return TopicInfo(name=name, msgtype=msgtype, offered_qos_profiles=[qos_profile()],
                     type_description_hash=JAZZY.hash_rihs01(msgtype))


def write_bag(path: Path, count: int, *, joints: int = 1, step_ns: int = 1_000_000,
              **options) -> list[bytes]:
    payloads = [joint_state(i, joints) for i in range(count)]
    with BagWriter(path, **options) as bag:
        bag.add_topic(topic())
        bag.add_topic(topic('/unused', WRENCH))
        for i, data in enumerate(payloads):
            bag.write('/joint_states', data, 1_000_000_000 + i * step_ns, 999_000_000 + i)
    return payloads


@pytest.mark.parametrize('msgtype', TYPES)
def test_schema_is_the_installed_msg_with_every_dependency(msgtype):
    encoding, text = message_definition(msgtype)
    package, _, name = msgtype.split('/')
    assert encoding == 'ros2msg'
    assert text.startswith((SHARE / package / 'msg' / f'{name}.msg').read_text())
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, msgtype))
    # The text alone gives the type whose hash rosbags' own Jazzy store has.
    assert store.hash_rihs01(msgtype) == JAZZY.hash_rihs01(msgtype)


def test_schema_sections_are_rosbag2s():
    _, text = message_definition(WRENCH)
    sections = text.split('\n' + '=' * 80 + '\n')
    # Depth first, children in sorted order, spelled as written, Time included.
    assert [s.split('\n', 1)[0] for s in sections[1:]] == [
        'MSG: geometry_msgs/Wrench', 'MSG: geometry_msgs/Vector3', 'MSG: std_msgs/Header',
        'MSG: builtin_interfaces/Time']
    assert sections[3].split('\n', 1)[1] == (SHARE / 'std_msgs/msg/Header.msg').read_text()


def test_unknown_types_get_rosbag2s_empty_definitions():
    assert message_definition('no_such_pkg/msg/Thing') == ('', '')
    assert message_definition('not a type') == ('unknown', '')


def test_qos_yaml_is_v9_and_rosbags_reads_it():
    profiles = [qos_profile(), qos_profile(history='keep_last', depth=10,
                                           durability='transient_local',
                                           lifespan_ns=10_000_000_000)]
    text = dump_qos_profiles(profiles)
    assert text.startswith('- history: unknown\n  depth: 0\n  reliability: reliable\n')
    assert not text.endswith('\n')
    assert load_qos_profiles(text) == profiles
    parsed = parse_qos(text)
    assert parsed[1].durability.name == 'TRANSIENT_LOCAL'
    assert (parsed[1].lifespan.sec, parsed[1].lifespan.nsec) == (10, 0)
    assert (parsed[0].deadline.sec, parsed[0].deadline.nsec) == (9223372036, 854775807)
    assert dump_qos_profiles([]) == '[]'


def test_a_bag_every_reader_opens(tmp_path):
    bag = tmp_path / 'run'
    payloads = write_bag(bag, 500)
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'run_0.mcap']
    assert readers_agree(bag) == {'/joint_states': 500}
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['starting_time'] == {'nanoseconds_since_epoch': 1_000_000_000}
    assert info['duration'] == {'nanoseconds': 499 * 1_000_000}
    unused = info['topics_with_message_count'][1]
    assert unused['message_count'] == 0 and unused['topic_metadata']['name'] == '/unused'
    with open(bag / 'run_0.mcap', 'rb') as handle:
        reader = make_reader(handle)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        records = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        messages = list(reader.iter_messages())
    assert {s.name: s.encoding for s in summary.schemas.values()} == {JOINT: 'ros2msg',
                                                                      WRENCH: 'ros2msg'}
    channel = next(c for c in summary.channels.values() if c.topic == '/joint_states')
    assert channel.message_encoding == 'cdr'
    assert channel.metadata['topic_type_hash'] == JAZZY.hash_rihs01(JOINT)
    assert load_qos_profiles(channel.metadata['offered_qos_profiles']) == [qos_profile()]
    # rosbag2 writes its metadata on open and on close; the last one has the counts.
    assert len(records) == 2
    last = yaml.safe_load(records[-1].metadata['serialized_metadata'])
    assert last['message_count'] == 500 and last['version'] == 9
    assert [m.data for _, _, m in messages] == payloads
    assert [(m.log_time, m.publish_time, m.sequence) for _, _, m in messages][:2] == [
        (1_000_000_000, 999_000_000, 0), (1_001_000_000, 999_000_001, 0)]
    decoded = [m.message for m in read_messages(bag)]
    assert [m.header.stamp.sec for m in decoded] == list(range(500))


def test_split_by_size_with_zstd(tmp_path):
    bag = tmp_path / 'split'
    limit = 120_000
    payloads = write_bag(bag, 9000, joints=8, compression='zstd', max_bag_size=limit)
    metadata = read_metadata_yaml(bag)
    files = [bag / f.path for f in metadata.files]
    assert [f.name for f in files] == [f'split_{i}.mcap' for i in range(len(files))]
    assert len(files) >= 3
    # A file ends before it would exceed the limit (near it, the open chunk is written out
    # and measured instead of estimated from the last compression ratio), and no file is
    # left far below it but the last.
    sizes = [f.stat().st_size for f in files]
    assert max(sizes) <= limit and min(sizes[:-1]) > 0.9 * limit, sizes
    assert sum(f.message_count for f in metadata.files) == 9000
    assert readers_agree(bag) == {'/joint_states': 9000}
    chunks = []
    for file in files:
        with open(file, 'rb') as handle:
            chunks += make_reader(handle).get_summary().chunk_indexes
    assert {c.compression for c in chunks} == {'zstd'}
    assert [m.data for m in read_messages(bag, decode=False)] == payloads


def rosbag2_record_sizes(files: list[Path]) -> list[int]:
    """Return the size of each file's last rosbag2 record's text."""
    sizes = []
    for file in files:
        with open(file, 'rb') as handle:
            records = [m for m in make_reader(handle).iter_metadata() if m.name == 'rosbag2']
        sizes.append(len(records[-1].metadata['serialized_metadata']))
    return sizes


def test_many_small_splits_stay_under_the_limit(tmp_path):
    # Each file's rosbag2 record listed every earlier file: ~375 bytes more per split, until
    # the record alone outgrew the limit and every message started a new, oversized file.
    bag = tmp_path / 'small'
    limit = 20_000
    write_bag(bag, 16000, compression='zstd', max_bag_size=limit)
    files = [bag / f.path for f in read_metadata_yaml(bag).files]
    sizes = [f.stat().st_size for f in files]
    assert len(files) >= 40 and max(sizes) <= limit, sizes
    # Files hold many messages each, to the end, and their records do not grow.
    assert min(f.message_count for f in read_metadata_yaml(bag).files[:-1]) > 100
    records = rosbag2_record_sizes(files)
    assert max(records) - min(records) < 100, records
    assert readers_agree(bag) == {'/joint_states': 16000}


def test_custom_data_changed_mid_file_is_counted_against_the_limit(tmp_path):
    # The closing rosbag2 record holds custom_data: set after the record was measured (the
    # recorder's parameter snapshot), it made the file close over the limit.
    bag = tmp_path / 'custom'
    limit = 60_000
    payloads = [joint_state(i, 8) for i in range(3000)]
    with BagWriter(bag, compression='zstd', max_bag_size=limit) as writer:
        writer.add_topic(topic())
        for i, data in enumerate(payloads):
            if i % 500 == 250:
                writer.custom_data[f'note_{i}'] = 'x' * 3000
            writer.write('/joint_states', data, 1_000_000_000 + i, 999_000_000 + i)
    files = [bag / f.path for f in read_metadata_yaml(bag).files]
    sizes = [f.stat().st_size for f in files]
    assert len(files) >= 3 and max(sizes) <= limit, sizes
    assert [m.data for m in read_messages(bag, decode=False)] == payloads


def test_data_that_compresses_worse_than_before_stays_under_the_limit(tmp_path):
    # The open chunk's size was guessed from the last chunk's compression ratio: data that
    # compresses worse than what came before (or a small last chunk) closed files over it.
    bag = tmp_path / 'mixed'
    limit = 100_000
    rng = np.random.default_rng(7)
    payloads = [bytes(2000) if i % 400 < 300 else rng.bytes(2000) for i in range(2000)]
    with BagWriter(bag, compression='zstd', max_bag_size=limit) as writer:
        writer.add_topic(topic('/data', 'std_msgs/msg/ByteMultiArray'))
        for i, data in enumerate(payloads):
            writer.write('/data', data, 1_000_000_000 + i, 999_000_000 + i)
    files = [bag / f.path for f in read_metadata_yaml(bag).files]
    sizes = [f.stat().st_size for f in files]
    assert len(files) >= 5 and max(sizes) <= limit, sizes
    assert [m.data for m in read_messages(bag, decode=False)] == payloads


def test_a_size_limit_below_one_files_fixed_part_is_refused():
    with pytest.raises(ValueError, match='max_bag_size must be 0 .never. or at least'):
        BagWriter('x', max_bag_size=1000)


def test_split_by_duration(tmp_path):
    bag = tmp_path / 'timed'
    write_bag(bag, 1000, step_ns=10_000_000, max_bag_duration=2.0)
    metadata = read_metadata_yaml(bag)
    # 10 s of messages, a new file after 2 s: files of 201, 201, ... messages.
    assert [f.message_count for f in metadata.files] == [201, 201, 201, 201, 196]
    assert all(f.duration <= 2_000_000_000 for f in metadata.files)
    assert readers_agree(bag) == {'/joint_states': 1000}


def test_refuses_to_overwrite(tmp_path):
    bag = tmp_path / 'taken'
    bag.mkdir()
    (bag / 'precious.txt').write_text('keep me')
    with pytest.raises(BagError, match='is a directory that is not a bag; refusing to record '
                                       'into it'):
        BagWriter(bag).create()
    assert [p.name for p in bag.iterdir()] == ['precious.txt']
    (bag / 'taken_0.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='already exists; refusing to overwrite'):
        BagWriter(bag).create()


def test_unwritable_directory_is_a_clear_error(tmp_path):
    (tmp_path / 'file').write_text('')
    with pytest.raises(BagError, match=r'cannot create bag directory .*file/bag: .*file is '
                                       'not a directory'):
        BagWriter(tmp_path / 'file' / 'bag').create()
    with pytest.raises(BagError, match=r'cannot create bag directory .*file/sub/bag: .*file '
                                       'is not a directory'):
        BagWriter(tmp_path / 'file' / 'sub' / 'bag').create()
    with pytest.raises(BagError, match=r'cannot create bag directory .*missing/bag: its parent '
                                       'directory .*missing does not exist'):
        BagWriter(tmp_path / 'missing' / 'bag').create()
    assert not (tmp_path / 'missing').exists()


def test_options_are_checked():
    with pytest.raises(ValueError, match='compression must be one of'):
        BagWriter('x', compression='gzip')
    with pytest.raises(ValueError, match='max_bag_size must be >= 0'):
        BagWriter('x', max_bag_size=-1)


def test_repair_after_the_writer_died_anywhere(tmp_path):
    source = tmp_path / 'whole'
    payloads = write_bag(source, 4000, chunk_size=16 * 1024)
    data = (source / 'whole_0.mcap').read_bytes()
    with open(source / 'whole_0.mcap', 'rb') as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[5]
    chunk_end = chunk.chunk_start_offset + chunk.chunk_length
    kept_before = 0
    # Nothing, a torn header, a torn chunk, a chunk without (or with half) its message
    # indexes, a torn summary, a torn footer, the whole file.
    for cut in sorted([0, 7, 30, 2000, len(data) // 4, chunk_end, chunk_end + 20,
                       chunk_end + chunk.message_index_length, len(data) // 2,
                       len(data) - 1000, len(data) - 40, len(data)]):
        bag = tmp_path / f'cut{cut}'
        bag.mkdir()
        (bag / f'cut{cut}_0.mcap').write_bytes(data[:cut])
        metadata = repair_bag(bag)
        assert scan_file(bag / f'cut{cut}_0.mcap').complete
        kept = [m.data for m in read_messages(bag, decode=False)]
        # What survives is a prefix of what was written, growing with the cut.
        assert kept == payloads[:len(kept)] and len(kept) >= kept_before
        kept_before = len(kept)
        assert metadata.message_count == len(kept)
        if kept:
            assert readers_agree(bag) == {'/joint_states': len(kept)}
    assert kept_before == 4000


def test_bag_cli_info_and_repair(tmp_path, capsys):
    bag = tmp_path / 'cli'
    write_bag(bag, 100)
    (bag / 'metadata.yaml').unlink()
    with open(bag / 'cli_0.mcap', 'r+b') as handle:
        handle.truncate(handle.seek(0, 2) - 100)
    assert bag_main(['info', str(bag)]) == 1
    assert 'metadata.yaml does not exist' in capsys.readouterr().err
    assert bag_main(['repair', str(bag)]) == 0
    assert 'repaired' in capsys.readouterr().out
    assert bag_main(['info', str(bag)]) == 0
    out = capsys.readouterr().out
    assert 'Messages:          100' in out
    assert 'Topic: /joint_states | Type: sensor_msgs/msg/JointState | Count: 100' in out
    assert bag_main(['info', str(bag / 'cli_0.mcap')]) == 0
    assert 'Messages:          100' in capsys.readouterr().out


# Bytes a chunk costs besides its message records (MCAP spec, one channel, uncompressed):
# the Chunk record's opcode, length, times, sizes, CRC, compression string and records length
# (9 + 8 + 8 + 8 + 4 + 4 + 8), its MessageIndex record's opcode, length, channel and array
# length (9 + 2 + 4), and its ChunkIndex in the summary (9 + 8 * 4 + 4 + 10 + 8 + 4 + 8 + 8).
CHUNK_OVERHEAD = 49 + 15 + 83
# A Message record (opcode, length, channel, sequence, two times: 31 bytes) and its entry in
# the MessageIndex (16 bytes), besides the payload.
MESSAGE_OVERHEAD = 31 + 16


@pytest.mark.parametrize('compression', ['', 'zstd'])
def test_full_disk_keeps_every_message_that_fits(tmp_path, compression):
    """A file size limit (what a full disk looks like to write()) mid-recording."""
    limit = 300_000
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_bag_writer import joint_state, topic
        from flapper_ros.bag import BagError, BagWriter
        bag = BagWriter({str(tmp_path / 'full')!r}, chunk_size=32 * 1024,
                        compression={compression!r})
        bag.create()
        bag.add_topic(topic())
        data = joint_state(1, joints=8)
        try:
            for i in range(100000):
                bag.write('/joint_states', data, 10**9 + i, 0)
        except BagError as err:
            print('write:', err)
        try:
            bag.close()
        except BagError as err:
            print('close:', err)
    """)

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            preexec_fn=limit_file_size, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'write: cannot write bag file' in result.stdout
    assert 'File too large' in result.stdout
    assert 'close: writing bag' in result.stdout and 'in a valid bag' in result.stdout
    bag = tmp_path / 'full'
    file = bag / 'full_0.mcap'
    assert file.stat().st_size <= limit
    kept = readers_agree(bag)['/joint_states']
    assert repair_bag(bag).message_count == kept  # complete: repair has nothing to do
    data = joint_state(1, joints=8)
    assert [m.data for m in read_messages(bag, decode=False)] == [data] * kept
    assert [m.log_time for m in read_messages(bag, decode=False)] == [
        10**9 + i for i in range(kept)]
    if compression:
        # Compressed sizes are not known beforehand: what is left is less than a chunk of
        # one message (at worst uncompressed, plus a zstd frame's header) needs.
        assert limit - file.stat().st_size < MESSAGE_OVERHEAD + len(data) + CHUNK_OVERHEAD + 64
        return
    # What fits, counted from sizes alone: a one-message bag gives the fixed part (header,
    # metadata, schema, channel, summary, footer) once its message and its chunk are taken
    # off; every further message costs its record and index entry, every further chunk
    # CHUNK_OVERHEAD, and the rosbag2 records' counts and times grow by a few digits.
    with BagWriter(tmp_path / 'one', chunk_size=32 * 1024) as one:
        one.add_topic(topic())
        one.write('/joint_states', data, 10**9, 0)
    fixed = (tmp_path / 'one' / 'one_0.mcap').stat().st_size
    message = MESSAGE_OVERHEAD + len(data)
    fixed -= message + CHUNK_OVERHEAD
    with open(file, 'rb') as handle:
        chunks = make_reader(handle).get_summary().statistics.chunk_count
    digits = 64
    # At most: all of it in one chunk.  At least: all that fits with the chunks it has and
    # one more (the single-message chunk that no longer fit).
    most = (limit - fixed - CHUNK_OVERHEAD) // message
    least = (limit - fixed - digits - (chunks + 1) * CHUNK_OVERHEAD) // message
    print(f'kept {kept} of at most {most}, at least {least}, in {chunks} chunks')
    assert least <= kept <= most
    shutil.rmtree(bag)
