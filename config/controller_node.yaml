# Parameters of controller_node: the paper's gains (Section IV) and the simulated Panda.
# On a real arm, change only what docs/real_robot.md lists.
controller_node:
  ros__parameters:
    joint_prefix: panda_                 # read-only; fr3_ on an FR3
    robot_model: ""                      # read-only; empty: the package's Panda MJCF
    ee_frame: panda_link8                # read-only
    flange_T_camera.R: [0.738606, -0.674126, -0.003973, 0.673812, 0.738420, -0.026708, 0.020938, 0.017050, 0.999635]
    flange_T_camera.t: [-0.006138, -0.042151, 0.085620]
    K_d: [22.0, 20.0, 22.0, 20.0, 5.0, 5.0, 4.0]
    K_p: [2.6e-4, 2.6e-4, 60.0]
    K_omega: [25.0, 25.0, 25.0]
    Gamma: [0.3, 0.3, 0.3]
    kappa: 15.0                          # 0: Ad-HBVS
    rho: 1.0
    T_e: 5.0
    tau_d: 5.0
    x_hat0: [1.0, 0.5, 0.5]
    workspace_box: [-2.0, 2.0, -2.0, 2.0, -1.0, 2.0]   # b_x_hat stays in [x, y, z min/max] [m]
    feature_index: 0
    gravity_compensated_by_robot: true   # read-only; true for franka_ros2 and sim_bridge
    reference_files: [reference_pose_1.yaml, reference_pose_2.yaml, reference_pose_3.yaml]
    reference_sequence: [pose1, pose2, pose3, pose2]
    switch_period_s: 25.0
    switch_ramp_s: 0.0                   # demo uses 0.5: keeps the tag in view after switches
    latency_compensation: true           # measurements propagated from capture to now
    friction_compensation: false         # Gaz 2019 friction model added to the command
    reference_topic: /clhbvs/reference
    measurement_timeout_s: 0.2
    vision_delay_s: 0.0                  # demo (lockstep) uses 0.01: deterministic runs
    vision_wait_timeout_s: 1.0
    alpha_range: [0.1, 10.0]             # measurement gates (docs/nodes.md "Timing and safety")
    max_innovation_px: 150.0
    max_innovation_log_alpha: 0.5
    tau_max: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    dtau_max: [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]
    persistence_file: ""
    diagnostics_every: 10
    commands_topic: /effort_controller/commands
    joint_states_topic: /joint_states
    base_frame: panda_link0
    tag_side_m: 0.116592                 # the calibration health check's known side
    executor: events                     # rclpy EventsExecutor; or single_threaded
    # simulation: arm at the first measurement (the default demo); a real robot starts
    # disarmed and is armed on /controller_node/arm (config/fr3: false; run_robot.sh)
    auto_arm: true
    torque_scale: 1.0                    # (0, 1]: tau_max and the law's output scaled
    # simulation: in lockstep the bridge waits for rendering and the vision pipeline, so
    # the joint-state stream pauses by design; a simulated robot never freezes (the
    # real FR3's values: config/fr3/controller_node.yaml, 0.1 and 0.2 s)
    robot_silence_s: 10.0
    robot_frozen_s: 0.0
