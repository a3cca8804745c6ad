<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flapper_ros</name>
  <version>0.1.0</version>
  <description>
    Simulator of a flexible flapper (a rigid rod on a torsional spring, driven at one end)
    in granular media and viscous fluids, after Peng, Ding, Pietrzyk, Elfring and Pak,
    with live ROS 2 topics, rosbag2-compatible MCAP recording and offline thrust analysis.
  </description>
  <maintainer email="maintainers@flapper-ros.org">flapper_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- No <url> tags yet: the project has no public website, repository or bug tracker. -->

  <!-- Runtime: the nodes (flapper_ros/nodes) and the launch files. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- The standard's simulator services (nodes/sim_control.py); the sim runs without it. -->
  <exec_depend>simulation_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Started only by sim.launch.py robot_state_publisher:=true. -->
  <exec_depend>robot_state_publisher</exec_depend>
  <!-- Runtime: the core, bags, analysis and figures (rosdep keys of ros/rosdistro). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pip-only: rosdep installs these two with pip (their keys have only pip rules). -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- pip-only and without a rosdep key: the mcap reader and writer, `pip install mcap`
       (mcap-ros2-support above depends on it, so its pip install brings it too), and the
       chunk decompressors that bag repair and the reader use directly, `pip install lz4`
       and `pip install zstandard` (mcap's own dependencies, so they come with it); the live
       view's Foxglove WebSocket server (flapper view), `pip install foxglove-sdk`
       (module foxglove). -->

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>launch_testing</test_depend>
  <test_depend>ros2launch</test_depend>
  <test_depend>urdfdom_py</test_depend>
  <test_depend>liburdfdom-tools</test_depend>
  <!-- pip-only test extras (requirements-test.txt); their tests skip without them:
       colcon-core, colcon-ros, colcon-python-setup-py (test_package.py),
       dask[distributed] and pyarrow (test_sweep.py). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
