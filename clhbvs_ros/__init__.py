"""clhbvs_ros: CL-HBVS (Lai et al., IEEE TIE 2023) for a Franka Panda / FR3 on ROS 2 Jazzy."""
