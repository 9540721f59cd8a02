"""ROS-free core of clhbvs_ros: the CL-HBVS paper's math (numpy + Pinocchio + MuJoCo).

Nothing under this package imports rclpy; it is usable from the offline simulator,
notebooks and the ROS nodes alike.
"""
