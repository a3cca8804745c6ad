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
The ``recorder`` executable as ``ros2 run`` starts it, recording real DDS traffic.

A publisher process (``topic_publisher.py``, or the ``sim`` node) sends a known number of
messages; an independent subscriber in this process takes the same topics serialized.  The
recorder's own counts (from its log), the bag as mcap, rosbags' ``Reader`` and ``AnyReader``
and our reader see it, and the independent subscriber must all agree, payloads byte for byte.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import resource
import signal
import subprocess
import tempfile
import time

from bag_readers import readers_agree
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from executables import executable
from flapper_ros.bag.format import load_qos_profiles, read_metadata_yaml
from flapper_ros.bag.reader import read_messages, recorded_parameters
from flapper_ros.nodes.flow_control import parse_progress, PROGRESS_QOS, PROGRESS_TOPIC
from flapper_ros.nodes.recorder_options import MIN_BAG_SIZE
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from probes import log_match, logged_json, stop, wait_log, wait_recorded, WireProbe
import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

PUBLISHER = str(Path(__file__).with_name('topic_publisher.py'))
DATA_TOPICS = {'/joint_states': JointState, '/flapper_sim/thrust': WrenchStamped,
               '/flapper_sim/mean_thrust': WrenchStamped, '/clock': Clock,
               '/diagnostics': DiagnosticArray}
DEADLINE = 60.0


class RecorderProbe(WireProbe):
    """A wire probe that also hears which topics each recorder's subscriptions have matched."""

    def __init__(self, context) -> None:
        super().__init__(context, DATA_TOPICS, deadline=DEADLINE)
        self.matched: dict[str, set[str]] = {}
        self.node.create_subscription(DiagnosticStatus, PROGRESS_TOPIC, self._progress,
                                      PROGRESS_QOS)

    def _progress(self, message: DiagnosticStatus) -> None:
        self.matched[message.name] = set(parse_progress(message)[1])

    def readers_matched(self, recorders: int) -> bool:
        """Whether this probe's and ``recorders`` recorders' subscriptions all have a publisher."""
        mine = all(s.get_publisher_count() >= 1 for s in self.node.subscriptions
                   if s.topic_name in DATA_TOPICS)
        return mine and sum(set(DATA_TOPICS) <= t for t in self.matched.values()) >= recorders


PROBE = RecorderProbe


def publish(spawn, probe: RecorderProbe, *args: str, subscribers: int = 2):
    """Run the publisher to the end; return it and what it published (probe got all of it)."""
    # The publisher sees each subscription match before that subscription may see it: what
    # it sent in between is lost to it (5 of 1500 on /clock once, under load).  So it starts
    # only when every subscriber has matched it too: this probe and each recorder (progress).
    with tempfile.TemporaryDirectory(prefix='publisher-') as folder:
        go = Path(folder) / 'go'
        publisher = spawn('python', PUBLISHER, '--subscribers', str(subscribers), '--hold',
                          '--go', str(go), *args)
        wait_log(probe, publisher, r'(?m)^matched$')
        probe.spin_until(lambda: probe.readers_matched(subscribers - 1),
                         'every subscriber to match the publisher')
        go.touch()
        published = json.loads(wait_log(probe, publisher, r'published: (\{.*\})').group(1))
    if subscribers > 1:
        probe.spin_until(lambda: probe.counts == published, 'the probe to get everything')
    return publisher, published


def bag_payloads(bag: Path) -> dict[str, list[bytes]]:
    payloads: dict[str, list[bytes]] = {}
    for message in read_messages(bag, decode=False):
        payloads.setdefault(message.topic, []).append(message.data)
    return payloads


def check_complete(bag: Path, recorder, probe: WireProbe, published: dict[str, int]) -> None:
    """Check recorder, readers, probe and publisher agree, and payloads are wire bytes."""
    received = logged_json(recorder, 'received')
    assert set(logged_json(recorder, 'lost').values()) == {0}
    counts = readers_agree(bag)
    assert counts == {t: n for t, n in received.items() if n}
    assert {t: received[t] for t in published} == published == probe.counts
    payloads = bag_payloads(bag)
    for topic in published:
        assert payloads[topic] == probe.payloads[topic], topic


