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
The table of a long 1 kHz bag: the indexed path against a full pass, and memory.

Run ``.venv/bin/python bench/bench_analysis.py [--minutes 60] [--dir DIR]``.  The bag is what
the recorder writes of the simulator at its default topics at 1 kHz: ``joint_states``,
``~/thrust`` and ``/clock`` every 1 ms step, ``~/mean_thrust`` once a period, ``~/parameters``
at the start and at a stiffness change halfway (with its ``/parameter_events``), and
``/diagnostics`` once a second; written with the bag layer's ``BagWriter`` (chunk CRCs set).
One period of the core's :class:`Stepper` at its periodic state is computed and repeated, its
stamps advanced, so that writing an hour takes a minute or two, not the hour of stepping.

Two analyses of the same bag, each in a fresh process: the table as ``flapper analyze``
computes it (``~/mean_thrust`` and the parameters only, read through the MCAP index, every
chunk's CRC checked), and the full pass the analysis made before (every data message read and
decoded, as the figures still need).  Printed: wall and CPU time, peak RSS, messages decoded,
and the ratio full / indexed.  Both must give the same segment means.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import struct
import subprocess
import sys
import tempfile
import textwrap
import time

from flapper_ros.bag import BagWriter, TopicInfo
from flapper_ros.core.parameters import FlapperConfig, PARAMETERS
from flapper_ros.core.stepper import Stepper
import numpy as np
from rosbags.typesys import get_typestore, Stores

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
NS = 1_000_000_000
STEP_NS = 1_000_000
WALL0 = 1_780_000_000 * NS
TOPICS = {'/joint_states': 'sensor_msgs/msg/JointState',
          '/flapper_sim/thrust': 'geometry_msgs/msg/WrenchStamped',
          '/flapper_sim/mean_thrust': 'geometry_msgs/msg/WrenchStamped',
          '/flapper_sim/parameters': 'rcl_interfaces/msg/ParameterEvent',
          '/clock': 'rosgraph_msgs/msg/Clock',
          '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
          '/parameter_events': 'rcl_interfaces/msg/ParameterEvent'}
_STAMP = struct.Struct('<iI')

MEASURE = textwrap.dedent("""
    import json, resource, sys, time
    from flapper_ros.analysis.periods import analyze
    samples = sys.argv[2] == 'full'
    start_cpu, start = time.process_time(), time.monotonic()
    analysis = analyze(sys.argv[1], samples=samples)
    print(json.dumps({
        'cpu_s': time.process_time() - start_cpu, 'wall_s': time.monotonic() - start,
        'maxrss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        'messages': sum(analysis.messages.values()),
        'periods': len(analysis.periods),
        'means': [s.mean_thrust for s in analysis.segments],
        'stiffness': [s.parameters['stiffness'] for s in analysis.segments],
    }))
""")


