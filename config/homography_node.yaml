# Parameters of homography_node. The reference pose files are taught by showing
# (scripts/teach_references.sh in simulation; teach_reference on a robot).
homography_node:
  ros__parameters:
    reference_files: [reference_pose_1.yaml, reference_pose_2.yaml, reference_pose_3.yaml]
    reference: pose1
    reference_topic: /clhbvs/reference
    max_reprojection_px: 2.0
    refine_with_known_normal: true       # R_tilde with the reference's normal held fixed
    features_topic: /features/corners
    camera_info_topic: /camera/color/camera_info
    camera_frame: camera_color_optical_frame
    reference_frame: reference_camera_optical_frame
    # rotation prior of a reference file without normal: c_R_cr from the joint states
    joint_states_topic: /joint_states    # subscribed only for such a file
    joint_prefix: panda_                 # the arm and hand-eye rotation of controller_node
    robot_model: ""
    ee_frame: panda_link8
    flange_T_camera.R: [0.738606, -0.674126, -0.003973, 0.673812, 0.738420, -0.026708, 0.020938, 0.017050, 0.999635]
