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
``launch/sim.launch.py`` under launch_testing: its arguments reach the node, it stops cleanly.

Run by ``test/test_launch.py`` as ``launch_test test/sim_launch_testing.py`` (the launch_testing
pytest plugin of Jazzy does not load under pytest 9, so the files are run by its command).

The launch overrides the parameters file's medium (granular) with ``viscous``, runs as fast as
possible and turns ``/clock`` off; the test sees the viscous K_v in the node's log, both
joints in ``joint_states`` and no publisher on ``/clock``.  launch_testing then shuts the
launch down (SIGINT to the node), and the node must exit 0 with no traceback.
"""

from __future__ import annotations

import math
import unittest

from flapper_ros.core.parameters import FlapperConfig
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch_support import LAUNCH_DIR, Listener
import launch_testing
import launch_testing.actions
import launch_testing.asserts
import pytest
from sensor_msgs.msg import JointState


@pytest.mark.launch_test
def generate_test_description():
    sim = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_DIR / 'sim.launch.py')),
        launch_arguments={'medium': 'viscous', 'real_time_factor': '0.0',
                          'publish_clock': 'false'}.items())
    return LaunchDescription([sim, launch_testing.actions.ReadyToTest()]), {}


class TestSimLaunch(unittest.TestCase):

    @classmethod
    def setUpClass(cls):
        cls.listener = Listener({'/joint_states': JointState})

    @classmethod
    def tearDownClass(cls):
        cls.listener.close()

    def test_arguments_override_the_parameters_file(self, proc_output):
        # flapper.yaml's stiffness in a viscous fluid: K_v = kappa / (xi_perp L^3 omega).
        k_v = FlapperConfig(medium='viscous').K
        proc_output.assertWaitFor(f'viscous: b = 1, K_v = {k_v:.6g}', timeout=60)

    def test_joint_states_carry_both_joints_and_clock_is_off(self):
        received = self.listener.received['/joint_states']
        self.listener.spin_until(lambda: len(received) >= 20)
        config = FlapperConfig()
        for message in received:
            assert list(message.name) == ['hinge', 'drive']
            t = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
            # The drive is the actuation itself, y0 sin(omega t), in the sim's own time.
            assert message.position[1] == pytest.approx(
                config.amplitude * math.sin(config.omega * t), abs=1e-9)
        # publish_clock:=false: the node offers no /clock at all, not merely a silent one.
        assert self.listener.node.count_publishers('/clock') == 0
        assert self.listener.node.count_publishers('/joint_states') == 1


@launch_testing.post_shutdown_test()
class TestSimLaunchShutdown(unittest.TestCase):

    def test_sim_exits_cleanly(self, proc_info, proc_output):
        assert [name for name in proc_info.process_names() if name.startswith('sim')]
        launch_testing.asserts.assertExitCodes(proc_info)
        text = ''.join(io.text.decode(errors='replace') for io in proc_output)
        assert 'Traceback' not in text, text
