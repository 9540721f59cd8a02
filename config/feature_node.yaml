# Parameters of feature_node (AprilTag corners Q1..Q4).
feature_node:
  ros__parameters:
    tag_family: tag36h11
    tag_id: 0
    border_margin_px: 2.0
    max_hamming: 0
    detection_window: false       # on in demo_sim.sh --realtime and config/fr3
    full_frame_every: 30
    undistort: true
    info_timeout_s: 0.5
    image_topic: /camera/color/image_raw
    camera_info_topic: /camera/color/camera_info
    features_topic: /features/corners