def test_records_every_message_byte_for_byte(spawn, probe, tmp_path):
    bag = tmp_path / 'run'
    before = time.time_ns()
    recorder = spawn('recorder', '-o', str(bag))
    publisher, published = publish(spawn, probe, '--rate', '500', '--count', '500')
    wait_log(probe, recorder, r'stored \d+ parameters of /flapper_sim')
    wait_recorded(probe, published)
    hashes = {t: str(probe.node.get_publishers_info_by_topic(t)[0].topic_type_hash)
              for t in DATA_TOPICS}
    assert stop(recorder) == 0
    after = time.time_ns()
    check_complete(bag, recorder, probe, published)

    metadata = read_metadata_yaml(bag)
    assert [f.path for f in metadata.files] == ['run_0.mcap']
    for info in metadata.topics:
        if info.name in DATA_TOPICS:
            assert info.type_description_hash == hashes[info.name]
            assert info.offered_qos_profiles[0]['reliability'] == 'reliable'
            assert info.offered_qos_profiles[0]['history'] == 'unknown'
    with open(bag / 'run_0.mcap', 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        messages = [(c.topic, m) for _, c, m in reader.iter_messages()]
    for channel in summary.channels.values():
        assert load_qos_profiles(channel.metadata['offered_qos_profiles']) == next(
            t.offered_qos_profiles for t in metadata.topics if t.name == channel.topic)
    # Log time is the receive time: after the send time, inside the test's window.
    for _, message in messages:
        assert before <= message.publish_time <= message.log_time <= after
    # Decoded with the bag's own schemas: the publisher's values come back.
    thrust = [m.message.wrench.force.x for m in read_messages(bag, ['/flapper_sim/thrust'])]
    assert thrust == [float(i) for i in range(500)]
    joint = next(read_messages(bag, ['/joint_states'])).message
    assert list(joint.name) == ['joint_0'] and len(joint.effort) == 0
    assert recorded_parameters(bag)['/flapper_sim'] == {
        'stiffness': 2.5, 'drive_frequency': 1.0, 'medium': 'granular',
        'use_sim_time': False, 'start_type_description_service': True}
    assert 'flapper_ros.parameters' in metadata.custom_data
    assert json.loads(metadata.custom_data['flapper_ros.received']) == logged_json(
        recorder, 'received')
    stop(publisher)


def record_split(spawn, probe: WireProbe, bag: Path, limit: int, count: int,
                 sig: int) -> list[Path]:
    """Record ``count`` ticks of 20 joints, zstd, split at ``limit`` bytes; return the files."""
    recorder = spawn('recorder', '-o', str(bag), '--compression', 'zstd', '-b', str(limit))
    publisher, published = publish(spawn, probe, '--rate', '1000', '--count', str(count),
                                   '--joints', '20')
    wait_recorded(probe, published)
    assert stop(recorder, sig) == 0
    check_complete(bag, recorder, probe, published)
    stop(publisher)
    files = [bag / f.path for f in read_metadata_yaml(bag).files]
    # Whenever the chunks are written (by size, by chunk_interval, under load or not).
    sizes = [f.stat().st_size for f in files]
    assert len(files) >= 3 and max(sizes) <= limit, sizes
    return files


def test_split_zstd_bag_and_sigterm(spawn, probe, tmp_path):
    for file in record_split(spawn, probe, tmp_path / 'packed', 100_000, 1500, signal.SIGTERM):
        with open(file, 'rb') as handle:
            chunks = make_reader(handle).get_summary().chunk_indexes
        assert {c.compression for c in chunks} <= {'zstd'}


def test_a_small_size_limit_splits_into_full_files_and_stops(spawn, probe, tmp_path):
    # Each file's rosbag2 record listed every earlier file and grew with each split, until it
    # alone outgrew the limit: then every message started a new file (over 500 files in 10
    # minutes, and the recorder, busy, did not stop on SIGINT).
    bag = tmp_path / 'small'
    record_split(spawn, probe, bag, MIN_BAG_SIZE, 1500, signal.SIGINT)
    # A file of these topics takes about 27 kB before its first message (schemas, records
    # twice); at the least limit every file but the last holds tens of messages (at 30 kB,
    # allowed before, a few: 518 files of 600 ticks under load, 300 s of splitting).
    counts = [f.message_count for f in read_metadata_yaml(bag).files]
    assert min(counts) >= 1 and min(counts[:-1]) >= 30, counts


def test_a_stop_with_a_backlog_records_everything_acknowledged(spawn, probe, tmp_path):
    # Stopped as soon as the publisher's last message is acknowledged, the recorder (slowed
    # by zstd and a split every few hundred messages) still has much of it queued: the drain
    # must take it all.  It stopped after three executor rounds that took nothing, with
    # messages still queued, and reported nothing lost.
    bag = tmp_path / 'backlog'
    recorder = spawn('recorder', '-o', str(bag), '--compression', 'zstd', '-b', '100000')
    publisher, published = publish(spawn, probe, '--rate', '20000', '--count', '1500',
                                   '--joints', '20')
    assert log_match(publisher, r'acked: true')
    assert stop(recorder) == 0
    check_complete(bag, recorder, probe, published)
    log = recorder.log_path.read_text()
    assert 'stopping anyway' not in log and 'Traceback' not in log
    stop(publisher)


def test_all_topics_split_by_duration_set_by_parameters(spawn, probe, tmp_path):
    # Options as ROS parameters; the publisher's topics appear after the recorder started.
    recorder = spawn('recorder', '--ros-args', '-p', 'all_topics:=true',
                     '-p', 'max_bag_duration:=0.3', '-p', f'output_dir:={tmp_path}',
                     '-p', 'name:=timed')
    wait_log(probe, recorder, r'recording /rosout')
    publisher, published = publish(spawn, probe, '--rate', '1000', '--count', '1000')
    wait_recorded(probe, published)
    assert stop(recorder) == 0
    bag = tmp_path / 'timed'
    check_complete(bag, recorder, probe, published)
    metadata = read_metadata_yaml(bag)
    # The publisher paces itself, so it takes at least 1 s: at least 3 files of <= 0.3 s.
    assert len(metadata.files) >= 3
    assert all(f.duration <= 300_000_000 for f in metadata.files)
    assert {'/rosout', '/parameter_events', *DATA_TOPICS} <= {t.name for t in metadata.topics}
    stop(publisher)


def test_sigkill_then_repair(spawn, probe, tmp_path):
    bag = tmp_path / 'killed'
    recorder = spawn('recorder', '-o', str(bag))
    publisher, published = publish(spawn, probe, '--rate', '1000', '--count', '2000',
                                   '--joints', '20')
    recorder.kill()
    recorder.wait(timeout=DEADLINE)
    assert not (bag / 'metadata.yaml').exists()
    flapper = executable('flapper')
    repair = subprocess.run([flapper, 'bag', 'repair', str(bag)], capture_output=True,
                            text=True, timeout=DEADLINE)
    assert repair.returncode == 0, repair.stderr
    counts = readers_agree(bag)
    # The chunks completed before the kill survive (over 1 MB was sent, in 768 KiB chunks).
    assert counts['/joint_states'] > 0
    for topic, payloads in bag_payloads(bag).items():
        if topic in DATA_TOPICS:
            assert payloads == probe.payloads[topic][:len(payloads)]
    info = subprocess.run([flapper, 'bag', 'info', str(bag)], capture_output=True, text=True,
                          timeout=DEADLINE)
    assert f'Messages:          {sum(counts.values())}' in info.stdout
    stop(publisher)


def test_losses_are_counted_and_reported(spawn, probe, tmp_path):
    # A queue of one message, taken every few ms from a 1 kHz stream: most are dropped.
    bag = tmp_path / 'lossy'
    recorder = spawn('recorder', '-o', str(bag), '--queue-depth', '1')
    publisher, published = publish(spawn, probe, '--rate', '1000', '--count', '1000',
                                   '--ack-timeout', str(DEADLINE))
    # Reliable delivery into a full queue is slow: wait until it has all been delivered or
    # given up (and so counted), or what is still on its way would be neither.
    assert log_match(publisher, 'acked: true')
    assert stop(recorder) == 0
    received, lost = logged_json(recorder, 'received'), logged_json(recorder, 'lost')
    assert readers_agree(bag) == {t: n for t, n in received.items() if n}
    # The publisher numbers its ticks (thrust force.x = tick, joint position = tick / 1000):
    # from the first message recorded on, every one is received or counted lost.  (Drops
    # before the first one received look like a later start, so they cannot be counted.)
    first = {
        '/flapper_sim/thrust': next(read_messages(bag, ['/flapper_sim/thrust'])).message
        .wrench.force.x,
        '/joint_states': next(read_messages(bag, ['/joint_states'])).message.position[0] * 1e3}
    for topic, tick in first.items():
        assert lost[topic] > 0
        assert received[topic] + lost[topic] == published[topic] - round(tick), topic
    assert re.search(r'messages lost on /joint_states', recorder.log_path.read_text())
    assert json.loads(read_metadata_yaml(bag).custom_data['flapper_ros.lost']) == lost
    stop(publisher)


def test_refuses_to_overwrite_a_bag(spawn, tmp_path):
    bag = tmp_path / 'taken'
    bag.mkdir()
    (bag / 'taken_0.mcap').write_bytes(b'not yours')
    recorder = spawn('recorder', '--ros-args', '-p', f'output_dir:={tmp_path}',
                     '-p', 'name:=taken')
    assert recorder.wait(timeout=DEADLINE) == 1
    assert 'already exists; refusing to overwrite it' in recorder.log_path.read_text()
    assert [p.name for p in bag.iterdir()] == ['taken_0.mcap']
    assert (bag / 'taken_0.mcap').read_bytes() == b'not yours'


def test_unwritable_directory_is_a_clear_error(spawn, tmp_path):
    (tmp_path / 'file').write_text('')
    recorder = spawn('recorder', '-o', str(tmp_path / 'file' / 'bag'))
    assert recorder.wait(timeout=DEADLINE) == 1
    assert re.search(r'cannot create bag directory .*/file/bag: .*/file is not a directory',
                     recorder.log_path.read_text())


def test_full_disk_gives_an_error_and_a_valid_bag(spawn, probe, tmp_path):
    limit = 1_500_000

    def limit_file_size():
        # What a full disk looks like to write(): the recorder's files cannot grow past this.
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    bag = tmp_path / 'full'
    recorder = spawn('recorder', '-o', str(bag), preexec_fn=limit_file_size)
    publisher, published = publish(spawn, probe, '--rate', '1000', '--count', '3000',
                                   '--joints', '20')
    assert recorder.wait(timeout=DEADLINE) == 1
    log = recorder.log_path.read_text()
    assert re.search(r'cannot write bag file .*/full_0.mcap: File too large; stopping', log)
    assert re.search(r'writing bag .* failed: File too large; kept \d+ messages in a valid bag',
                     log)
    counts = readers_agree(bag)
    received, lost = logged_json(recorder, 'received'), logged_json(recorder, 'lost')
    assert 0 < counts['/joint_states'] < published['/joint_states']
    assert all(received[t] == counts.get(t, 0) + lost[t] for t in received)
    assert sum(lost.values()) > 0
    stop(publisher)


def test_records_the_simulator(spawn, probe, tmp_path):
    sim = spawn('sim', '--paused', '--ros-args', '-p', 'publish_rate:=1000.0')
    bag = tmp_path / 'sim'
    recorder = spawn('recorder', '-o', str(bag))
    for topic in ('/joint_states', '/flapper_sim/thrust', '/flapper_sim/mean_thrust'):
        wait_log(probe, recorder, f'recording {topic} ')
    wait_log(probe, recorder, r'stored \d+ parameters of /flapper_sim')
    probe.spin_until(lambda: all(probe.node.count_publishers(t) for t in DATA_TOPICS),
                     'the probe to see the simulator')
    probe.spin_until(lambda: all(probe.node.count_subscribers(t) >= 2 for t in DATA_TOPICS),
                     'the probe to see the recorder')
    assert probe.pause(False).success
    probe.spin_until(lambda: probe.counts['/joint_states'] >= 1500, '1500 joint states')
    assert probe.pause(True).success
    # Paused: once the probe has had nothing new for a while, nothing is in flight.
    probe.quiet()
    wait_recorded(probe, {t: probe.sequences[t][-1] for t in DATA_TOPICS if probe.sequences[t]})
    assert stop(recorder) == 0
    received = logged_json(recorder, 'received')
    assert set(logged_json(recorder, 'lost').values()) == {0}
    assert readers_agree(bag) == {t: n for t, n in received.items() if n}
    payloads = bag_payloads(bag)
    for topic in ('/joint_states', '/flapper_sim/thrust', '/flapper_sim/mean_thrust'):
        recorded, seen = payloads[topic], probe.payloads[topic]
        # DDS may match the recorder's reader and the probe's a moment apart, in either
        # order, and the recorder's (transient local) also gets the sim's history from before
        # its match: one of the two starts a few messages later, and from there on the bag
        # has every message the probe has.
        if recorded[0] in seen:
            start = seen.index(recorded[0])
        else:
            early = recorded.index(seen[0])
            assert early < 100, topic
            recorded, start = recorded[early:], 0
        assert start < 100, topic
        if not probe.gaps(topic):
            assert recorded == seen[start:], topic
        else:
            # The sim keeps 100 messages for its readers; a starved test process can miss
            # some.  The recorder did not (lost is 0): it has what the probe has, and more.
            rest = iter(recorded)
            assert all(any(p == q for q in rest) for p in seen[start:]), topic
    parameters = recorded_parameters(bag)['/flapper_sim']
    assert parameters['publish_rate'] == 1000.0 and parameters['medium'] == 'granular'
    stop(sim)


@pytest.mark.parametrize('args, message', [
    (['--queue-depth', '-5'], '--queue-depth must be an integer >= 1, got -5'),
    (['--snapshot-node', 'bad name!'], "--snapshot-node 'bad name!' is not a node name"),
    (['--name', '../escape'], '--name must be a plain directory name inside --output-dir'),
    (['--name', '..'], '--name must be a plain directory name'),
    (['/ok', '/bad topic'], "bad topic '/bad topic'"),
    (['/x:not_a_type'], 'the type must be pkg/msg/Type'),
    (['--chunk-interval', '-1'], '--chunk-interval must be >= 0 s'),
    (['--chunk-interval', 'inf'], '--chunk-interval must be >= 0 s and finite'),
    (['-b', '-5'], '--max-bag-size must be an integer >= 0 bytes (0: never), got -5'),
    (['-b', '1000'], '--max-bag-size must be 0 (never) or at least 65536 bytes'),
    # Below a file's fixed part and as many bytes of messages (every file held one message).
    (['-b', '30000'], "at least 65536 bytes (a file of the simulator's topics takes up to 49 kB"),
    (['--ros-args', '-p', 'max_bag_size:=1'], '--max-bag-size must be 0 (never) or at least'),
    (['-d', 'nan'], '--max-bag-duration must be >= 0 s and finite (0: never), got nan'),
    (['-d', 'inf'], '--max-bag-duration must be >= 0 s and finite (0: never), got inf'),
    (['--queue-depth', '2147483648'], '--queue-depth must be at most 1000000'),
    (['--ros-args', '-p', 'max_bag_size:=abc'], 'parameter max_bag_size must be of type int'),
    (['--ros-args', '-p', 'chunk_interval:=-0.5'], '--chunk-interval must be >= 0 s'),
    (['--ros-args', '-p', 'x:='], 'invalid --ros-args: Failed to parse ROS arguments: '
                                  "Couldn't parse parameter override rule: '-p x:='"),
    (['--ros-args', 'garbage'], 'unknown --ros-args: garbage'),
])
def test_bad_options_are_one_line_before_anything_is_created(spawn, tmp_path, args, message):
    out = tmp_path / 'out'
    out.mkdir()
    recorder = spawn('recorder', '--output-dir', str(out), *args)
    assert recorder.wait(timeout=DEADLINE) == 2
    log = recorder.log_path.read_text()
    assert log.splitlines() == [f'recorder: error: {log.split("error: ", 1)[1].strip()}']
    assert message in log and 'Traceback' not in log
    assert list(out.iterdir()) == [] and not (tmp_path / 'escape').exists()


# How each recorder of test_signals_once_or_more_finalize_the_bag is stopped: back to back, as
# a user's repeated Ctrl-C, or a supervisor's SIGTERM after it; None: SIGINT every 5 ms until
# it has exited, as ros2 launch does after a terminal's Ctrl-C reached the whole process group
# (more SIGINTs while the bag is finalized and while Python exits, where a default handler
# put back would end the process with -2, "process has died").
STOPS = {'int': [signal.SIGINT], 'int-int': [signal.SIGINT, signal.SIGINT],
         'term': [signal.SIGTERM], 'term-int-term': [signal.SIGTERM, signal.SIGINT,
                                                     signal.SIGTERM],
         'int-until-exit': None}


def test_signals_once_or_more_finalize_the_bag(spawn, probe, tmp_path):
    # One publisher for a recorder per way of stopping it (each its own node and bag): the
    # recorders see the same messages, and each must finalize its bag with all of them.
    recorders = {}
    for name in STOPS:
        recorders[name] = spawn('recorder', '-o', str(tmp_path / name), '--ros-args',
                                '-r', f'__node:=recorder_{name.replace("-", "_")}')
    for recorder in recorders.values():
        wait_log(probe, recorder, 'into ')
    publisher, published = publish(spawn, probe, '--rate', '1000', '--count', '300',
                                   subscribers=1 + len(recorders))
    for name, signals in STOPS.items():
        for number in signals or [signal.SIGINT]:
            recorders[name].send_signal(number)
    recorder = recorders['int-until-exit']
    deadline = time.monotonic() + DEADLINE
    while recorder.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
        try:
            recorder.send_signal(signal.SIGINT)
        except ProcessLookupError:
            break
    for name, recorder in recorders.items():
        assert recorder.wait(timeout=DEADLINE) == 0, name
        log = recorder.log_path.read_text()
        assert 'Traceback' not in log and 'wrote ' in log, name
        assert readers_agree(tmp_path / name)['/joint_states'] == published['/joint_states']
    stop(publisher)


def test_recording_into_the_root_directory_is_refused(spawn, tmp_path):
    before = sorted(os.listdir('/'))
    recorder = spawn('recorder', '-o', '/')
    assert recorder.wait(timeout=DEADLINE) == 2
    log = recorder.log_path.read_text()
    assert log.splitlines() == ['recorder: error: -o /: -o names the bag directory to create, '
                                'not an existing directory to record into']
    assert sorted(os.listdir('/')) == before


def test_recording_into_a_directory_that_is_not_a_bag_is_refused(spawn, tmp_path):
    taken = tmp_path / 'notes'
    taken.mkdir()
    (taken / 'todo.txt').write_text('keep me')
    recorder = spawn('recorder', '-o', str(taken))
    assert recorder.wait(timeout=DEADLINE) == 1
    log = recorder.log_path.read_text()
    assert f'{taken} is a directory that is not a bag; refusing to record into it' in log
    assert 'Traceback' not in log
    assert [p.name for p in taken.iterdir()] == ['todo.txt']


def test_a_missing_parent_directory_is_an_error_naming_it(spawn, tmp_path):
    recorder = spawn('recorder', '-o', str(tmp_path / 'typo' / 'bag'))
    assert recorder.wait(timeout=DEADLINE) == 1
    log = recorder.log_path.read_text()
    assert f'its parent directory {tmp_path / "typo"} does not exist' in log
    assert 'Traceback' not in log and not (tmp_path / 'typo').exists()
