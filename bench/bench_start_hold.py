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
Repeated recordings from the first step: the sim's start hold against slow discovery.

Run ``.venv/bin/python bench/bench_start_hold.py [--runs 20] [--busy 2] [--seconds 2]``.
Each run claims a ROS domain, starts ``flapper record`` and ``flapper sim --wait-for`` the
recorded data topics ``--wait-for-node flapper_recorder``, as ``sim_record.launch.py`` does
(alternately which first, the second up to a second later), lets the sim run ``--seconds``
of wall time after it reports the matches, stops the sim then the recorder with SIGINT,
and reads the bag: every data topic's first sequence number must be 1, nothing
lost, and the first ``/joint_states`` stamped 0.  ``--busy N`` runs N CPU-bound processes
beside it for the whole loop.  Prints one line per run and the totals; exit 1 if any run
missed its start.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import tempfile
import time

from flapper_ros.bag.format import read_metadata_yaml
from flapper_ros.bag.reader import read_messages
from flapper_ros.nodes.domains import claim_domain
from flapper_ros.system.children import start_child

DATA_TOPICS = ('/joint_states', '/flapper_sim/thrust', '/flapper_sim/mean_thrust', '/clock',
               '/diagnostics')
FLAPPER = str(Path(sys.executable).with_name('flapper'))


def one_run(work: Path, index: int, sim_first: bool, delay: float, seconds: float,
            real_time_factor: float) -> dict:
    """Record one run; return what its bag says about the start."""
    domain, lock = claim_domain()
    env = {'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'PYTHONUNBUFFERED': '1'}
    env = dict(os.environ, **env)
    bag = work / f'run{index}'
    sim_log, rec_log = work / f'run{index}.sim.log', work / f'run{index}.rec.log'
    sim_cmd = [FLAPPER, 'sim', '--wait-for', *DATA_TOPICS, '--wait-for-node', 'flapper_recorder',
               '--ros-args',
               '-p', f'real_time_factor:={real_time_factor!r}']
    rec_cmd = [FLAPPER, 'record', '-o', str(bag)]
    with lock, open(sim_log, 'w') as sim_out, open(rec_log, 'w') as rec_out:
        first, second = ((sim_cmd, sim_out), (rec_cmd, rec_out)) if sim_first else (
            (rec_cmd, rec_out), (sim_cmd, sim_out))
        procs = [start_child(first[0], env=env, stdout=first[1], stderr=subprocess.STDOUT)]
        time.sleep(delay)
        procs.append(start_child(second[0], env=env, stdout=second[1],
                                 stderr=subprocess.STDOUT))
        sim, rec = (procs[0], procs[1]) if sim_first else (procs[1], procs[0])
        deadline = time.monotonic() + 120.0
        while 'starting' not in sim_log.read_text():
            if time.monotonic() > deadline or sim.poll() is not None:
                break
            time.sleep(0.05)
        started = time.monotonic()
        while time.monotonic() - started < seconds:
            time.sleep(0.05)
        for proc in (sim, rec):
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=120)
    metadata = read_metadata_yaml(bag)
    first_sequence = json.loads(metadata.custom_data.get('flapper_ros.first_sequence', '{}'))
    lost = json.loads(metadata.custom_data.get('flapper_ros.lost', '{}'))
    first_stamp = None
    for message in read_messages(bag, ['/joint_states']):
        stamp = message.message.header.stamp
        first_stamp = stamp.sec * 10**9 + stamp.nanosec
        break
    return {
        'first_sequence': {t: first_sequence.get(t) for t in DATA_TOPICS},
        'lost': sum(lost.values()), 'messages': metadata.message_count,
        'first_stamp_ns': first_stamp, 'sim': sim.returncode, 'recorder': rec.returncode}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--busy', type=int, default=0, help='CPU-bound processes beside')
    parser.add_argument('--seconds', type=float, default=2.0,
                        help='wall seconds the sim runs in each')
    parser.add_argument('--real-time-factor', type=float, default=1.0)
    args = parser.parse_args()
    busy = [subprocess.Popen([sys.executable, '-c', 'while 1: pass'])
            for _ in range(args.busy)]
    failures = 0
    try:
        with tempfile.TemporaryDirectory(prefix='bench_start_hold_') as work:
            for index in range(args.runs):
                sim_first = index % 2 == 0
                delay = random.uniform(0.0, 1.0)
                result = one_run(Path(work), index, sim_first, delay, args.seconds,
                                 args.real_time_factor)
                ok = (all(s == 1 for s in result['first_sequence'].values())
                      and result['lost'] == 0 and result['first_stamp_ns'] == 0
                      and result['sim'] == 0 and result['recorder'] == 0)
                failures += not ok
                print(f'run {index:2d}: {"sim" if sim_first else "recorder"} first, other '
                      f'{delay:.2f} s later: {"ok" if ok else "MISSED"} {json.dumps(result)}',
                      flush=True)
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    print(f'{args.runs - failures} of {args.runs} runs started at step 0 with nothing '
          f'missing ({args.busy} busy processes beside)')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
