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
How much the ``recorder`` takes and loses, against a bare subscriber and the bare writer.

Run ``.venv/bin/python bench/bench_recorder.py [--seconds 5] [--rates 1000,2000,...]
[--unpaced-seconds 20] [--busy 2]``, or ``... --blast 20000,40000,60000,0 [--seconds 10]``
for case 6 alone.
Every case runs the measured process and a publisher as separate processes and reads the
measured process's CPU from /proc over the publishing window [cores].

- baseline: a bare rclpy node with a raw subscription per topic that only counts (one message
  per executor round, as a plain rclpy node takes them);
- recorder: ``recorder`` writing the bag; its log gives what it received, wrote and lost.

1. Publisher in another process (``test/topic_publisher.py``): per tick ``joint_states``,
   ``~/thrust`` and ``/clock``, every 10th ``~/mean_thrust``, every 100th ``/diagnostics``,
   at each tick rate of ``--rates`` until the recorder loses something.  The highest rate it
   records with nothing lost is the figure asked for; if the publisher cannot reach a rate,
   the rate it did reach is shown (then the limit is the publisher's, not the recorder's).
2. The ``sim`` node publishing at 1 kHz in real time for ``--seconds``: every message of
   both topics recorded?  The sim is paused before the recorder stops, so all it published
   must be in the bag.
3. The ``sim`` unpaced (``real_time_factor`` 0) at 100 Hz and 1 kHz for
   ``--unpaced-seconds`` beside the recorder, which it never outruns (flow_control): the
   messages per second the recorder sustains, nothing lost (counted from the bag; every
   ``joint_states`` stamp on the grid, none missing), and the real-time factor that gives.
   ``--busy N`` runs N CPU-bound processes beside them meanwhile.  ``--against CHECKOUT``
   runs each rate a second time with the sim and the recorder of another checkout (the
   code before a change), for a before-and-after measured in one run.
4. The same messages (those of the 1 kHz bag) written straight through ``mcap.writer.Writer``
   in one process, the limit of this stack, and through the bag writer the recorder uses
   (``BagWriter.write`` one by one and ``write_many`` per batch of 100).
5. Summary: what ``flapper record`` sustained unpaced, nothing lost, against the bare
   Writer's rate of case 4 (the limit of this stack), per second of wall time and per
   second of the recorder's CPU (what the load leaves it aside), with the load average.
