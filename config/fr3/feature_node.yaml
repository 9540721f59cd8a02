# Parameters of feature_node, written by python -m clhbvs_ros.configure from
# config/scenarios/fr3.yaml: edit the scenario (or --set), not this file.
feature_node:
  ros__parameters: {tag_family: tag36h11, tag_id: 0, border_margin_px: 2.0, max_hamming: 0, detection_window: true,
    full_frame_every: 30, undistort: true, info_timeout_s: 0.5, image_topic: camera/camera/color/image_raw,
    camera_info_topic: camera/camera/color/camera_info, features_topic: features/corners}
