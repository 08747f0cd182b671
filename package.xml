<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>particle_sim</name>
  <version>0.1.0</version>
  <description>Exact event-driven 3D particle simulator (velocity field curve, sphere generator,
    point gravity, collisions) published as visualization_msgs/MarkerArray and tuned with ROS parameters.</description>
  <maintainer email="maintainers@particle-sim.dev">particle_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>rcl_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>sensor_msgs</depend>
  <depend>std_srvs</depend>
  <depend>rosgraph_msgs</depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>simulation_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <!-- No rosdep key exists for mcap, zstandard, lz4, imageio-ffmpeg, foxglove-sdk, distributed or viser:
       pip installs them from requirements-pip.txt (README, "With ROS 2 Jazzy installed"). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>python3-pil</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