6. ``--blast RATES``: what the recorder sustains when the sim is not the limit.
   ``--publishers`` bare publisher processes (default 2, each on topics of its own: one
   ``/joint_states`` and ``~/thrust``, the other ``/clock`` and ``~/mean_thrust``) publish
   the sim's messages, serialised beforehand (:class:`SimMessages`, a ring of 1000), through
   the C publish, at each total rate of ``RATES`` [msgs/s; 0: as fast as they can] for
   ``--seconds``, held back by the sim's own flow control (:class:`RecorderGate`: never a
   window ahead of the recorder's progress), so nothing may be lost; the recorder's CPU and
   the publishers' over the window, what it recorded and lost, and the ratio to the bare
   Writer writing the same messages (case 4, on the fastest run's bag).  When the
   publishers reach less than asked, the row says whether they waited for the recorder
   (then it is the limit) or not (then they are).

The machine may be shared: each ratio is to the baseline measured right before it.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time

from bench_dds_burst import claim_clean_domain

BIN = Path(sys.executable).parent
PUBLISHER = Path(__file__).resolve().parents[1] / 'test' / 'topic_publisher.py'
TICK = os.sysconf('SC_CLK_TCK')
DATA_TOPICS = ('/joint_states', '/flapper_sim/thrust', '/flapper_sim/mean_thrust', '/clock',
               '/diagnostics')

BASELINE = textwrap.dedent("""
    import json, signal
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    types = {'/joint_states': JointState, '/flapper_sim/thrust': WrenchStamped,
             '/flapper_sim/mean_thrust': WrenchStamped, '/clock': Clock,
             '/diagnostics': DiagnosticArray}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    node = rclpy.create_node('bare_subscriber')
    received = dict.fromkeys(types, 0)
    lost = dict.fromkeys(types, 0)
    last = {}
    def counter(topic):
        def count(data, info):
            received[topic] += 1
            seq = info['publication_sequence_number']
            if topic in last and seq > last[topic] + 1:
                lost[topic] += seq - last[topic] - 1
            last[topic] = seq
        return count
    for topic, kind in types.items():
        node.create_subscription(kind, topic, counter(topic), QoSProfile(depth=10000),
                                 raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print('subscribed', flush=True)
    while not stop:
        executor.spin_once(timeout_sec=0.1)
    print('received: ' + json.dumps(received), flush=True)
    print('lost: ' + json.dumps(lost), flush=True)
    """)


BLAST = textwrap.dedent("""
    import json, sys, threading, time
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from flapper_ros.core.stepping import Wrench
    from flapper_ros.nodes.dds_profile import use_writer_profile
    from flapper_ros.nodes.flow_control import PROGRESS_TOPIC, RecorderGate
    from flapper_ros.nodes.rclpy_internals import raw_publisher
    from flapper_ros.nodes.sim_messages import SimMessages
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    name, rate, seconds = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    topics = sys.argv[4].split(',')
    RING = 1000
    messages = SimMessages('flapper_base')
    make = {'/joint_states': (JointState, lambda k: messages.joints(
                k * 1000000, ('hinge', 'drive'), [1e-3 * k, 0.0], [0.5, 0.1], [0.2, -0.3])),
            '/flapper_sim/thrust': (WrenchStamped, lambda k: messages.wrench(
                k * 1000000, Wrench(1e-3 * k, 0.5, 0.25))),
            '/flapper_sim/mean_thrust': (WrenchStamped, lambda k: messages.wrench(
                k * 1000000, Wrench(-1e-3 * k, 0.5, 0.25))),
            '/clock': (Clock, lambda k: messages.clock(k * 1000000))}
    # The sim's own writer profile (nodes/sim.py): these publishers stand in for it.
    profile = use_writer_profile()
    rclpy.init()
    node = rclpy.create_node(name)
    if profile is not None:
        profile.unlink(missing_ok=True)
    gate = RecorderGate(node, lambda: None)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    def spin():
        try:
            executor.spin()
        except (ExternalShutdownException, rclpy.executors.ShutdownException):
            pass
    spinner = threading.Thread(target=spin)
    spinner.start()
    qos = QoSProfile(depth=10000)
    publishers = [node.create_publisher(make[t][0], t, qos) for t in topics]
    rings = [[make[t][1](k) for k in range(RING)] for t in topics]
    publish = [raw_publisher(p) for p in publishers]
    while any(p.get_subscription_count() < 1 for p in publishers) or (
            node.count_publishers(PROGRESS_TOPIC) < 1):
        time.sleep(0.01)
    time.sleep(0.5)  # the recorder's progress heard: it says it every 0.1 s
    print('publishing', flush=True)
    sets_per_s = rate / len(topics)
    sent = waits = 0
    start = time.monotonic()
    end = start + seconds
    while True:
        now = time.monotonic()
        if now >= end:
            break
        due = int((now - start) * sets_per_s) - sent if rate > 0 else 100
        allowed = gate.steps(max(due, 0), 1, 1) if due > 0 else 0
        if allowed == 0:
            waits += due > 0
            time.sleep(0.0002)
            continue
        for k in range(sent, sent + allowed):
            i = k % RING
            for send, ring in zip(publish, rings):
                send(ring[i])
        gate.count([(p, None) for p in publishers for _ in range(allowed)])
        sent += allowed
    elapsed = time.monotonic() - start
    acked = all(p.wait_for_all_acked(Duration(seconds=60)) for p in publishers)
    print('done: ' + json.dumps({'published': {t: sent for t in topics}, 'elapsed': elapsed,
                                 'waits': waits, 'acked': acked}), flush=True)
    rclpy.try_shutdown()
    spinner.join()
    node.destroy_node()
    """)


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def wait_line(path: Path, pattern: str, proc: subprocess.Popen, timeout: float = 60.0):
    """Wait until the file at ``path`` has a line matching ``pattern``; return the match."""
    end = time.monotonic() + timeout
    while True:
        match = re.search(pattern, path.read_text())
        if match:
            return match
        if proc.poll() is not None or time.monotonic() > end:
            raise SystemExit(f'{proc.args} never logged {pattern!r}:\n{path.read_text()}')
        time.sleep(0.01)


def last_json(path: Path, label: str) -> dict[str, int]:
    return json.loads(re.findall(rf'\b{label}: (\{{.*\}})', path.read_text())[-1])


class Case:
    """A measured process (recorder or baseline) with its log file."""

    def __init__(self, command: list[str], log: Path, env: dict[str, str], ready: str) -> None:
        self.log = log
        self._handle = open(log, 'w')
        self.proc = subprocess.Popen(command, env=env, stdout=self._handle,
                                     stderr=subprocess.STDOUT)
        self._ready = ready

    def wait_ready(self) -> None:
        wait_line(self.log, self._ready, self.proc)

    def stop(self) -> tuple[dict[str, int], dict[str, int]]:
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=120)
        self._handle.close()
        return last_json(self.log, 'received'), last_json(self.log, 'lost')