def time_msg(ns: int):
    return T['builtin_interfaces/msg/Time'](sec=ns // NS, nanosec=ns % NS)


def restamp(data: bytes, ns: int) -> bytes:
    """Return a header-first (or Clock) CDR message with its stamp set to ``ns``."""
    return data[:4] + _STAMP.pack(ns // NS, ns % NS) + data[12:]


def wrench(ns: int, fx: float, fy: float, tq: float) -> bytes:
    vector = T['geometry_msgs/msg/Vector3']
    msg = T['geometry_msgs/msg/WrenchStamped'](
        header=T['std_msgs/msg/Header'](stamp=time_msg(ns), frame_id='flapper_base'),
        wrench=T['geometry_msgs/msg/Wrench'](force=vector(x=fx, y=fy, z=0.0),
                                             torque=vector(x=0.0, y=0.0, z=tq)))
    return bytes(STORE.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped'))


def parameter_value(value):
    empty = {'bool_value': False, 'integer_value': 0, 'double_value': 0.0,
             'string_value': '', 'byte_array_value': np.array([], dtype=np.uint8),
             'bool_array_value': np.array([], dtype=bool),
             'integer_array_value': np.array([], dtype=np.int64),
             'double_array_value': np.array([], dtype=np.float64), 'string_array_value': []}
    if isinstance(value, bool):
        return T['rcl_interfaces/msg/ParameterValue'](**{**empty, 'bool_value': value}, type=1)
    if isinstance(value, int):
        return T['rcl_interfaces/msg/ParameterValue'](**{**empty, 'integer_value': value},
                                                      type=2)
    if isinstance(value, float):
        return T['rcl_interfaces/msg/ParameterValue'](**{**empty, 'double_value': value},
                                                      type=3)
    return T['rcl_interfaces/msg/ParameterValue'](**{**empty, 'string_value': str(value)},
                                                  type=4)


def parameter_event(ns: int, values: dict, *, full: bool) -> bytes:
    """Serialize the simulator's ~/parameters (``full``) or a /parameter_events change."""
    parameters = [T['rcl_interfaces/msg/Parameter'](name=k, value=parameter_value(v))
                  for k, v in values.items()]
    msg = T['rcl_interfaces/msg/ParameterEvent'](
        stamp=time_msg(ns), node='/flapper_sim',
        new_parameters=parameters if full else [],
        changed_parameters=[] if full else parameters, deleted_parameters=[])
    return bytes(STORE.serialize_cdr(msg, 'rcl_interfaces/msg/ParameterEvent'))


def one_period(config: FlapperConfig) -> tuple[list[tuple[bytes, bytes, bytes]], bytes]:
    """Return the 1 ms messages of one period at the periodic state, and its mean thrust."""
    stepper = Stepper(config)
    while stepper.periods < 8:  # settled to far below the analysis's 1e-4
        stepper.step(STEP_NS / NS)
    joint = T['sensor_msgs/msg/JointState'](
        header=T['std_msgs/msg/Header'](stamp=time_msg(0), frame_id='flapper_base'),
        name=['hinge'], position=np.zeros(1), velocity=np.zeros(1), effort=np.zeros(1))
    clock = bytes(STORE.serialize_cdr(T['rosgraph_msgs/msg/Clock'](clock=time_msg(0)),
                                      'rosgraph_msgs/msg/Clock'))
    steps, periods = [], stepper.periods
    while stepper.periods == periods:
        stepper.step(STEP_NS / NS)
        joint.position[0], joint.velocity[0] = stepper.theta, stepper.theta_dot
        joint.effort[0] = stepper.spring_torque
        steps.append((clock, bytes(STORE.serialize_cdr(joint, 'sensor_msgs/msg/JointState')),
                      wrench(0, *stepper.wrench())))
    return steps, wrench(0, *stepper.period_mean)


def diagnostics(ns: int) -> bytes:
    msg = T['diagnostic_msgs/msg/DiagnosticArray'](
        header=T['std_msgs/msg/Header'](stamp=time_msg(ns), frame_id='flapper_base'),
        status=[T['diagnostic_msgs/msg/DiagnosticStatus'](
            level=b'\x00'[0], name='flapper_sim: simulation', message='running',
            hardware_id='flapper_sim', values=[])])
    return bytes(STORE.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray'))


def write_run(path: Path, seconds: float) -> int:
    """Write ``seconds`` of the simulator at 1 kHz; return the number of messages."""
    config = FlapperConfig()
    changed = config.replace(stiffness=2.0 * config.stiffness)
    regimes = [one_period(config), one_period(changed)]
    values = {row.name: row.default for row in PARAMETERS}
    periods = round(seconds * config.frequency)
    written = 0
    with BagWriter(path) as bag:
        for topic, kind in TOPICS.items():
            bag.add_topic(TopicInfo(name=topic, msgtype=kind))
        write = bag.write
        ns = 0
        bag.write('/flapper_sim/parameters', parameter_event(0, values, full=True), WALL0,
                  WALL0)
        for period in range(periods):
            if period == periods // 2:
                values['stiffness'] = changed.stiffness
                now = WALL0 + ns + STEP_NS // 2
                write('/flapper_sim/parameters', parameter_event(ns, values, full=True),
                      now, now)
                write('/parameter_events', parameter_event(
                    now, {'stiffness': changed.stiffness}, full=False), now, now)
                written += 2
            steps, mean = regimes[period >= periods // 2]
            for clock, joint, thrust in steps:
                ns += STEP_NS
                wall = WALL0 + ns
                write('/clock', restamp(clock, ns), wall, wall)
                write('/joint_states', restamp(joint, ns), wall, wall)
                write('/flapper_sim/thrust', restamp(thrust, ns), wall, wall)
                if ns % NS == 0:
                    write('/diagnostics', diagnostics(ns), wall, wall)
                    written += 1
            write('/flapper_sim/mean_thrust', restamp(mean, ns), wall, wall)
            written += 3 * len(steps) + 1
    return written + 1


def measure(bag: Path, mode: str) -> dict:
    done = subprocess.run([sys.executable, '-c', MEASURE, str(bag), mode], check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--minutes', type=float, default=60.0,
                        help='length of the run in simulated minutes (default 60)')
    parser.add_argument('--dir', help='where to write the bag (default: a temporary one)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as work:
        bag = Path(work) / f'run_{args.minutes:g}min'
        start = time.monotonic()
        count = write_run(bag, 60.0 * args.minutes)
        size = sum(f.stat().st_size for f in bag.glob('*.mcap')) / 2**20
        print(f'wrote {bag.name}: {count} messages, {size:.1f} MiB in '
              f'{time.monotonic() - start:.0f} s', flush=True)
        indexed = measure(bag, 'indexed')
        print(f'indexed table: {indexed["wall_s"]:.2f} s wall, {indexed["cpu_s"]:.2f} s CPU, '
              f'{indexed["maxrss_mib"]:.0f} MiB, {indexed["messages"]} messages decoded',
              flush=True)
        full = measure(bag, 'full')
        print(f'full pass:     {full["wall_s"]:.2f} s wall, {full["cpu_s"]:.2f} s CPU, '
              f'{full["maxrss_mib"]:.0f} MiB, {full["messages"]} messages decoded')
        print(f'ratio full / indexed: {full["wall_s"] / indexed["wall_s"]:.1f}x wall, '
              f'{full["cpu_s"] / indexed["cpu_s"]:.1f}x CPU')
        print('segment means [N]: indexed', indexed['means'], 'full', full['means'])
        print('stiffness per segment:', indexed['stiffness'])
        same = indexed['means'] == full['means'] and indexed['periods'] == full['periods']
        print('same table from both:', same)


if __name__ == '__main__':
    main()
