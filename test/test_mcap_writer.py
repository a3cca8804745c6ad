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
``ChunkWriter`` writes the files ``mcap.writer.Writer`` writes, a batch at a time too.

No ROS: the messages are arbitrary bytes.  Batches of one channel (``add_messages``, as the
recorder writes a topic's batch through ``BagWriter.write_many``) that fill several chunks,
with log times out of order within a batch, give the same bytes as mcap's own writer adding
the same messages one by one, and as ``ChunkWriter.add_message``.
"""

from __future__ import annotations

import io
import random

from flapper_ros.bag import BagWriter, TopicInfo
from flapper_ros.bag.mcap_writer import ChunkWriter
from flapper_ros.bag.reader import read_messages
from mcap.writer import CompressionType, Writer
import pytest

TOPICS = ('/a', '/b', '/c')


def batches(seed: int) -> list[tuple[int, list[tuple[bytes, int, int]]]]:
    """Return ``(channel index, [(data, log_time, publish_time), ...])`` batches."""
    rng = random.Random(seed)
    out = []
    time = 1_000_000_000
    for _ in range(60):
        batch = []
        for _ in range(rng.randint(1, 150)):
            time += rng.randint(0, 2000)
            # Now and then a message stamped before the one before it (several publishers).
            log_time = time - rng.randint(0, 5000) if rng.random() < 0.1 else time
            batch.append((rng.randbytes(rng.randint(0, 300)), log_time, log_time - 7))
        out.append((rng.randrange(len(TOPICS)), batch))
    return out


def write(writer, seed: int, how: str) -> None:
    writer.start(profile='ros2', library='test')
    schema = writer.register_schema('s', 'ros2msg', b'definition')
    channels = [writer.register_channel(t, 'cdr', schema) for t in TOPICS]
    for channel, batch in batches(seed):
        if how == 'batch':
            size, earliest, latest = writer.add_messages(channels[channel], batch)
            assert size == sum(len(d) for d, _, _ in batch)
            assert (earliest, latest) == (min(t for _, t, _ in batch),
                                          max(t for _, t, _ in batch))
        else:
            for data, log_time, publish_time in batch:
                writer.add_message(channels[channel], log_time, data, publish_time)
    writer.finish()


@pytest.mark.parametrize('seed', [1, 2, 3])
@pytest.mark.parametrize('compression', [CompressionType.NONE, CompressionType.ZSTD])
def test_batches_give_mcaps_own_bytes(seed, compression):
    files = {}
    for name, kind, how in (('mcap', Writer, 'one'), ('one', ChunkWriter, 'one'),
                            ('batch', ChunkWriter, 'batch')):
        stream = io.BytesIO()
        # Small chunks: most batches end one chunk and open the next.
        write(kind(stream, chunk_size=4096, compression=compression), seed, how)
        files[name] = stream.getvalue()
    assert files['batch'] == files['mcap']
    assert files['one'] == files['mcap']


def test_empty_batch_adds_nothing():
    stream = io.BytesIO()
    writer = ChunkWriter(stream, compression=CompressionType.NONE)
    writer.start()
    assert writer.add_messages(1, []) == (0, 0, 0)


def test_write_many_stores_what_write_does(tmp_path):
    info = TopicInfo(name='/a', msgtype='std_msgs/msg/String')
    for name in ('one', 'many'):
        with BagWriter(tmp_path / name, chunk_size=4096, chunk_interval=0.0) as bag:
            bag.add_topic(info)
            for _, batch in batches(4):
                if name == 'many':
                    bag.write_many('/a', batch)
                else:
                    for data, log_time, publish_time in batch:
                        bag.write('/a', data, log_time, publish_time)
    one, many = ([(m.data, m.log_time, m.publish_time)
                  for m in read_messages(tmp_path / name, None, decode=False)]
                 for name in ('one', 'many'))
    assert many == one
    assert len(one) == sum(len(b) for _, b in batches(4))
    assert ((tmp_path / 'many' / 'metadata.yaml').read_text()
            == (tmp_path / 'one' / 'metadata.yaml').read_text().replace('one', 'many'))
