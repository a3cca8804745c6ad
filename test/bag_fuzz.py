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
Damaged bags, drawn at random from a seed, and what every bag tool must do with them.

Shared by ``test_bag_damage.py`` (a few dozen cases) and ``bench/fuzz_bags.py`` (as many as
fit in ``--seconds``).  A case copies a small bag of several chunks written by our writer
and damages it one way: bits flipped anywhere (a third of them in the summary), the file
cut at any byte, a record's length field overwritten, or metadata.yaml replaced by a random
YAML document (a sequence, a scalar, an alias bomb, a map with a field of the wrong type, a
file path outside the bag, a huge one).  Then ``bag info``, ``bag repair --check``, the
analysis and ``bag repair`` run on it, in this process, and the case fails if any of them

- raises anything but the package's own errors (a traceback), or exits other than 0 or 1;
- takes longer than ``CASE_SECONDS`` (a hang, caught by SIGALRM);
- repairs it (exit 0) but loses an intact message: one whose chunk, and the chunk that
  defines its channel, no damage touched, as mcap's own reader finds them in the result;
- fails to repair it (exit 1) but changes the file, or keeps a ``.orig`` that is not a copy
  of the damaged file;
- repairs it but ``bag info`` then reports anything else than a chunk whose CRC fails
  (kept on purpose, for the readers to report) or a file without messages; for a damaged
  metadata.yaml, anything at all.

Run ``python test/bag_fuzz.py --seed N --cases K`` to print one JSON line of outcomes.
"""

from __future__ import annotations

import argparse
from collections import Counter
import contextlib
import io
import json
from pathlib import Path
import random
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent))

from flapper_ros.analysis.errors import AnalysisError  # noqa: E402
from flapper_ros.analysis.periods import analyze  # noqa: E402
from flapper_ros.bag import BagWriter, TopicInfo  # noqa: E402
from flapper_ros.cli.bag import main as bag_main  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Message  # noqa: E402
from mcap.stream_reader import breakup_chunk, CRCValidationError, StreamReader  # noqa: E402
from synthetic_bags import EPOCH, run_messages, STORE, Stretch  # noqa: E402

CASE_SECONDS = 60
KINDS = ('flip', 'summary_flip', 'truncate', 'length', 'metadata')
TYPES = {'/joint_states': 'sensor_msgs/msg/JointState',
         '/parameter_events': 'rcl_interfaces/msg/ParameterEvent'}
NAME = 'fuzz'


def make_base(directory: Path) -> Path:
    """Write the bag every case starts from: 6 periods, a few chunks of 8 KiB."""
    directory.mkdir(exist_ok=True)
    path = directory / NAME
    stretches = [Stretch(1.0, 3, 1.5), Stretch(1.0, 3, 1.0, {'stiffness': 0.52})]
    with BagWriter(path, chunk_size=8 * 1024) as bag:
        for topic, ns, message in run_messages(stretches, samples_per_period=20):
            kind = TYPES.get(topic, 'geometry_msgs/msg/WrenchStamped')
            bag.add_topic(TopicInfo(topic, kind))
            bag.write(topic, bytes(STORE.serialize_cdr(message, kind)), EPOCH + ns, EPOCH + ns)
    return path


class Layout:
    """Where the records of the base bag's file are, and which messages each chunk holds."""

    def __init__(self, file: Path) -> None:
        self.data = file.read_bytes()
        with open(file, 'rb') as handle:
            reader = make_reader(handle)
            summary = reader.get_summary()
            footer_at = len(self.data) - 8 - 29
            self.summary_start = struct.unpack_from('<Q', self.data, footer_at + 9)[0]
            self.chunks: list[tuple[int, int, list[tuple[str, int, bytes]]]] = []
            self.channel_chunk: dict[str, int] = {}
            for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                start, end = chunk.chunk_start_offset, (chunk.chunk_start_offset
                                                        + chunk.chunk_length)
                self.chunks.append((start, end, []))
        # Each chunk's messages and channel records, in file order.
        with open(file, 'rb') as handle:
            for schema, channel, message in make_reader(handle).iter_messages(
                    log_time_order=False):
                del schema
                at = self._chunk_of_log(message.log_time, channel.topic, message.data)
                self.chunks[at][2].append((channel.topic, message.log_time, message.data))
        for number, (start, end, messages) in enumerate(self.chunks):
            for topic, _, _ in messages:
                self.channel_chunk.setdefault(topic, number)
        self.records = self._records()

    def _chunk_of_log(self, log_time: int, topic: str, data: bytes) -> int:
        # Our writer fills chunks in receive-time order: the message's chunk is found from
        # where its bytes are (unique: every payload carries its own stamp).
        at = self.data.find(data)
        for number, (start, end, _) in enumerate(self.chunks):
            if start <= at < end:
                return number
        raise AssertionError(f'message of {topic} at {log_time} is in no chunk')

    def _records(self) -> list[tuple[int, int]]:
        """(offset, opcode) of every record of the data section and the summary."""
        found, at = [], 8
        while at + 9 <= len(self.data) - 8:
            opcode, length = struct.unpack_from('<BQ', self.data, at)
            found.append((at, opcode))
            at += 9 + length
        return found

    def intact(self, damaged: Callable[[int, int], bool]) -> Counter:
        """Return the messages that ``damaged(start, end)`` leaves untouched, as a Counter."""
        untouched = [not damaged(start, end) for start, end, _ in self.chunks]
        kept: Counter = Counter()
        for number, (_, _, messages) in enumerate(self.chunks):
            if not untouched[number]:
                continue
            for message in messages:
                if untouched[self.channel_chunk[message[0]]]:
                    kept[message] += 1
        return kept