def run_publisher(case: Case, rate: float, seconds: float, env, work: Path) -> dict:
    """Publish at ``rate`` ticks/s for ``seconds`` to ``case``; measure its CPU meanwhile."""
    log = work / 'publisher.log'
    with open(log, 'w') as handle:
        publisher = subprocess.Popen(
            [sys.executable, str(PUBLISHER), '--rate', str(rate), '--count',
             str(int(rate * seconds)), '--subscribers', '1'], env=env, stdout=handle,
            stderr=subprocess.STDOUT)
        wait_line(log, r'^publishing$', publisher)
        cpu0, wall0 = cpu_seconds(case.proc.pid), time.monotonic()
        match = wait_line(log, r'published: (\{.*\})', publisher, timeout=seconds * 10 + 60)
        published = json.loads(match.group(1))
        cpu = (cpu_seconds(case.proc.pid) - cpu0) / (time.monotonic() - wall0)
        publisher.wait(timeout=60)
    elapsed = float(re.search(r'elapsed: ([\d.]+)', log.read_text()).group(1))
    received, lost = case.stop()
    total = sum(published.values())
    return {'published': published, 'received': received, 'lost': sum(lost.values()),
            'missed': sum(published[t] - received.get(t, 0) for t in published),
            'rate': total / elapsed, 'cpu': cpu, 'tick_rate': int(rate * seconds) / elapsed}


