# controllers_yaml for franka_ros2 (Jazzy) with the effort forward controller that
# controller_node commands. franka_ros2 ships no such controller configuration; this file
# replaces franka_bringup/config/controllers.yaml, so it declares the two broadcasters that
# franka.launch.py spawns as well. Use:
#   ros2 launch franka_bringup franka.launch.py robot_type:=fr3 robot_ip:=<ROBOT_IP> \
#     controllers_yaml:=$(pwd)/config/fr3/franka_ros2_controllers.yaml
# effort_controller is loaded, inactive: scripts/run_robot.sh activates it once the
# controller is disarmed and publishing zeros, and deactivates it at the end.
# forward_command_controller/ForwardCommandController (ros2_controllers) listens on
# /<namespace>/effort_controller/commands (std_msgs/Float64MultiArray, 7 torques without
# gravity [N m]); it applies the last command every cycle, with no timeout.
/**:
  controller_manager:
    ros__parameters:
      update_rate: 1000
      # upstream's controller-manager settings (franka_bringup/config/controllers.yaml), kept
      thread_priority: 98
      overruns:
        manage: false
      joint_state_broadcaster:
        type: joint_state_broadcaster/JointStateBroadcaster
      franka_robot_state_broadcaster:
        type: franka_robot_state_broadcaster/FrankaRobotStateBroadcaster
        state_interfaces:
          robot_state
      effort_controller:
        type: forward_command_controller/ForwardCommandController
  effort_controller:
    ros__parameters:
      joints: [fr3_joint1, fr3_joint2, fr3_joint3, fr3_joint4, fr3_joint5, fr3_joint6, fr3_joint7]
      interface_name: effort
