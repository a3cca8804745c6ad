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
``flapper demo``: simulate, record and analyse in one command; the paper's optimum from a bag.

The simulator (as fast as it can go) and the recorder run as child processes on a ROS domain
of their own, on the loopback only.  The simulator starts paused at ``b = 1`` and the first
``K_g`` (1.3, the paper's optimum, by default), its time held at 0 until DDS has matched the
recorder's subscriptions (``sim --wait-for``: the data topics are volatile, nothing is
replayed), so the bag starts at the first step; then it runs ``--periods`` actuation
periods, then its stiffness is set to the next ``K_g`` (2.6 by default) through its
parameter service, as ``ros2 param set`` would, and so on.  Then the simulator is
paused, the recorder is stopped with SIGINT (which finalizes the bag), and the bag is analysed:
the table shows each segment's mean thrust from the bag next to the model's.

The bag goes to a temporary directory, removed at the end, unless ``--output`` names one to keep.
Status 0 on success, 1 if a child process fails or the run does not complete, 2 for bad
options.  SIGINT or SIGTERM stop the run the same way (the bag finalized, the temporary
directory removed; status 130 or 143), and the children end with this process however it ends.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from flapper_ros.analysis.periods import analyze
from flapper_ros.cli import analyze as analysis_cli
from flapper_ros.cli.exits import FAILURE, run_command, SUCCESS
from flapper_ros.core.errors import FlapperError
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.nodes.calls import call_with_retry, CallError
from flapper_ros.nodes.domains import claim_domain
from flapper_ros.system.children import start_child
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import SetBool

SIM = '/flapper_sim'
K_G = (1.3, 2.6)
PERIODS = 8
# Longest wait for the children to come up, and for one segment to run [wall s].
STARTUP_TIMEOUT = 60.0
SEGMENT_TIMEOUT = 300.0
# The sim's topics the recorder records, with their subscribers (the recorder, and this
# process on ~/mean_thrust): the sim holds time at 0 until they are matched.
WAIT_FOR = ('/joint_states', f'{SIM}/thrust', f'{SIM}/mean_thrust:2', '/clock', '/diagnostics')
RECORDER = 'flapper_recorder'


class DemoError(FlapperError):
    """The demo run could not be completed; the message says which step failed."""


