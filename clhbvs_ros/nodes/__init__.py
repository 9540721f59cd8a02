"""ROS 2 nodes of clhbvs_ros: thin wrappers that convert messages and call the core."""
