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
Launch the flapper simulator, ``flapper_sim``, with its parameters from a YAML file.

    ros2 launch flapper_ros sim.launch.py [params_file:=FILE] [medium:=viscous]
        [real_time_factor:=10.0] [publish_clock:=false] [use_sim_time:=true]
        [links:=N] [robot_state_publisher:=true] [wait_for:='/joint_states ...']
        [wait_for_node:=NODE]
        [view:=true] [view_port:=8765] [rviz:=true]

``medium``, ``real_time_factor``, ``publish_clock`` and ``links`` override the file's values
when given; left empty they keep them.  A ``params_file`` that does not exist or cannot be
read stops the launch with an error naming it.  ``wait_for`` (``sim --wait-for``) holds the
sim's time at 0 until those topics' subscribers are matched.  ``robot_state_publisher:=true``
also starts ``robot_state_publisher`` (it must be installed) with ``urdf/flapper.urdf``
rendered for the length, radius, amplitude, frame and number of links the sim starts with
(the N-link URDF of :func:`flapper_ros.core.urdf.flapper_urdf` for ``links`` > 1), so RViz
shows the rod or chain move.  A change of ``links`` at runtime is not followed by the URDF:
relaunch.

``view:=true`` also starts ``flapper view`` (:mod:`flapper_ros.nodes.view`), the Foxglove
WebSocket server, on ``ws://127.0.0.1:view_port``; a port in use stops the view alone (one
line, exit 1), not the sim.  ``rviz:=true`` starts RViz with ``rviz/flapper.rviz`` and
``robot_state_publisher`` where both are installed; where RViz is not, it says so in one
line and the rest starts without it.
"""

from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from ament_index_python.packages import PackageNotFoundError
from flapper_ros.core.parameters import FlapperConfig
from flapper_ros.core.params_file import sim_file_parameters
from flapper_ros.core.urdf import flapper_urdf
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
import yaml

PACKAGE = 'flapper_ros'
# Parameters of the sim that a launch argument of the same name overrides when not empty.
OVERRIDES = ('medium', 'real_time_factor', 'publish_clock', 'links')


def arguments() -> list[DeclareLaunchArgument]:
    """Return the launch arguments of the sim (sim_record.launch.py declares them too)."""
    config = Path(get_package_share_directory(PACKAGE), 'config', 'flapper.yaml')
    return [
        DeclareLaunchArgument('params_file', default_value=str(config),
                              description='parameters of the sim node (ROS parameter YAML)'),
        DeclareLaunchArgument('medium', default_value='',
                              description="'granular' or 'viscous'; empty: as in params_file"),
        DeclareLaunchArgument('real_time_factor', default_value='',
                              description='simulated s per wall s, 0 as fast as possible; '
                                          'empty: as in params_file'),
        DeclareLaunchArgument('publish_clock', default_value='',
                              description='true or false: whether the sim publishes /clock; '
                                          'empty: as in params_file'),
        DeclareLaunchArgument('links', default_value='',
                              description='rigid links of the flapper (1: the rod on one '
                                          'spring), also of the URDF; empty: as in '
                                          'params_file'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='nodes follow /clock (the sim publishes it)'),
        DeclareLaunchArgument('robot_state_publisher', default_value='false',
                              description='also start robot_state_publisher with the URDF'),
        DeclareLaunchArgument('wait_for', default_value='',
                              description='topics (TOPIC or TOPIC:COUNT, space-separated) '
                                          'whose subscribers the sim waits for, time held at '
                                          '0 (sim --wait-for); empty: start at once'),
        DeclareLaunchArgument('wait_for_node', default_value='',
                              description='with wait_for: the node whose subscriptions must '
                                          'be among those matched (sim --wait-for-node)'),
        DeclareLaunchArgument('view', default_value='false',
                              description='also serve the topics to the Foxglove app '
                                          '(flapper view)'),
        DeclareLaunchArgument('view_port', default_value='8765',
                              description='TCP port of the Foxglove WebSocket server'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='also start RViz with rviz/flapper.rviz (and '
                                          'robot_state_publisher), where RViz is installed'),
    ]


def file_parameters(path: str) -> dict:
    """
    Return the parameters a YAML file gives the node ``flapper_sim`` (wildcard included).

    :raises ParamsFileError: naming the file if it is missing, unreadable or no parameter
        file; raised before anything starts, it stops the launch with that message
        (launch_ros alone would warn and start the sim on its defaults).
    """
    return sim_file_parameters(path)


def installed(package: str) -> bool:
    """Say whether the ament index has ``package``."""
    try:
        get_package_prefix(package)
    except PackageNotFoundError:
        return False
    return True


def nodes(context: LaunchContext) -> list[Node | LogInfo]:
    """Return the sim node, and the others asked for, as the arguments say."""
    def argument(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    with_rviz = bool(yaml.safe_load(argument('rviz') or 'false'))
    with_view = bool(yaml.safe_load(argument('view') or 'false'))
    with_publisher = yaml.safe_load(argument('robot_state_publisher') or 'false')
    notes: list[LogInfo] = []
    if with_rviz and not installed('rviz2'):
        notes.append(LogInfo(msg='rviz:=true, but RViz is not installed (apt install '
                                 'ros-jazzy-rviz2): not started; the sim runs without it'))
        with_rviz = False
    if with_rviz and not with_publisher:
        # The robot model needs robot_state_publisher; the markers do not.
        if installed('robot_state_publisher'):
            with_publisher = True
        else:
            notes.append(LogInfo(msg='rviz:=true without robot_state_publisher (not '
                                     'installed): RViz shows the markers, not the model'))
    if with_publisher:
        # Before anything starts: found missing only when its turn comes, it would stop the
        # launch with the sim already running.
        try:
            get_package_prefix('robot_state_publisher')
        except PackageNotFoundError as err:
            raise RuntimeError('robot_state_publisher:=true, but robot_state_publisher is not '
                               'installed (apt install ros-jazzy-robot-state-publisher)') from err
    use_sim_time = {'use_sim_time': LaunchConfiguration('use_sim_time')}
    # Substitutions, so launch_ros types each value by YAML rules as `-p name:=value` would.
    overrides = {name: LaunchConfiguration(name) for name in OVERRIDES if argument(name)}
    params_file = argument('params_file')
    file_parameters(params_file)  # a missing or unreadable file stops the launch here
    wait_for = argument('wait_for').split()
    hold = ['--wait-for', *wait_for] if wait_for else []
    if wait_for and argument('wait_for_node'):
        hold += ['--wait-for-node', argument('wait_for_node')]
    started = [Node(package=PACKAGE, executable='sim', output='screen', emulate_tty=True,
                    arguments=hold,
                    parameters=[params_file, overrides, use_sim_time])]
    if with_publisher:
        started.append(Node(package='robot_state_publisher', executable='robot_state_publisher',
                            output='screen',
                            parameters=[{'robot_description': robot_description(
                                params_file, argument('links'))}, use_sim_time]))
    if with_view:
        started.append(Node(package=PACKAGE, executable='view', output='screen',
                            emulate_tty=True, arguments=['--port', argument('view_port')]))
    if with_rviz:
        config = Path(get_package_share_directory(PACKAGE), 'rviz', 'flapper.rviz')
        started.append(Node(package='rviz2', executable='rviz2', output='screen',
                            arguments=['-d', str(config)], parameters=[use_sim_time]))
    return [*notes, *started]


def robot_description(params_file: str, links: str = '') -> str:
    """
    Return urdf/flapper.urdf rendered for the geometry and frame of ``params_file``.

    :param links: the ``links`` launch argument, YAML as ``-p links:=N`` reads it; empty:
        the file's value, or 1.
    """
    values = file_parameters(params_file)
    config = FlapperConfig(**{name: values[name] for name in ('length', 'radius', 'amplitude')
                              if name in values})
    count = yaml.safe_load(links) if links else values.get('links', 1)
    return flapper_urdf(config, values.get('frame_id'), count)


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([*arguments(), OpaqueFunction(function=nodes)])