def damage(rng: random.Random, bag: Path, layout: Layout,
           kind: str) -> tuple[str, Callable[[int, int], bool]]:
    """Damage ``bag`` one way; return what was done and a test of which bytes it touched."""
    file = bag / f'{NAME}_0.mcap'
    data = bytearray(layout.data)
    if kind in ('flip', 'summary_flip'):
        low = layout.summary_start if kind == 'summary_flip' else 0
        offsets = sorted(rng.randrange(low, len(data)) for _ in range(rng.randint(1, 3)))
        for offset in offsets:
            data[offset] ^= 1 << rng.randrange(8)
        file.write_bytes(bytes(data))
        return (f'{kind} at {offsets}',
                lambda start, end: any(start <= o < end for o in offsets))
    if kind == 'truncate':
        cut = rng.randrange(0, len(data))
        file.write_bytes(bytes(data[:cut]))
        return f'truncate at {cut}', lambda start, end: end > cut
    if kind == 'length':
        offset, opcode = rng.choice(layout.records)
        value = rng.choice([0, 1, 2**31, 2**62, 2**64 - 1, rng.randrange(2**40)])
        data[offset + 1:offset + 9] = struct.pack('<Q', value)
        file.write_bytes(bytes(data))
        return (f'length of the record (opcode {opcode:#04x}) at {offset} set to {value}',
                lambda start, end: start <= offset < end)
    text = random_yaml(rng, (bag / 'metadata.yaml').read_text())
    (bag / 'metadata.yaml').write_text(text)
    return f'metadata.yaml replaced ({len(text)} bytes: {text[:60]!r})', lambda s, e: False


def random_yaml(rng: random.Random, good: str) -> str:
    """Return a random YAML document in place of a good metadata.yaml."""
    choice = rng.randrange(8)
    if choice == 0:
        return rng.choice(['- a\n- b\n', '42\n', 'just text\n', '', '~\n', '[1, [2, [3]]]\n'])
    if choice == 1:
        # A billion laughs: each level doubles, with many levels.
        lines = ['a0: &a0 ["lol", "lol"]']
        for level in range(1, rng.randint(3, 30)):
            lines.append(f'a{level}: &a{level} [*a{level - 1}, *a{level - 1}]')
        lines.append(f'rosbag2_bagfile_information: {{custom_data: {{x: *a{level}}}}}')
        return '\n'.join(lines) + '\n'
    if choice == 2:
        return good.replace(f'path: {NAME}_0.mcap', rng.choice(
            ['path: /etc/passwd', 'path: ../escape.mcap', 'path: ""', 'path: /']))
    if choice == 3:
        return 'x: "' + 'a' * rng.randint(1_100_000, 1_500_000) + '"\n'
    if choice == 4:
        return good[:rng.randrange(len(good))]
    lines = good.splitlines()
    at = rng.randrange(len(lines))
    key = lines[at].split(':', 1)[0]
    replacement = rng.choice(['[]', '{}', '"text"', '-1', '1e999', '[1, 2]', '{a: b}', '',
                              '99999999999999999999999999', '!!binary aGVsbG8=', '&x 1'])
    lines[at] = f'{key}: {replacement}'
    return '\n'.join(lines) + '\n'


class Hang(Exception):
    """A case ran longer than CASE_SECONDS."""


def _alarm(signum: int, frame: Any) -> None:
    raise Hang(f'longer than {CASE_SECONDS} s')


