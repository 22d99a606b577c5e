<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pcr_ros</name>
  <version>0.1.0</version>
  <description>
    Real-time inverse statics of tendon-driven parallel continuum robots (any number of Cosserat-rod
    legs and tendons, straight or routed, one rigid platform; the paper's robot: three legs, nine
    tendons) and single continuum robots: GVS statics, ANN and physics inverse models (pcr_core) and
    rclpy nodes (inverse, simulator, trajectory) for ROS 2 Jazzy.
  </description>
  <maintainer email="pcr@example.com">pcr_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Keys are rosdep keys (ros/rosdistro rosdep/*.yaml); "-pip" keys install from PyPI where no
       distribution package exists. Keep in step with setup.py install_requires / extras. -->
  <buildtool_depend>python3-setuptools</buildtool_depend>

  <!-- ROS 2 -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rcl_lifecycle</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- the physics, the ANN inference and the recordings -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>quadprog-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <!-- training (`pcr train`, extra [train]) needs PyTorch; the tests train small models. Dask
       (extra [cluster], the scheduler option of `pcr generate`) has no rosdep key: pip install
       "dask[distributed]". -->
  <test_depend>python3-torch</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
