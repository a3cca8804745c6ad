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
Memory and speed of ``flapper analyze`` on 1 kHz bags of two lengths: memory stays flat.

Run ``.venv/bin/python bench/bench_analysis.py [--minutes 2 6] [--dir DIR]``.  Each bag is
what the recorder writes of the simulator publishing ``joint_states``, ``~/thrust`` and
``/clock`` at 1 kHz (1 ms steps of the core's Stepper), ``~/mean_thrust`` once a period and
a stiffness change halfway on ``/parameter_events``; it is written with the bag layer's
``BagWriter``.  Each analysis runs in a fresh process, which reports its peak resident set
(``ru_maxrss``), the peak of Python's allocations during :func:`analyze` (tracemalloc, in a
second run, since tracing slows it down), its CPU time and the messages it read per second.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import subprocess
import sys
import tempfile
import textwrap
import time

from flapper_ros.bag import BagWriter, TopicInfo
from flapper_ros.bag.format import PARAMETERS_RECORD
from flapper_ros.core.parameters import FlapperConfig, PARAMETERS
from flapper_ros.core.stepper import Stepper
import numpy as np
from rosbags.typesys import get_typestore, Stores
import yaml

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
NS = 1_000_000_000
STEP_NS = 1_000_000
WALL0 = 1_780_000_000 * NS
TOPICS = {'/joint_states': 'sensor_msgs/msg/JointState',
          '/flapper_sim/thrust': 'geometry_msgs/msg/WrenchStamped',
          '/flapper_sim/mean_thrust': 'geometry_msgs/msg/WrenchStamped',
          '/clock': 'rosgraph_msgs/msg/Clock',
          '/parameter_events': 'rcl_interfaces/msg/ParameterEvent'}

MEASURE = textwrap.dedent("""
    import json, resource, sys, time, tracemalloc
    from flapper_ros.analysis.periods import analyze
    trace = sys.argv[2] == 'trace'
    if trace:
        tracemalloc.start()
    start_cpu, start = time.process_time(), time.monotonic()
    analysis = analyze(sys.argv[1])
    result = {
        'cpu_s': time.process_time() - start_cpu, 'wall_s': time.monotonic() - start,
        'maxrss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        'messages': sum(analysis.messages.values()),
        'periods': len(analysis.periods),
        'means': [s.mean_thrust for s in analysis.segments],
    }
    if trace:
        result['traced_peak_mib'] = tracemalloc.get_traced_memory()[1] / 2**20
    print(json.dumps(result))
""")


