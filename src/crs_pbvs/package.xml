<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>crs_pbvs</name>
  <version>0.1.0</version>
  <description>PBVS control law and controller node, rosbag2 MCAP recording and replay, scenario runner, plots and the crs-pbvs command line.</description>
  <maintainer email="dev@crs-pbvs.invalid">CRS PBVS simulator developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>crs_common</exec_depend>
  <exec_depend>crs_robot_sim</exec_depend>
  <exec_depend>crs_vision_sim</exec_depend>
  <exec_depend>crs_pose_estimation</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Imported, but without a rosdep key (rosdistro rosdep/python.yaml): mcap, mcap-ros2-support, pyarrow,
       distributed (Dask), foxglove-sdk. They are pinned in the repository's requirements.txt. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
