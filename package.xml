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
  <maintainer email="maintainers@users.noreply.clhbvsros.example">clhbvs_ros maintainers</maintainer>
  <license file="LICENSE">BSD-3-Clause</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- the guard deactivates the effort controller through SwitchController on a ROS
       install; without it (the PyPI wheels) the bridge's stand-in services -->
  <exec_depend>controller_manager_msgs</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- rosdep pip keys: docs/install.md skips them in `rosdep install` and installs the
       versions of scripts/constraints.txt into the workspace's virtual environment. -->
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- No rosdep key: apriltag-python (the AprilTag 3 detector) and dask[distributed]
       (the sweep executable), optuna (the tune executable). docs/install.md installs
       them with pip. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
