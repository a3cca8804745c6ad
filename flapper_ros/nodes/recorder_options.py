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
The ``recorder``'s options: command line and ROS parameters, each checked before anything exists.

:func:`parse_args` reads the command line (an option not given stays ``None``, so the ROS
parameter of the same name applies: :class:`Settings`); the ``check_*`` functions turn each
value into what the recorder uses or raise :class:`OptionError`, a one-line usage error
(exit 2), before a subscription or the bag is created.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
from typing import Any

from flapper_ros.bag.writer import CHUNK_INTERVAL
from flapper_ros.core.errors import ConfigurationError
from rclpy.node import Node
from rclpy.validate_full_topic_name import validate_full_topic_name

# The simulator's topics and their types: subscribed at start, before any publisher exists.
KNOWN_TYPES = {
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/flapper_sim/thrust': 'geometry_msgs/msg/WrenchStamped',
    '/flapper_sim/mean_thrust': 'geometry_msgs/msg/WrenchStamped',
    '/flapper_sim/parameters': 'rcl_interfaces/msg/ParameterEvent',
    '/flapper_sim/markers': 'visualization_msgs/msg/MarkerArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
    '/rosout': 'rcl_interfaces/msg/Log',
}
DEFAULT_TOPICS = ('/joint_states', '/flapper_sim/thrust', '/flapper_sim/mean_thrust',
                  '/flapper_sim/parameters', '/clock', '/diagnostics', '/parameter_events',
                  '/rosout')
DEFAULT_SNAPSHOT_NODE = '/flapper_sim'
# 10 s of a 1 kHz topic: the executor may fall behind for a while without a loss.
DEFAULT_QUEUE_DEPTH = 10000
# The deepest queue asked of DDS: 1000 s at 1 kHz (DDS takes a depth as a 32-bit integer).
MAX_QUEUE_DEPTH = 1_000_000
# A file of the sim's topics takes 36 to 49 kB before its first message: each schema and
# channel twice (the data and the summary), the metadata records and the summary (measured
# beside `flapper sim`: 35 833 bytes for a file of one message on six of its topics, 50 489
# for one of 8 messages on all eight default topics).  With the writer's least max_bag_size
# (16 KiB) every file held one message, and the recorder, splitting all the time, lost 198
# of 602 messages in 10 s at 100 Hz.  At 64 KiB every file holds 130 to 210 of them, none
# lost (39 files in 10 s).
MIN_BAG_SIZE = 64 * 1024
FILE_OVERHEAD = "a file of the simulator's topics takes up to 49 kB before its first message"

# (parameter, default, description); every one can also be given as a command-line option.
RECORDER_PARAMETERS: tuple[tuple[str, Any, str], ...] = (
    ('output_dir', '.', 'directory in which the bag directory is created'),
    ('name', '', 'bag name (directory NAME/, files NAME_0.mcap ...); '
                 'empty: flapper_YYYYmmdd_HHMMSS'),
    ('topics', list(DEFAULT_TOPICS), 'topics to record'),
    ('all_topics', False, 'record every topic, including those that appear later'),
    ('compression', '', "MCAP chunk compression: '' or 'zstd'"),
    ('max_bag_size', 0, 'split the bag before a file exceeds this many bytes; 0: never'),
    ('max_bag_duration', 0.0, 'split the bag after this many seconds per file; 0: never'),
    ('snapshot_node', DEFAULT_SNAPSHOT_NODE,
     'node whose parameters are stored in the bag; empty: none'),
    ('queue_depth', DEFAULT_QUEUE_DEPTH, 'subscription queue depth (KEEP_LAST) per topic'),
    ('chunk_interval', CHUNK_INTERVAL,
     'longest a message waits in memory before its chunk is written [s]; 0: by size only'),
)


class OptionError(ConfigurationError):
    """A recorder option is out of range or malformed; nothing has been created."""


class Settings:
    """An option's value: from the command line if given there, else the ROS parameter."""

    def __init__(self, node: Node, options: argparse.Namespace | None) -> None:
        self._node = node
        self._options = vars(options) if options is not None else {}

    def __call__(self, name: str) -> Any:
        value = self._options.get(name)
        return value if value is not None else self._node.get_parameter(name).value


def check_topics(topics: list[str]) -> dict[str, str | None]:
    """
    Return ``{topic: type or None}`` from ``/topic`` or ``/topic:pkg/msg/Type`` entries.

    The simulator's topics have known types.  A relative name is taken from the root.

    :raises OptionError: for a malformed topic or type name.
    """
    wanted: dict[str, str | None] = {}
    for entry in topics:
        name, _, type_name = str(entry).partition(':')
        topic = name if name.startswith('/') else '/' + name
        try:
            validate_full_topic_name(topic)
        except Exception as err:
            # rclpy's reason, without the lines that point at the character.
            raise OptionError(f'bad topic {entry!r}: {str(err).splitlines()[0]}') from None
        if type_name and len(type_name.split('/')) != 3:
            raise OptionError(f'bad topic {entry!r}: the type must be pkg/msg/Type, '
                              f'got {type_name!r}')
        wanted[topic] = type_name or KNOWN_TYPES.get(topic)
    return wanted


