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
``launch/sim_record.launch.py`` under launch_testing: a valid bag of what the sim published.

The launch runs at ``real_time_factor:=10.0`` as the README shows, with the bag in a fresh
temporary directory.  Once the test has seen mean thrusts arrive, launch_testing shuts the
launch down (SIGINT to both nodes); both must exit 0 with no traceback, and the bag must be
finalized: every reader agrees on its counts, its joint states run without a gap from t = 0
(the sim waits for the recorder) up to the last one the test saw, and its drive joint is the
actuation ``y0 sin(omega t)`` at every stamp.  Run by ``test/test_launch.py`` with the
``launch_test`` command.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import tempfile
import unittest

from bag_readers import readers_agree
from flapper_ros.bag.reader import read_messages
from flapper_ros.core.parameters import FlapperConfig
from geometry_msgs.msg import WrenchStamped
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch_support import LAUNCH_DIR, Listener
import launch_testing
import launch_testing.actions
import launch_testing.asserts
import pytest
from sensor_msgs.msg import JointState

MEAN_THRUST = '/flapper_sim/mean_thrust'


@pytest.mark.launch_test
def generate_test_description():
    # test_launch.py gives a directory that pytest cleans up; run by hand, a fresh one.
    bag = Path(os.environ.get('FLAPPER_LAUNCH_TEST_DIR')
               or tempfile.mkdtemp(prefix='flapper_launch_')) / 'bag'
    launch = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_DIR / 'sim_record.launch.py')),
        launch_arguments={'bag': str(bag), 'real_time_factor': '10.0'}.items())
    return LaunchDescription([launch, launch_testing.actions.ReadyToTest()]), {'bag': bag}


class TestSimRecordLaunch(unittest.TestCase):

    def test_recorder_records_the_sim(self):
        listener = Listener({'/joint_states': JointState, MEAN_THRUST: WrenchStamped})
        try:
            # The recorder subscribes to each topic as it finds it; count from when this
            # node sees its subscriptions (the sim finds them about as soon), for 10 periods.
            listener.spin_until(lambda: listener.subscribed('flapper_recorder'))
            received = listener.received[MEAN_THRUST]
            received.clear()
            listener.spin_until(lambda: len(received) >= 10)
            TestSimRecordLaunch.last_seen = stamp_ns(listener.received['/joint_states'][-1])
        finally:
            listener.close()


def stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


@launch_testing.post_shutdown_test()
class TestSimRecordShutdown(unittest.TestCase):

    def test_both_exit_cleanly(self, proc_info, proc_output):
        names = sorted(name.rsplit('-', 1)[0] for name in proc_info.process_names())
        assert names == ['recorder', 'sim'], names
        launch_testing.asserts.assertExitCodes(proc_info)
        text = ''.join(io.text.decode(errors='replace') for io in proc_output)
        assert 'Traceback' not in text, text

    def test_the_bag_is_finalized_and_holds_the_actuation(self, bag):
        counts = readers_agree(bag)
        assert counts.get(MEAN_THRUST, 0) >= 1, counts
        last_seen = getattr(TestSimRecordLaunch, 'last_seen', None)
        assert last_seen is not None, 'the test during the run did not finish'
        config = FlapperConfig()
        states = [m.message for m in read_messages(bag, ['/joint_states'])]
        assert len(states) == counts['/joint_states']
        stamps = [stamp_ns(state) for state in states]
        # Drained on SIGINT: all the test saw before the shutdown, and no gap in between
        # (the sim publishes every 10 ms of its time, however the wall clock went).
        assert stamps[-1] >= last_seen
        assert stamps == list(range(stamps[0], stamps[-1] + 1, 10_000_000))
        # From the first step: the sim held its time at 0 until the recorder was matched.
        assert stamps[0] == 0
        for state, ns in zip(states, stamps):
            assert list(state.name) == ['hinge', 'drive']
            t = 1e-9 * ns
            assert state.position[1] == pytest.approx(
                config.amplitude * math.sin(config.omega * t), abs=1e-9)
            assert state.velocity[1] == pytest.approx(
                config.amplitude * config.omega * math.cos(config.omega * t), abs=1e-8)
