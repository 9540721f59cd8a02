"""sim_bridge: a MuJoCo stand-in for a Franka Panda/FR3 under franka_ros2 (ROS 2 node)."""