def check_queue_depth(depth: Any) -> int:
    """Return ``depth`` if it is an integer in [1, MAX_QUEUE_DEPTH]; else :class:`OptionError`."""
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
        raise OptionError(f'--queue-depth must be an integer >= 1, got {depth!r}')
    if depth > MAX_QUEUE_DEPTH:
        raise OptionError(f'--queue-depth must be at most {MAX_QUEUE_DEPTH} (each message of '
                          f'the queue is kept in memory), got {depth!r}')
    return depth


def check_seconds(option: str, value: Any, zero: str = 'never') -> float:
    """Return ``value`` if it is a finite number of seconds >= 0; else :class:`OptionError`."""
    seconds = float(value) if isinstance(value, (int, float)) and not isinstance(
        value, bool) else math.nan
    if not (seconds >= 0.0 and math.isfinite(seconds)):
        raise OptionError(f'{option} must be >= 0 s and finite (0: {zero}), got {value!r}')
    return seconds


def check_bytes(value: Any) -> int:
    """Return ``value`` if it is 0 or a number of bytes >= MIN_BAG_SIZE; else OptionError."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise OptionError(f'--max-bag-size must be an integer >= 0 bytes (0: never), got '
                          f'{value!r}')
    if 0 < value < MIN_BAG_SIZE:
        raise OptionError(f'--max-bag-size must be 0 (never) or at least {MIN_BAG_SIZE} '
                          f'bytes ({FILE_OVERHEAD}), got {value}')
    return value


def check_node(node: str) -> str:
    """
    Return the absolute name of the snapshot node (``''``: none).

    :raises OptionError: if it is not a valid node name.
    """
    if not node:
        return ''
    name = node if node.startswith('/') else '/' + node
    try:
        # A fully qualified node name obeys the rules of a topic name.
        validate_full_topic_name(name)
    except Exception as err:
        raise OptionError(f'--snapshot-node {node!r} is not a node name: '
                          f'{str(err).splitlines()[0]}') from None
    return name


def check_bag_path(output_dir: str, name: str) -> Path:
    """
    Return ``output_dir/name``: ``name`` must be one path component inside ``output_dir``.

    :raises OptionError: for a name that is empty, ``.``, ``..`` or holds a ``/``.
    """
    if not name or name in ('.', '..') or '/' in name or '\0' in name:
        raise OptionError(f'--name must be a plain directory name inside --output-dir '
                          f'(no "/", not "." or ".."), got {name!r}')
    return Path(output_dir or '.') / name


def parse_args(argv: list[str], prog: str = 'recorder') -> argparse.Namespace:
    """Command-line options; those not given stay None, so the ROS parameter applies."""
    parser = argparse.ArgumentParser(
        prog=prog, description='Record topics into a rosbag2-compatible MCAP bag.',
        epilog='Every option is also a ROS parameter (--ros-args -p name:=value).')
    parser.add_argument('topics', nargs='*', default=None,
                        help=f'topics to record, each /topic or /topic:pkg/msg/Type '
                             f'(default: {" ".join(DEFAULT_TOPICS)})')
    parser.add_argument('-a', '--all', dest='all_topics', action='store_true', default=None,
                        help='record all topics, also those that appear later')
    parser.add_argument('-o', '--output', help='bag directory to create (sets --output-dir '
                                               'and --name); it must not exist')
    parser.add_argument('--output-dir', help='directory to create the bag in (default: .)')
    parser.add_argument('--name', help='bag name (default: flapper_YYYYmmdd_HHMMSS)')
    parser.add_argument('--compression', choices=['none', 'zstd'],
                        help='MCAP chunk compression (default: none)')
    parser.add_argument('-b', '--max-bag-size', type=int, metavar='BYTES',
                        help='split before a file exceeds this size (default: 0, never); '
                             f'at least {MIN_BAG_SIZE}: {FILE_OVERHEAD}')
    parser.add_argument('-d', '--max-bag-duration', type=float, metavar='SECONDS',
                        help='split after this long per file (default: 0, never)')
    parser.add_argument('--snapshot-node', metavar='NODE',
                        help=f'node whose parameters to store (default: '
                             f'{DEFAULT_SNAPSHOT_NODE}; "" for none)')
    parser.add_argument('--queue-depth', type=int, metavar='N',
                        help=f'subscription depth per topic (default: {DEFAULT_QUEUE_DEPTH})')
    parser.add_argument('--chunk-interval', type=float, metavar='SECONDS',
                        help='write a chunk out once its oldest message waited this long '
                             f'(default: {CHUNK_INTERVAL:g}; 0: by size only)')
    options = parser.parse_args(argv)
    if not options.topics:
        options.topics = None
    if options.compression == 'none':
        options.compression = ''
    if options.output:
        output = options.output.rstrip('/') or '/'
        if output == '/' or Path(output).name in ('.', '..'):
            sys.stderr.write(f'{prog}: error: -o {options.output}: -o names the bag '
                             'directory to create, not an existing directory to record into\n')
            raise SystemExit(2)
        options.output_dir, _, options.name = output.rpartition('/')
        options.output_dir = options.output_dir or ('/' if output.startswith('/') else '.')
    return options