def time_msg(ns: int):
    return T['builtin_interfaces/msg/Time'](sec=ns // NS, nanosec=ns % NS)


def wrench(ns: int, fx: float, fy: float, tq: float) -> bytes:
    vector = T['geometry_msgs/msg/Vector3']
    msg = T['geometry_msgs/msg/WrenchStamped'](
        header=T['std_msgs/msg/Header'](stamp=time_msg(ns), frame_id='flapper_base'),
        wrench=T['geometry_msgs/msg/Wrench'](force=vector(x=fx, y=fy, z=0.0),
                                             torque=vector(x=0.0, y=0.0, z=tq)))
    return bytes(STORE.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped'))


def parameter_event(ns: int, name: str, value: float) -> bytes:
    empty = {'bool_value': False, 'integer_value': 0, 'string_value': '',
             'byte_array_value': np.array([], dtype=np.uint8),
             'bool_array_value': np.array([], dtype=bool),
             'integer_array_value': np.array([], dtype=np.int64),
             'double_array_value': np.array([], dtype=np.float64), 'string_array_value': []}
    value_msg = T['rcl_interfaces/msg/ParameterValue'](type=3, double_value=value, **empty)
    msg = T['rcl_interfaces/msg/ParameterEvent'](
        stamp=time_msg(ns), node='/flapper_sim', new_parameters=[],
        changed_parameters=[T['rcl_interfaces/msg/Parameter'](name=name, value=value_msg)],
        deleted_parameters=[])
    return bytes(STORE.serialize_cdr(msg, 'rcl_interfaces/msg/ParameterEvent'))


def write_run(path: Path, seconds: float) -> int:
    """Write a 1 kHz run of ``seconds`` simulated seconds; return the number of messages."""
    config = FlapperConfig()
    stepper = Stepper(config)
    joint = T['sensor_msgs/msg/JointState'](
        header=T['std_msgs/msg/Header'](stamp=time_msg(0), frame_id='flapper_base'),
        name=['hinge'], position=np.zeros(1), velocity=np.zeros(1), effort=np.zeros(1))
    clock = T['rosgraph_msgs/msg/Clock'](clock=time_msg(0))
    steps = round(seconds * NS / STEP_NS)
    written = 0
    with BagWriter(path) as bag:
        for topic, kind in TOPICS.items():
            bag.add_topic(TopicInfo(name=topic, msgtype=kind))
        values = {row.name: row.default for row in PARAMETERS}
        bag.add_metadata(PARAMETERS_RECORD, {'params_file': yaml.safe_dump(
            {'/flapper_sim': {'ros__parameters': values}})})
        periods = 0
        for index in range(1, steps + 1):
            if index == steps // 2:
                stiffness = 2.0 * config.stiffness
                stepper.reconfigure(config.replace(stiffness=stiffness))
                # Sent between the last message and the step it acts on, as in the node.
                now = WALL0 + index * STEP_NS - STEP_NS // 2
                bag.write('/parameter_events', parameter_event(now, 'stiffness', stiffness),
                          now, now)
                written += 1
            stepper.step(STEP_NS / NS)
            ns = index * STEP_NS
            wall = WALL0 + ns
            joint.header.stamp = clock.clock = time_msg(ns)
            joint.position[0], joint.velocity[0] = stepper.theta, stepper.theta_dot
            joint.effort[0] = stepper.spring_torque
            force = stepper.wrench()
            bag.write('/clock', bytes(STORE.serialize_cdr(clock, 'rosgraph_msgs/msg/Clock')),
                      wall, wall)
            bag.write('/joint_states', bytes(STORE.serialize_cdr(
                joint, 'sensor_msgs/msg/JointState')), wall, wall)
            bag.write('/flapper_sim/thrust', wrench(ns, *force), wall, wall)
            written += 3
            if stepper.periods != periods:
                periods = stepper.periods
                bag.write('/flapper_sim/mean_thrust', wrench(ns, *stepper.period_mean),
                          wall, wall)
                written += 1
    return written


def measure(bag: Path, mode: str) -> dict:
    done = subprocess.run([sys.executable, '-c', MEASURE, str(bag), mode], check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--minutes', type=float, nargs='+', default=[2.0, 6.0])
    parser.add_argument('--dir', help='where to write the bags (default: a temporary one)')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as work:
        rows = []
        for minutes in args.minutes:
            bag = Path(work) / f'run_{minutes:g}min'
            start = time.monotonic()
            count = write_run(bag, 60.0 * minutes)
            size = sum(f.stat().st_size for f in bag.glob('*.mcap')) / 2**20
            print(f'wrote {bag.name}: {count} messages, {size:.1f} MiB in '
                  f'{time.monotonic() - start:.0f} s', flush=True)
            plain, traced = measure(bag, 'plain'), measure(bag, 'trace')
            rows.append((minutes, count, size, plain, traced))
        print(f'\n{"minutes":>7} {"messages":>9} {"MiB":>6} {"max RSS MiB":>11} '
              f'{"traced peak MiB":>15} {"CPU s":>7} {"msg/CPU s":>9} {"periods":>7}')
        for minutes, count, size, plain, traced in rows:
            print(f'{minutes:>7g} {count:>9} {size:>6.1f} {plain["maxrss_mib"]:>11.1f} '
                  f'{traced["traced_peak_mib"]:>15.2f} {plain["cpu_s"]:>7.1f} '
                  f'{plain["messages"] / plain["cpu_s"]:>9.0f} {plain["periods"]:>7}')
        minutes, _, size, last, _ = rows[-1]
        print(f'\na 1-hour 1 kHz bag ({size * 60 / minutes / 1024:.1f} GiB): about '
              f'{last["cpu_s"] / minutes:.0f} CPU minutes at this rate; memory as above')
        means = [r[3]['means'] for r in rows]
        print('segment means [N]:', ', '.join(
            '/'.join(f'{m:.6g}' for m in ms if m is not None and math.isfinite(m))
            for ms in means))


if __name__ == '__main__':
    main()