class Children:
    """The simulator and recorder processes; each is stopped with SIGINT and reaped."""

    def __init__(self, domain: int, log_dir: Path) -> None:
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        self.env.pop('ROS_STATIC_PEERS', None)
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *args: str) -> None:
        # `python -m flapper_ros.cli.main`, so it works wherever the scripts were installed.
        # A child of its own session, which ends with this process (SIGINT: the recorder
        # finalizes its bag); Ctrl-C reaches this process only, which stops them in order.
        with open(self.log_dir / f'{name}.log', 'w') as log:
            self.procs[name] = start_child(
                [sys.executable, '-m', 'flapper_ros.cli.main', *args], env=self.env, stdout=log,
                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def check(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise DemoError(f'the {name} exited with status {proc.returncode}:\n'
                                f'{self.log(name)}')

    def stop(self, name: str, timeout: float = 60.0) -> int:
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise DemoError(f'the {name} did not stop on SIGINT:\n{self.log(name)}') from None

    def stop_all(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is None:
                try:
                    self.stop(name, timeout=10.0)
                except DemoError:
                    pass

    def log(self, name: str) -> str:
        lines = (self.log_dir / f'{name}.log').read_text(errors='replace').splitlines()
        return '\n'.join(lines[-20:])

    def has_logged(self, name: str, text: str) -> bool:
        return text in (self.log_dir / f'{name}.log').read_text(errors='replace')


class Driver:
    """This process's ROS side: counts the sim's periods, pauses it, sets its stiffness."""

    def __init__(self, domain: int, children: Children) -> None:
        self.children = children
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('flapper_demo', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.periods = 0
        self.node.create_subscription(WrenchStamped, f'{SIM}/mean_thrust', self._count, 100)
        self.set_parameters = self.node.create_client(SetParameters, f'{SIM}/set_parameters')
        self.pause_client = self.node.create_client(SetBool, f'{SIM}/pause')

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def _count(self, msg: WrenchStamped) -> None:
        self.periods += 1

    def spin_until(self, done, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            self.children.check()
            if time.monotonic() > deadline:
                raise DemoError(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def wait_ready(self) -> None:
        """Wait for the sim's services and for the recorder's subscriptions to its topics."""
        self.spin_until(lambda: self.set_parameters.service_is_ready()
                        and self.pause_client.service_is_ready(), STARTUP_TIMEOUT,
                        'the simulator')
        # The rest is the sim's: it holds time at 0 until the recorder's subscriptions and
        # this node's ~/mean_thrust are matched (--wait-for, see run()), then runs once
        # resumed; the recorder gets its latched ~/parameters whenever it matches.

    def call(self, client, request, what: str):
        # Both of the demo's calls (pause, set a stiffness) may be sent again.
        try:
            return call_with_retry(client, request, executor=self.executor,
                                   deadline=STARTUP_TIMEOUT, idempotent=True,
                                   check=self.children.check)
        except CallError as err:
            raise DemoError(f'{what}: {err}') from None

    def pause(self, paused: bool) -> None:
        response = self.call(self.pause_client, SetBool.Request(data=paused), 'pause')
        if not response.success:
            raise DemoError(f'the simulator refused to {"pause" if paused else "run"}: '
                            f'{response.message}')

    def set_stiffness(self, stiffness: float) -> None:
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=stiffness)
        request = SetParameters.Request(parameters=[Parameter(name='stiffness', value=value)])
        result = self.call(self.set_parameters, request, 'set_parameters').results[0]
        if not result.successful:
            raise DemoError(f'the simulator rejected stiffness = {stiffness}: {result.reason}')

    def run_periods(self, count: int) -> None:
        target = self.periods + count
        self.spin_until(lambda: self.periods >= target, SEGMENT_TIMEOUT,
                        f'{count} periods of the simulator')


# The largest ROS domain id on Linux (the ROS 2 documentation, "The ROS_DOMAIN_ID").
MAX_DOMAIN_ID = 232


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='flapper demo', description='Simulate (faster than real time), record, analyse: '
        "the paper's optimum thrust, out of a bag.")
    p.add_argument('--kg', type=float, nargs='+', default=list(K_G), metavar='K_G',
                   help='dimensionless stiffnesses K_g to run in turn, at b = 1 '
                   f'(default: {" ".join(map(str, K_G))})')
    p.add_argument('--periods', type=int, default=PERIODS, metavar='N',
                   help=f'actuation periods per stiffness (default {PERIODS})')
    p.add_argument('--output', metavar='DIR', help='keep the bag in DIR (must not exist)')
    p.add_argument('--json', metavar='FILE', help='also write the analysis as JSON')
    p.add_argument('--plot', metavar='DIR', help='also write the figures into DIR')
    p.add_argument('--report', metavar='FILE', help='also write an HTML report')
    p.add_argument('--domain-id', type=int, metavar='N',
                   help='ROS domain for the run (default: a free one, 1..100)')
    return p


def run(args: argparse.Namespace, work: Path) -> Path:
    """Run the simulator and the recorder; return the bag."""
    base = FlapperConfig()
    stiffnesses = [base.with_dimensionless(1.0, k).stiffness for k in args.kg]
    bag = Path(args.output) if args.output else work / 'demo_bag'
    if bag.exists():
        raise DemoError(f'{bag} exists; give --output a new directory')
    lock = None
    domain = args.domain_id
    if domain is None:
        domain, lock = claim_domain()
    children = Children(domain, work)
    driver = None
    try:
        kept = '' if args.output else ' (removed at the end: --output DIR keeps the bag)'
        say(f'ROS domain {domain}; recording into {bag}; logs in {work}{kept}')
        children.start('recorder', 'record', '-o', str(bag))
        # Held at time 0 until the recorder is matched on every topic it records from the
        # sim (and this process on ~/mean_thrust, which counts the periods): the bag starts
        # at the first step, whichever process DDS matches first (the topics are volatile).
        children.start('sim', 'sim', '--paused', '--wait-for', *WAIT_FOR,
                       '--wait-for-node', RECORDER, '--wait-timeout', f'{STARTUP_TIMEOUT:g}',
                       '--ros-args', '-p',
                       'real_time_factor:=0.0', '-p', f'stiffness:={stiffnesses[0]!r}')
        driver = Driver(domain, children)
        driver.wait_ready()
        for index, (k, stiffness) in enumerate(zip(args.kg, stiffnesses)):
            say(f'segment {index}: b = 1, K_g = {k:g} (stiffness {stiffness:.6g} N m/rad), '
                f'{args.periods} periods')
            if index:
                driver.set_stiffness(stiffness)
            else:
                driver.pause(False)
            driver.run_periods(args.periods)
        driver.pause(True)
        if children.stop('recorder') != 0:
            raise DemoError(f'the recorder failed:\n{children.log("recorder")}')
        children.stop('sim')
    finally:
        if driver is not None:
            driver.close()
        children.stop_all()
        if lock is not None:
            lock.close()
    return bag


def say(text: str) -> None:
    sys.stderr.write(f'demo: {text}\n')


def optimum_line(analysis) -> str:
    """Say what the bag gives at the paper's optimum (b = 1, K_g = 1.3), if it was run."""
    for s in analysis.segments:
        config = s.config
        if (config is not None and s.mean_thrust is not None and config.medium == 'granular'
                and abs(config.b - 1.0) < 1e-9 and abs(config.K - 1.3) < 1e-6):
            model = s.model_mean_thrust
            return (f"At the paper's optimum, b = 1 and K_g = 1.3, the bag gives F = "
                    f'{s.dimensionless(s.mean_thrust):.4f} ({s.mean_thrust:.4f} N); '
                    f'the model {s.dimensionless(model):.4f} ({model:.4f} N).\n')
    return ''


def _run(args: argparse.Namespace) -> int:
    analysis_cli.check_outputs(json=args.json, plot=args.plot, report=args.report,
                               bag=args.output)
    with tempfile.TemporaryDirectory(prefix='flapper_demo_') as work:
        bag = run(args, Path(work))
        say('analysing the bag')
        analysis = analyze(bag)
        sys.stdout.write(analysis.table())
        sys.stdout.write(optimum_line(analysis))
        files = analysis_cli.outputs(analysis, json=args.json, plot=args.plot,
                                     report=args.report)
        if not analysis_cli.write_files(files, 'flapper demo', plot=args.plot):
            return FAILURE
    if args.output:
        say(f'the bag is kept in {args.output}; `flapper analyze {args.output}` analyses it '
            'again, `flapper replay` plays it')
    return SUCCESS


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.periods < 2:
        parser().error(f'--periods must be >= 2, got {args.periods}')
    if any(not k > 0.0 for k in args.kg):
        parser().error('every K_g must be > 0')
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        # Fast DDS maps a domain onto UDP ports 7400 + 250 id + ...: beyond 232 they pass
        # 65535, and the nodes fail with raw DDS errors.
        parser().error(f'--domain-id must be in 0..{MAX_DOMAIN_ID} (ROS 2 on Linux), got '
                       f'{args.domain_id}')
    return run_command('flapper demo', lambda: _run(args))


if __name__ == '__main__':
    sys.exit(main())
