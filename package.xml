<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>clhbvs_ros</name>
  <version>0.1.0</version>
  <description>
    Dynamics-based composite-learning homography-based visual servoing (CL-HBVS, Lai et al.,
    IEEE TIE 2023) for a Franka Panda / FR3 with an eye-in-hand camera: a ROS-free core,
    an offline MuJoCo reproduction of the paper's simulation study, and ROS 2 nodes.
  </description>
  <maintainer email="maintainers@clhbvs.invalid">clhbvs_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- Not in rosdep on every platform: pin (Pinocchio), mujoco, apriltag-python,
       rosbags. scripts/setup_env.sh installs them from PyPI (scripts/requirements.txt). -->

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
