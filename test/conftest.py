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
Shared fixtures: an isolated ROS domain per test, and node processes that are always reaped.

Every process a test starts, and the test's own rclpy context, talk only on the loopback
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and on a domain id that no other test run on
this machine holds at the same time: ids are claimed with a lock file, so parallel runs of
the suite cannot hear each other.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess

from executables import executable as find_executable
import pytest

# The test process itself must stay on the loopback too; rclpy reads this at init.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)


@pytest.fixture
def ros_domain():
    """Claim a ROS domain id that no other process on this machine holds; yield it."""
    from flapper_ros.nodes.domains import claim_domain

    domain, lock = claim_domain()
    with lock:
        yield domain


@pytest.fixture
def ros_env(ros_domain) -> dict[str, str]:
    """Environment for a child process: this test's domain, discovery on localhost only."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    # A child that crashes (SIGSEGV, SIGABRT) writes each of its threads' Python stacks into
    # its log, which a failing test's report shows (pytest_runtest_makereport).
    env['PYTHONFAULTHANDLER'] = '1'
    return env


@pytest.fixture(scope='session')
def participant_profile() -> None:
    """
    Load the package's DDS participant profile into this process, once (dds_profile).

    Its participants announce themselves every 0.5 s, not every 3 s: a node started after
    the test's probe, which missed the probe's first answer, waited for the next one, 3 s
    late (3 or 6 starts in 10 of a sim).  Fast DDS reads the profile as the process makes
    its first participant, so a context of its own makes one here; the variable is gone
    again before a test starts a child, which chooses its own.
    """
    import rclpy
    from rclpy.context import Context
    from flapper_ros.nodes import dds_profile
    from flapper_ros.nodes.domains import claim_domain

    path = dds_profile.use_participant_profile()
    if path is None:
        return  # a profile of the user's, or another middleware
    try:
        domain, lock = claim_domain()
        with lock:
            context = Context()
            rclpy.init(context=context, domain_id=domain)
            try:
                rclpy.create_node('profile_loader', context=context).destroy_node()
            finally:
                rclpy.try_shutdown(context=context)
    finally:
        os.environ.pop(dds_profile.PROFILE_VARIABLES[0], None)
        path.unlink(missing_ok=True)


@pytest.fixture
def rclpy_context(ros_domain, participant_profile):
    """Yield an initialised rclpy context on this test's domain; shut it down afterwards."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def probe(request, rclpy_context):
    """
    Yield the test module's probe node (probes.py), closed afterwards.

    A module names its kind as ``PROBE``, a callable of the rclpy context (a class of
    probes.py, or one of its own built on them); without one it is a :class:`probes.SimProbe`.
    """
    import probes

    made = getattr(request.module, 'PROBE', probes.SimProbe)(rclpy_context)
    try:
        yield made
    finally:
        made.close()


@pytest.fixture
def spawn(request, ros_env, tmp_path):
    """
    Start a command as a child process in this test's ROS domain; every one is reaped.

    ``spawn('sim', '--ros-args', '-p', 'x:=1')`` runs the installed executable ``sim`` (found
    as ``ros2 run`` or a shell would, see executables.py); its stdout and stderr go to a log
    file in ``tmp_path``; a failing test's report ends with each log's last lines.
    """
    started: list[subprocess.Popen] = []
    request.node.stash[SPAWNED] = started

    def start(executable: str, *args: str, env: dict | None = None,
              **popen) -> subprocess.Popen:
        log = open(tmp_path / f'{executable}-{len(started)}.log', 'w')
        command = [find_executable(executable), *args]
        proc = subprocess.Popen(command, env=env or ros_env, stdout=log,
                                stderr=subprocess.STDOUT, **popen)
        proc.log_path = Path(log.name)
        started.append(proc)
        return proc

    yield start
    # All signalled first, then each waited for: they end side by side, not one by one.
    left = [proc for proc in started if proc.poll() is None]
    for proc in left:
        proc.send_signal(signal.SIGINT)
    for proc in left:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


SPAWNED = pytest.StashKey[list]()
# How much of each child's log a failing test's report shows [lines].
LOG_TAIL = 60


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """Add the last lines of each child's log, and how it ended, to a failed test's report."""
    report = yield
    if report.when == 'call' and report.failed:
        for proc in item.stash.get(SPAWNED, []):
            lines = proc.log_path.read_text(errors='replace').splitlines()[-LOG_TAIL:]
            report.sections.append(
                (f'{proc.log_path.name} (exit code {proc.poll()})', '\n'.join(lines)))
    return report


def pytest_addoption(parser):
    parser.addoption('--write-durations', action='store_true',
                     help="write this run's test durations into test/durations.json "
                          '(the order the suite runs in, schedule.py); the modules run '
                          'replace their entries')


def pytest_collection_modifyitems(config, items):
    """Run the longest tests first on every worker (schedule.py)."""
    import schedule

    workers = int(getattr(config, 'workerinput', {}).get('workercount', 1))
    items[:] = schedule.order(items, schedule.load(config), workers)


_durations: dict[str, float] = {}


def pytest_runtest_logreport(report):
    # Setup, call and teardown: a module fixture's cost is its first test's.
    _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session, exitstatus):
    if hasattr(session.config, 'workerinput') or not _durations:
        return  # the workers' reports reach the controller, which records them once
    import json
    import schedule

    if getattr(session.config, 'cache', None) is not None:
        cached = session.config.cache.get(schedule.CACHE_KEY, {})
        cached.update({k: round(v, 3) for k, v in _durations.items()})
        session.config.cache.set(schedule.CACHE_KEY, cached)
    if session.config.getoption('write_durations'):
        record = json.loads(schedule.RECORD.read_text()) if schedule.RECORD.exists() else {}
        if exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.TESTS_FAILED):
            # A module that ran to the end replaces its entries: tests removed or renamed
            # since go.  (An interrupted run only adds what it measured.)
            ran = {nodeid.split('::', 1)[0] for nodeid in _durations}
            record = {k: v for k, v in record.items() if k.split('::', 1)[0] not in ran}
        record.update({k: round(v, 2) for k, v in _durations.items()})
        schedule.RECORD.write_text(json.dumps(dict(sorted(record.items())), indent=0) + '\n')
