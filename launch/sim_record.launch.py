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
Launch the simulator and record its topics into a rosbag2 MCAP bag.

    ros2 launch flapper_ros sim_record.launch.py bag:=DIR [real_time_factor:=10.0] ...

``bag`` is the bag directory to create (it must not exist; empty: ``flapper_YYYYmmdd_HHMMSS``
in the current directory); every argument of ``sim.launch.py`` applies to the sim.  The sim
holds its time at 0 until DDS has matched the recorder's subscriptions to its data topics
(``wait_for``, :data:`RECORDED`, and ``wait_for_node``: the recorder's own, whichever other
readers such as ``robot_state_publisher`` match first): they are volatile, so a message
published before the match would never reach the bag; so the bag starts at the first step,
whichever process starts first.  One Ctrl-C stops both: the recorder drains what it
received and finalizes the bag, and both exit with code 0.  ``flapper analyze DIR`` then
gives the period-averaged thrust.
"""

from __future__ import annotations

from pathlib import Path

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# Beside this file both in the source tree and in share/flapper_ros/launch.
SIM_LAUNCH = Path(__file__).with_name('sim.launch.py')
# The sim's volatile topics the recorder records by default: the sim waits for their match.
RECORDED = '/joint_states /flapper_sim/thrust /flapper_sim/mean_thrust /clock /diagnostics'


def recorder(context: LaunchContext) -> list[Node]:
    bag = LaunchConfiguration('bag').perform(context)
    return [Node(package='flapper_ros', executable='recorder', output='screen',
                 emulate_tty=True, arguments=['-o', bag] if bag else [],
                 parameters=[{'use_sim_time': LaunchConfiguration('use_sim_time')}])]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument('bag', default_value='',
                              description='bag directory to create (it must not exist); '
                                          'empty: flapper_YYYYmmdd_HHMMSS here'),
        # Declared here too so the recorder can read it before the include declares it.
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='nodes follow /clock (the sim publishes it)'),
        DeclareLaunchArgument('wait_for', default_value=RECORDED,
                              description='topics whose subscribers the sim waits for, time '
                                          'held at 0 (default: those the recorder records)'),
        DeclareLaunchArgument('wait_for_node', default_value='flapper_recorder',
                              description='the node whose subscriptions the sim waits for '
                                          '(the recorder)'),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(str(SIM_LAUNCH))),
        OpaqueFunction(function=recorder),
    ])
