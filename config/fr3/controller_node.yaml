# Parameters of controller_node, written by python -m clhbvs_ros.configure from
# config/scenarios/fr3.yaml: edit the scenario (or --set), not this file.
controller_node:
  ros__parameters:
    joint_prefix: fr3_
    robot_model: fr3
    ee_frame: fr3_link8
    flange_T_camera.R: [0.738606, -0.674126, -0.003973, 0.673812, 0.73842, -0.026708, 0.020938, 0.01705,
      0.999635]
    flange_T_camera.t: [-0.006138, -0.042151, 0.08562]
    K_d: [22.0, 20.0, 22.0, 20.0, 5.0, 5.0, 4.0]
    K_p: [0.00026, 0.00026, 60.0]
    K_omega: [25.0, 25.0, 25.0]
    Gamma: [0.3, 0.3, 0.3]
    kappa: 15.0
    rho: 1.0
    T_e: 5.0
    tau_d: 5.0
    x_hat0: [1.0, 0.5, 0.5]
    workspace_box: [-2.0, 2.0, -2.0, 2.0, -1.0, 2.0]
    feature_index: 0
    gravity_compensated_by_robot: true
    reference_files: [fr3/reference_pose_1.yaml, fr3/reference_pose_2.yaml, fr3/reference_pose_3.yaml]
    reference_sequence: [pose1, pose2, pose3, pose2]
    switch_period_s: 25.0
    switch_ramp_s: 0.5
    latency_compensation: true
    friction_compensation: false
    reference_topic: clhbvs/reference
    measurement_timeout_s: 0.2
    vision_delay_s: 0.0
    vision_wait_timeout_s: 1.0
    alpha_range: [0.1, 10.0]
    max_innovation_px: 150.0
    max_innovation_log_alpha: 0.5
    tau_max: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    dtau_max: [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]
    persistence_file: ''
    diagnostics_every: 10
    commands_topic: effort_controller/commands
    joint_states_topic: franka/joint_states
    base_frame: fr3_link0
    executor: events
    auto_arm: false
    torque_scale: 1.0
    robot_silence_s: 0.1
    robot_frozen_s: 0.2
    tag_side_m: 0.116592
    camera_info_topic: camera/camera/color/camera_info
    transform_topic: homography/transform
    points_topic: homography/points
