# The effort controller that controller_node commands, for a Panda (FER) under the community
# driver multipanda_ros2 (github tenfoldpaper/multipanda_ros2, Humble, libfranka 0.9.2).
# Its franka_bringup/launch/real/franka.launch.py reads franka_bringup/config/controllers.yaml
# (no controllers_yaml argument): add these two entries to that file (under
# controller_manager: ros__parameters: and at the top level), rebuild, and install
# ros-humble-forward-command-controller (not a multipanda_ros2 dependency).
# forward_command_controller/ForwardCommandController listens on /effort_controller/commands
# (std_msgs/Float64MultiArray, 7 torques without gravity [N m]: libfranka's torque control
# adds g(q)); it applies the last command every cycle, with no timeout.
controller_manager:
  ros__parameters:
    effort_controller:
      type: forward_command_controller/ForwardCommandController
effort_controller:
  ros__parameters:
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    interface_name: effort