def command(name: str, root: Path | None = None) -> list[str]:
    """
    Return the command of the executable ``name`` (``sim``, ``recorder``), or from ``root``.

    ``root``: another checkout of flapper_ros (``--against``), whose package is imported in
    place of the installed (editable) one, for a before-and-after in one run.
    """
    if root is None:
        return [str(BIN / name)]
    return [sys.executable, '-c', textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(root)!r})
        sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f)]
        sys.argv[0] = {name!r}
        from flapper_ros.nodes.{name} import main
        sys.exit(main())
        """)]


def recorder_case(work: Path, env, name: str, root: Path | None = None) -> Case:
    return Case([*command('recorder', root), '-o', str(work / name)], work / f'{name}.log',
                env, r'recording .* into')


def sweep(rates: list[float], seconds: float, env, work: Path) -> None:
    print('1. publisher in another process (test/topic_publisher.py), '
          f'{seconds:g} s per rate')
    print('   (missed: published but not received by the end; lost: what the recorder counted '
          'as lost)')
    print(f'   {"ticks/s asked":>13} {"reached":>8} {"msgs/s":>8} | {"baseline CPU":>12} '
          f'{"missed":>6} | {"recorder CPU":>12} {"lost":>5} {"missed":>6} {"CPU ratio":>9}')
    best = None
    for rate in rates:
        base = run_publisher(Case([sys.executable, '-c', BASELINE], work / 'baseline.log',
                                  env, '^subscribed$'), rate, seconds, env, work)
        case = recorder_case(work, env, f'sweep_{int(rate)}')
        result = run_publisher(case, rate, seconds, env, work)
        shutil.rmtree(work / f'sweep_{int(rate)}', ignore_errors=True)
        clean = result['lost'] == 0 and result['missed'] == 0
        print(f'   {rate:13.0f} {result["tick_rate"]:8.0f} {result["rate"]:8.0f} | '
              f'{base["cpu"]:12.3f} {base["missed"]:6d} | '
              f'{result["cpu"]:12.3f} {result["lost"]:5d} {result["missed"]:6d} '
              f'{result["cpu"] / max(base["cpu"], 1e-9):9.2f}')
        if not clean:
            break
        best = result
    if best is None:
        print('   the recorder lost messages at every rate tried')
    else:
        print(f'   highest rate recorded with nothing lost: {best["rate"]:.0f} msgs/s '
              f'({best["tick_rate"]:.0f} ticks/s), recorder at {best["cpu"]:.2f} core')


def simulator(seconds: float, env, work: Path) -> None:
    print(f'2. sim at 1 kHz in real time, {seconds:g} s')
    sim_log = work / 'sim.log'
    with open(sim_log, 'w') as handle:
        sim = subprocess.Popen([str(BIN / 'sim'), '--paused', '--ros-args', '-p',
                                'publish_rate:=1000.0'], env=env, stdout=handle,
                               stderr=subprocess.STDOUT)
    case = recorder_case(work, env, 'sim')
    try:
        for topic in ('/joint_states', '/flapper_sim/thrust'):
            wait_line(case.log, f'recording {topic} ', case.proc)
        pause = [str(BIN / 'python'), '-c', textwrap.dedent("""
            import sys, rclpy
            from std_srvs.srv import SetBool
            rclpy.init()
            node = rclpy.create_node('bench_pause')
            client = node.create_client(SetBool, '/flapper_sim/pause')
            client.wait_for_service(timeout_sec=30)
            future = client.call_async(SetBool.Request(data=sys.argv[1] == 'pause'))
            rclpy.spin_until_future_complete(node, future, timeout_sec=30)
            print(future.result().message)
            """)]
        subprocess.run([*pause, 'run'], env=env, check=True, capture_output=True, timeout=60)
        cpu0, wall0 = cpu_seconds(case.proc.pid), time.monotonic()
        time.sleep(seconds)
        cpu = (cpu_seconds(case.proc.pid) - cpu0) / (time.monotonic() - wall0)
        subprocess.run([*pause, 'pause'], env=env, check=True, capture_output=True, timeout=60)
        time.sleep(1.0)  # let the last messages arrive before the stop
        received, lost = case.stop()
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=60)
    from flapper_ros.bag.format import read_metadata_yaml
    from flapper_ros.bag.reader import read_messages
    metadata = read_metadata_yaml(work / 'sim')
    times: dict[str, list[int]] = {}
    for message in read_messages(work / 'sim', ['/joint_states', '/flapper_sim/thrust'],
                                 decode=False):
        times.setdefault(message.topic, []).append(message.log_time)
    for topic, stamps in sorted(times.items()):
        span = (stamps[-1] - stamps[0]) / 1e9
        print(f'   {topic}: {len(stamps)} messages over {span:.2f} s of receive time, '
              f'{(len(stamps) - 1) / span:.0f} per second')
    written = {t: n for t, n in metadata.message_counts.items() if t in received}
    print(f'   lost {sum(lost.values())}; received == written: {received == written}; '
          f'recorder CPU {cpu:.3f} core while the sim ran')


def call_pause(env, paused: bool) -> None:
    """Pause or resume the sim through its ~/pause service."""
    done = subprocess.run([str(BIN / 'python'), '-c', PAUSE, 'pause' if paused else 'run'],
                          env=env, capture_output=True, text=True, timeout=120)
    # The answer counts: Fast DDS's shared-memory transport at times crashes (SIGBUS) as the
    # client process exits, after it printed the sim's answer.
    if 'paused' not in done.stdout and 'running' not in done.stdout:
        raise SystemExit(f'~/pause gave no answer (exit {done.returncode}): {done.stderr}')


PAUSE = textwrap.dedent("""
    import sys, rclpy
    from std_srvs.srv import SetBool
    rclpy.init()
    node = rclpy.create_node('bench_pause')
    client = node.create_client(SetBool, '/flapper_sim/pause')
    client.wait_for_service(timeout_sec=60)
    future = client.call_async(SetBool.Request(data=sys.argv[1] == 'pause'))
    rclpy.spin_until_future_complete(node, future, timeout_sec=60)
    print(future.result().message)
    """)


def unpaced(rate: float, seconds: float, env, work: Path,
            root: Path | None = None) -> tuple[Path, float, float]:
    """
    Record the unpaced sim at ``rate`` Hz for ``seconds`` of wall time.

    :param root: run the sim and the recorder of this checkout instead (``--against``).
    :return: the bag, the messages per second recorded, and per recorder CPU second.
    """
    from flapper_ros.bag.format import read_metadata_yaml
    from flapper_ros.bag.reader import read_messages
    name = f'unpaced_{int(rate)}' + ('' if root is None else '_against')
    if root is not None:
        print(f'   {root}:')
    case = recorder_case(work, env, name, root)
    case.wait_ready()
    with open(work / f'{name}_sim.log', 'w') as handle:
        # The hold makes the first state wait for the recorder's readers: a paused sim
        # publishes it once, and a reader matched a moment later would never see it.
        sim = subprocess.Popen([*command('sim', root), '--paused', '--wait-for', '/joint_states',
                                '/flapper_sim/thrust', '/clock', '--wait-for-node',
                                'flapper_recorder', '--ros-args', '-p',
                                'real_time_factor:=0.0', '-p', f'publish_rate:={rate}'],
                               env=env, stdout=handle, stderr=subprocess.STDOUT)
    try:
        for topic in ('/joint_states', '/flapper_sim/thrust', '/clock'):
            wait_line(case.log, f'first message on {topic} ', case.proc, timeout=120)
        try:
            wait_line(work / f'{name}_sim.log', 'is recording', sim, timeout=30)
        except SystemExit:
            print('   (the sim never said it waits for the recorder: no flow control)')
        started_ns = time.time_ns()
        call_pause(env, False)
        wall0, cpu0 = time.monotonic(), cpu_seconds(case.proc.pid)
        sim_cpu0 = cpu_seconds(sim.pid)
        time.sleep(seconds)
        call_pause(env, True)
        wall = time.monotonic() - wall0
        cpu = (cpu_seconds(case.proc.pid) - cpu0) / wall
        sim_cpu = (cpu_seconds(sim.pid) - sim_cpu0) / wall
        time.sleep(1.0)
        received, lost = case.stop()
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=60)
        if case.proc.poll() is None:
            # The run failed (the sim never started publishing, say): leave no recorder.
            case.proc.kill()
            case.proc.wait()
    bag = work / name
    metadata = read_metadata_yaml(bag)
    period = round(1e9 / rate)
    stamps = []
    times = []
    for message in read_messages(bag, ['/joint_states']):
        stamp = message.message.header.stamp
        stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
        times.append(message.log_time)
    on_grid = stamps == [stamps[0] + i * period for i in range(len(stamps))]
    # What came in while the sim ran (the first message, its state at start, came before).
    resumed = [t for t in times if t >= started_ns]
    data = sum(n for t, n in metadata.message_counts.items() if t in DATA_TOPICS)
    rate_in = data / wall
    simulated = (stamps[-1] - stamps[0]) / 1e9
    print(f'   {rate:6.0f} Hz: {data} messages of the data topics in the {wall:.1f} s run, '
          f'{rate_in:.0f} msgs/s; {simulated:.1f} s simulated, {simulated / wall:.1f}x '
          f'real time; lost {sum(lost.values())}; joint_states from stamp '
          f'{stamps[0] / 1e9:g} s on the grid, none missing: {on_grid} '
          f'({len(resumed)} received during the run)')
    # On a shared machine each process gets what the load leaves it: the messages per CPU
    # second are what an idle core would sustain.
    # And per simulated second: what a run costs whatever the load made of the wall's.
    print(f'            recorder {cpu:.2f} core, {rate_in / max(cpu, 1e-9):.0f} msgs per CPU '
          f'second, {1e3 * cpu * wall / simulated:.1f} ms per simulated second; sim '
          f'{sim_cpu:.2f} core, {1e3 * sim_cpu * wall / simulated:.1f} ms per simulated second')
    return bag, rate_in, rate_in / max(cpu, 1e-9)


def stack_limit(bag: Path) -> float:
    """Write the bag's messages straight through mcap's Writer, and through BagWriter."""
    import io
    from flapper_ros.bag import BagWriter
    from flapper_ros.bag.format import read_metadata_yaml
    from flapper_ros.bag.reader import read_messages
    from mcap.writer import CompressionType, Writer
    metadata = read_metadata_yaml(bag)
    messages = [(m.topic, m.data, m.log_time, m.publish_time)
                for m in read_messages(bag, None, decode=False)]
    count = len(messages)
    print(f'4. the {count} messages of {bag.name} written in this process')
    writer = Writer(io.BytesIO(), chunk_size=768 * 1024, compression=CompressionType.NONE)
    writer.start(profile='ros2', library='bench')
    schema = writer.register_schema('x', 'ros2msg', b'')
    channels = {t.name: writer.register_channel(t.name, 'cdr', schema) for t in metadata.topics}
    start = time.perf_counter()
    for topic, data, log_time, publish_time in messages:
        writer.add_message(channels[topic], log_time, data, publish_time)
    writer.finish()
    bare = count / (time.perf_counter() - start)
    print(f'   mcap.writer.Writer.add_message: {bare:9.0f} msgs/s')
    for kind in ('write', 'write_many')[:2 if hasattr(BagWriter, 'write_many') else 1]:
        target = BagWriter(bag.parent / f'{bag.name}_{kind}', chunk_interval=1.0)
        target.create()
        for topic in metadata.topics:
            target.add_topic(topic)
        start = time.perf_counter()
        if kind == 'write':
            for topic, data, log_time, publish_time in messages:
                target.write(topic, data, log_time, publish_time)
        else:
            for k in range(0, count, 100):
                batch = messages[k:k + 100]
                for topic in {m[0] for m in batch}:
                    target.write_many(topic, [(d, lt, pt) for t, d, lt, pt in batch
                                              if t == topic])
        target.close()
        rate = count / (time.perf_counter() - start)
        print(f'   BagWriter.{kind + ":":<11} {rate:9.0f} msgs/s, {rate / bare:.2f}x the '
              'bare Writer')
    return bare


BLAST_TOPICS = ('/joint_states,/flapper_sim/thrust', '/clock,/flapper_sim/mean_thrust')


def blast(rate: float, publishers: int, seconds: float, env, work: Path) -> dict:
    """Feed the recorder from bare publishers at ``rate`` msgs/s in all, flow-controlled."""
    name = f'blast_{int(rate)}'
    case = Case([str(BIN / 'recorder'), '-o', str(work / name), '/joint_states',
                 '/flapper_sim/thrust', '/clock', '/flapper_sim/mean_thrust'],
                work / f'{name}.log', env, r'recording .* into')
    case.wait_ready()
    procs, logs = [], []
    try:
        for k in range(publishers):
            logs.append(work / f'{name}_pub{k}.log')
            with open(logs[-1], 'w') as handle:
                procs.append(subprocess.Popen(
                    [sys.executable, '-c', BLAST, f'bench_blast_{k}', str(rate / publishers),
                     str(seconds), BLAST_TOPICS[k % len(BLAST_TOPICS)]],
                    env=env, stdout=handle, stderr=subprocess.STDOUT))
        for proc, log in zip(procs, logs):
            wait_line(log, r'(?m)^publishing$', proc, timeout=120)
        cpu0, wall0 = cpu_seconds(case.proc.pid), time.monotonic()
        pub0 = [cpu_seconds(p.pid) for p in procs]
        done = [json.loads(wait_line(log, r'done: (\{.*\})', proc, timeout=seconds * 10 + 120)
                           .group(1)) for proc, log in zip(procs, logs)]
        wall = time.monotonic() - wall0
        cpu = (cpu_seconds(case.proc.pid) - cpu0) / wall
        pub_cpu = sum(cpu_seconds(p.pid) - c for p, c in zip(procs, pub0)) / wall
        for proc in procs:
            proc.wait(timeout=60)
        received, lost = case.stop()
    finally:
        # A run that failed (a publisher that never started, say) leaves no process behind.
        for proc in [*procs, case.proc]:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    published = {t: n for d in done for t, n in d['published'].items()}
    elapsed = max(d['elapsed'] for d in done)
    total = sum(published.values())
    return {'bag': work / name, 'published': total, 'rate': total / elapsed,
            'recorded': sum(received.get(t, 0) for t in published) / elapsed,
            'lost': sum(lost.values()),
            'missed': sum(n - received.get(t, 0) for t, n in published.items()),
            'cpu': cpu, 'pub_cpu': pub_cpu, 'waits': sum(d['waits'] for d in done)}


def blasts(rates: list[float], publishers: int, seconds: float, env, work: Path) -> None:
    print(f'6. {publishers} bare publishers, flow-controlled, into the recorder, '
          f'{seconds:g} s per rate')
    print(f'   {"asked":>7} {"reached":>8} {"recorded":>9} {"lost":>5} {"missed":>6} | '
          f'{"recorder CPU":>12} {"msgs/CPU s":>10} | {"publishers CPU":>14} {"waited":>6}')
    runs = []
    for rate in rates:
        run = blast(rate, publishers, seconds, env, work)
        runs.append(run)
        asked = f'{rate:7.0f}' if rate > 0 else '    max'
        print(f'   {asked} {run["rate"]:8.0f} {run["recorded"]:9.0f} {run["lost"]:5d} '
              f'{run["missed"]:6d} | {run["cpu"]:12.2f} '
              f'{run["recorded"] / max(run["cpu"], 1e-9):10.0f} | {run["pub_cpu"]:14.2f} '
              f'{"yes" if run["waits"] else "no":>6}')
    clean = [r for r in runs if r['lost'] == 0 and r['missed'] == 0]
    if not clean:
        print('   the recorder lost messages at every rate tried')
        return
    best = max(clean, key=lambda r: r['recorded'])
    bare = stack_limit(best['bag'])
    print(f'   highest rate recorded with nothing lost: {best["recorded"]:.0f} msgs/s '
          f'({best["recorded"] / bare:.2f}x the bare Writer), recorder at {best["cpu"]:.2f} '
          f'core, {best["recorded"] / max(best["cpu"], 1e-9):.0f} msgs per CPU second '
          f'({best["recorded"] / max(best["cpu"], 1e-9) / bare:.2f}x); load average '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores')
    for run in runs:
        shutil.rmtree(run['bag'], ignore_errors=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='publishing time per case')
    parser.add_argument('--rates', default='1000,2000,3000,4000,6000,8000',
                        help='publisher tick rates to try [1/s], comma-separated')
    parser.add_argument('--unpaced-seconds', type=float, default=20.0,
                        help='wall time of each unpaced recording [s]')
    parser.add_argument('--busy', type=int, default=0,
                        help='CPU-bound processes beside the unpaced recordings')
    parser.add_argument('--only-unpaced', action='store_true',
                        help='run only cases 3 and 4')
    parser.add_argument('--blast', metavar='RATES',
                        help='run only case 6 at these total rates [msgs/s, 0: as fast as '
                             'the publishers can], comma-separated, e.g. 20000,40000,60000,0')
    parser.add_argument('--against', type=Path, metavar='CHECKOUT',
                        help='case 3 also with the sim and recorder of another checkout of '
                             'flapper_ros (e.g. `git worktree add /tmp/before main`), '
                             'each rate run after this one: before and after in one run')
    parser.add_argument('--publishers', type=int, default=2,
                        help='bare publisher processes in case 6 (1 or 2)')
    args = parser.parse_args()
    # A domain no killed process left a shared-memory port in (bench_dds_burst.stale_ports).
    domain, lock = claim_clean_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    work = Path(tempfile.mkdtemp(prefix='bench_recorder_'))
    try:
        if args.blast:
            blasts([float(r) for r in args.blast.split(',')], args.publishers, args.seconds,
                   env, work)
            return 0
        if not args.only_unpaced:
            sweep([float(r) for r in args.rates.split(',')], args.seconds, env, work)
            simulator(2 * args.seconds, env, work)
        print(f'3. sim unpaced beside the recorder, {args.unpaced_seconds:g} s each, '
              f'{args.busy} busy processes beside them')
        busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                for _ in range(args.busy)]
        try:
            runs = []
            for rate in (100.0, 1000.0):
                runs.append(unpaced(rate, args.unpaced_seconds, env, work))
                if args.against:
                    unpaced(rate, args.unpaced_seconds, env, work, args.against)
        finally:
            for proc in busy:
                proc.kill()
                proc.wait()
        bare = stack_limit(runs[-1][0])
        print('5. flapper record against the limit of the stack, nothing lost (load average '
              f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)')
        for rate, (_, recorded, per_cpu) in zip((100, 1000), runs):
            print(f'   {rate:4d} Hz: {recorded:6.0f} msgs/s recorded ({recorded / bare:.2f}x '
                  f'the bare Writer), {per_cpu:6.0f} per recorder CPU second '
                  f'({per_cpu / bare:.2f}x)')
    finally:
        shutil.rmtree(work, ignore_errors=True)
        lock.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
