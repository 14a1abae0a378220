<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spherical_joint_sim</name>
  <version>0.1.0</version>
  <description>Contact dynamics of a 3-D spherical joint with clearance and friction in a jointed truss cell: simulation, ARMA eigenvalue analysis, ROS 2 node and MCAP recording.</description>
  <maintainer email="maintainers@users.noreply.sphericaljointsim.example">spherical_joint_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- numba, mcap and rosbags (runtime) come from PyPI (setup.py install_requires; tools/setup.sh):
       they have no rosdep key we can rely on. statsmodels and mcap-ros2-support are the tests'
       (extra "test"), dask the cluster sweeps' (extra "cluster"). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
