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
The launch files as a ROS user runs them: their launch_testing tests, and ``ros2 launch``.

The launch_testing files (``*_launch_testing.py``) are run by launch_testing's own command,
``launch_test``: Jazzy's launch_testing pytest plugin declares its hooks with pytest's old
``path`` argument, which pytest 9 no longer has, so pytest.ini turns the plugin off and these
tests do not depend on it.  Then the README's command stopped by one SIGINT, as a terminal's
Ctrl-C gives it and as a script would send it.  All skip, with the reason, where launch,
launch_ros or launch_testing are not importable or the package is not in the ament index
(not built with colcon).
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
import pty
import shutil
import signal
import subprocess
import sys
from xml.etree import ElementTree

from bag_readers import readers_agree
from flapper_ros.bag.reader import read_messages
from geometry_msgs.msg import WrenchStamped
from launch_support import LAUNCH_DIR, Listener, require_launch
import pytest
from sensor_msgs.msg import JointState

require_launch()

TEST_DIR = Path(__file__).resolve().parent
MEAN_THRUST = '/flapper_sim/mean_thrust'
# launch_testing file -> the tests it holds (so that a file that ran none cannot pass)
LAUNCH_TESTS = {'sim_launch_testing.py': 3, 'sim_record_launch_testing.py': 3}


@pytest.mark.parametrize('name', sorted(LAUNCH_TESTS))
def test_launch_testing(name: str, ros_env: dict[str, str], tmp_path: Path):
    env = dict(ros_env, FLAPPER_LAUNCH_TEST_DIR=str(tmp_path), PYTHONPATH=os.pathsep.join(
        p for p in (str(TEST_DIR), ros_env.get('PYTHONPATH')) if p))
    junit = tmp_path / 'junit.xml'
    done = subprocess.run(
        [sys.executable, '-m', 'launch_testing.launch_test', str(TEST_DIR / name),
         '--junit-xml', str(junit)],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    cases = list(ElementTree.parse(junit).getroot().iter('testcase'))
    failed = [c.get('name') for c in cases if len(c)]  # a failure, error or skip element
    assert len(cases) == LAUNCH_TESTS[name] and not failed, (failed, done.stdout)


def ros2_command() -> str:
    found = shutil.which('ros2') or shutil.which('ros2', path=str(Path(sys.executable).parent))
    if found is None:
        pytest.skip('no ros2 command on PATH (ros2cli is not installed)')
    pytest.importorskip('ros2launch', reason='ros2launch (ros2 launch) is not importable')
    return found


@pytest.mark.parametrize('how', ['terminal', 'script'])
def test_one_ctrl_c_ends_sim_record_cleanly(how: str, ros_env: dict[str, str], ros_domain: int,
                                            tmp_path: Path):
    """
    One SIGINT stops both nodes cleanly and finalizes the bag.

    ``terminal``: Ctrl-C in a terminal, which signals the whole foreground process group
    (``ros2 launch`` is interactive then and leaves the nodes' SIGINT to the terminal).
    ``script``: SIGINT to the ``ros2 launch`` process alone, stdin not a terminal; launch
    forwards one SIGINT to each node.
    """
    ros2 = ros2_command()
    bag = tmp_path / 'bag'
    log_path = tmp_path / 'launch.log'
    listener = Listener({'/joint_states': JointState, MEAN_THRUST: WrenchStamped},
                        domain=ros_domain)
    # A terminal on stdin makes ros2 launch interactive; its own session makes it the leader
    # of a process group, which the terminal's Ctrl-C signals as a whole.
    controller, terminal = pty.openpty()
    with open(log_path, 'w') as log:
        launch = subprocess.Popen(
            [ros2, 'launch', 'flapper_ros', 'sim_record.launch.py', f'bag:={bag}',
             'real_time_factor:=10.0'],
            env=ros_env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
            stdin=terminal if how == 'terminal' else subprocess.DEVNULL, start_new_session=True)
    os.close(terminal)
    try:
        # The recorder subscribes to each topic as it finds it; count from when this
        # node sees its subscriptions (the sim finds them about as soon), for 10 periods.
        listener.spin_until(lambda: listener.subscribed('flapper_recorder'))
        received = listener.received[MEAN_THRUST]
        received.clear()
        listener.spin_until(lambda: len(received) >= 10)
        last_seen = stamp_ns(listener.received['/joint_states'][-1])
        if how == 'terminal':
            os.killpg(launch.pid, signal.SIGINT)
        else:
            launch.send_signal(signal.SIGINT)
        code = launch.wait(timeout=60)
    finally:
        listener.close()
        os.close(controller)
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGKILL)
            launch.wait()
    text = log_path.read_text()
    assert code == 0, text
    for bad in ('Traceback', 'process has died', 'escalating'):
        assert bad not in text, text
    assert text.count('process has finished cleanly') == 2, text
    counts = readers_agree(bag)
    assert counts.get(MEAN_THRUST, 0) >= 1, counts
    stamps = [stamp_ns(m.message) for m in read_messages(bag, ['/joint_states'])]
    assert stamps[-1] >= last_seen
    assert stamps == list(range(stamps[0], stamps[-1] + 1, 10_000_000))


def stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def sim_launch_module():
    spec = importlib.util.spec_from_file_location('sim_launch', LAUNCH_DIR / 'sim.launch.py')
    sim_launch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sim_launch)
    return sim_launch


def test_robot_description_follows_the_parameters_file(tmp_path: Path):
    """What sim.launch.py robot_state_publisher:=true passes (robot_state_publisher is C++)."""
    sim_launch = sim_launch_module()
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    length: 0.3\n    radius: 0.01\n'
                      'flapper_sim:\n  ros__parameters:\n    frame_id: rig\n')
    robot = ElementTree.fromstring(sim_launch.robot_description(str(params)))
    assert robot.find("joint[@name='drive']/parent").get('link') == 'rig'
    rod = robot.find("link[@name='rod']/visual/geometry/cylinder")
    assert (float(rod.get('length')), float(rod.get('radius'))) == (0.3, 0.01)


def test_robot_description_has_the_links_of_the_argument_or_else_the_file(tmp_path: Path):
    sim_launch = sim_launch_module()
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    links: 3\n')
    for argument, links in (('', 3), ('5', 5)):
        robot = ElementTree.fromstring(sim_launch.robot_description(str(params), argument))
        assert [j.get('name') for j in robot.findall('joint')] == [
            'drive', *(f'hinge_{i}' for i in range(links))]


def test_a_missing_robot_state_publisher_stops_the_launch_before_the_sim(
        ros_env: dict[str, str], tmp_path: Path):
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        get_package_prefix('robot_state_publisher')
        pytest.skip('robot_state_publisher is installed here')
    except PackageNotFoundError:
        pass
    done = subprocess.run(
        [ros2_command(), 'launch', 'flapper_ros', 'sim.launch.py', 'robot_state_publisher:=true'],
        env=ros_env, cwd=tmp_path, stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=120)
    assert done.returncode == 1, done.stdout + done.stderr
    assert 'robot_state_publisher is not installed' in done.stdout + done.stderr
    assert 'process started' not in done.stdout + done.stderr


def test_view_true_serves_the_sim_to_a_foxglove_client(ros_env: dict[str, str], tmp_path: Path):
    """``sim.launch.py view:=true rviz:=true``: the view serves; RViz starts or says why not."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    from foxglove_client import FoxgloveClient
    import socket
    import time

    with socket.socket() as probe:  # a port free a moment ago
        probe.bind(('127.0.0.1', 0))
        port = probe.getsockname()[1]
    try:
        get_package_prefix('rviz2')
        rviz = True
    except PackageNotFoundError:
        rviz = False
    log_path = tmp_path / 'launch.log'
    with open(log_path, 'w') as log:
        launch = subprocess.Popen(
            [ros2_command(), 'launch', 'flapper_ros', 'sim.launch.py', 'view:=true',
             f'view_port:={port}', f'rviz:={"false" if rviz else "true"}'],
            env=ros_env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while f'ws://127.0.0.1:{port}' not in log_path.read_text():
            assert launch.poll() is None and time.monotonic() < deadline, log_path.read_text()
            time.sleep(0.1)
        client = FoxgloveClient(port)
        client.subscribe(['/joint_states'])
        client.wait_for(lambda: client.count('/joint_states') >= 10, '10 messages')
        client.close()
        launch.send_signal(signal.SIGINT)
        code = launch.wait(timeout=60)
    finally:
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGKILL)
            launch.wait()
    text = log_path.read_text()
    assert code == 0, text
    if not rviz:
        assert 'rviz:=true, but RViz is not installed' in text, text
    assert 'Traceback' not in text, text