def _bag(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = bag_main(argv)
    return code, err.getvalue()


def mcap_messages(bag: Path) -> Counter:
    """
    Every message mcap's own reader finds in the bag's .mcap files, through their summaries.

    Chunk by chunk, so that a chunk whose CRC fails (kept by a repair, for the readers to
    report) is left out rather than stopping the count.
    """
    found: Counter = Counter()
    for file in sorted(bag.glob('*.mcap')):
        with open(file, 'rb') as handle:
            summary = make_reader(handle).get_summary()
            for index in summary.chunk_indexes:
                handle.seek(index.chunk_start_offset)
                raw = io.BytesIO(handle.read(index.chunk_length))
                chunk = next(StreamReader(raw, skip_magic=True, emit_chunks=True).records)
                try:
                    records = breakup_chunk(chunk, validate_crc=True)
                except CRCValidationError:
                    continue
                for record in records:
                    # A message of no channel: its channel record was lost with a damaged
                    # chunk of a file without summary; no reader can place it.
                    if isinstance(record, Message) and record.channel_id in summary.channels:
                        topic = summary.channels[record.channel_id].topic
                        found[(topic, record.log_time, record.data)] += 1
    return found


def run_case(rng: random.Random, base: Path, layout: Layout, work: Path,
             kind: str | None = None) -> tuple[str, str]:
    """
    Damage a copy of ``base`` and run every tool on it.

    :return: ``(outcome, detail)``: outcome ``'ok-repaired'``, ``'ok-refused'`` ... or
        ``'FAIL'`` with what went wrong.
    """
    kind = kind or rng.choice(KINDS)
    bag = work / NAME
    shutil.rmtree(bag, ignore_errors=True)
    shutil.copytree(base, bag)
    what, touched = damage(rng, bag, layout, kind)
    file = bag / f'{NAME}_0.mcap'
    before = file.read_bytes()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_SECONDS)
    try:
        info, info_err = _bag(['info', str(bag)])
        check, check_err = _bag(['repair', '--check', str(bag)])
        try:
            analyze(bag, skip_bad_chunks=rng.random() < 0.5)
        except AnalysisError:
            pass
        repair, repair_err = _bag(['repair', str(bag)])
        after_info, after_err = _bag(['info', str(bag)]) if repair == 0 else (None, '')
        found = mcap_messages(bag) if repair == 0 else None
    except Hang as err:
        return 'FAIL', f'{what}: {err}'
    except (Exception, SystemExit) as err:
        where = traceback.extract_tb(err.__traceback__)[-1]
        return 'FAIL', (f'{what}: {type(err).__name__}: {err} (at {Path(where.filename).name}:'
                        f'{where.lineno})')
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    for name, code, err in (('info', info, info_err), ('check', check, check_err),
                            ('repair', repair, repair_err)):
        if code not in (0, 1):
            return 'FAIL', f'{what}: {name} exited {code}'
        # repair --check reports on stdout; exit 1 there means "a repair is needed".
        if 'Traceback' in err or (code and name != 'check' and err.count('\n') < 1):
            return 'FAIL', f'{what}: {name} said {err!r}'
    original = bag / f'{NAME}_0.mcap.orig'
    if original.exists() and original.read_bytes() != before:
        return 'FAIL', f'{what}: the kept .orig is not the damaged file'
    if repair != 0:
        if file.exists() and file.read_bytes() != before and not original.exists():
            return 'FAIL', f'{what}: a failed repair changed the file and kept no copy'
        return 'ok-refused', what
    assert found is not None
    lost = layout.intact(touched) - found
    if lost:
        return 'FAIL', f'{what}: the repair lost {sum(lost.values())} intact messages'
    if kind == 'metadata' and after_info != 0:
        return 'FAIL', f'{what}: bag info still fails after the repair'
    left = [line for line in after_err.splitlines()
            if 'is corrupt: ' not in line and 'holds no messages' not in line]
    if left:
        # What a repair keeps on purpose: chunks whose CRC fails, for the readers to report.
        return 'FAIL', f'{what}: after the repair, bag info says {left[0]!r}'
    return ('ok-repaired' if info or check else 'ok-intact'), what


def fuzz(seed: int, cases: int | None = None, seconds: float | None = None) -> dict:
    """Run cases from ``seed`` (``cases`` of them, or until ``seconds``); return the tally."""
    rng = random.Random(seed)
    outcomes: Counter = Counter()
    failures: list[str] = []
    with tempfile.TemporaryDirectory(prefix='flapper_fuzz_') as scratch:
        work = Path(scratch)
        base = make_base(work / 'base')
        layout = Layout(base / f'{NAME}_0.mcap')
        start = time.perf_counter()
        done = 0
        while (cases is None or done < cases) and (
                seconds is None or time.perf_counter() - start < seconds):
            kind = KINDS[done % len(KINDS)]
            outcome, detail = run_case(rng, base, layout, work / 'case', kind)
            outcomes[f'{kind}:{outcome}'] += 1
            if outcome == 'FAIL':
                failures.append(detail)
            done += 1
        elapsed = time.perf_counter() - start
    return {'seed': seed, 'cases': done, 'seconds': elapsed, 'outcomes': dict(outcomes),
            'failures': failures}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--cases', type=int)
    parser.add_argument('--seconds', type=float)
    args = parser.parse_args(argv)
    result = fuzz(args.seed, args.cases, args.seconds)
    print(json.dumps(result))
    return 1 if result['failures'] else 0


if __name__ == '__main__':
    sys.exit(main())
