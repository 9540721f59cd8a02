"""ROS-free vision helpers: AprilTag corner extraction and reference pose files."""
