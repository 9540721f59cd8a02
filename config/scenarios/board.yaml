# A 4-tag AprilTag board (docs/scenarios.md#boards): tags 0-3 of tag36h11, 7 cm each, centres
# 11 cm apart on one plate, in the plane and orientation of the paper's tag (paper.yaml),
# shifted 2 cm / -3.5 cm in the board plane so that the whole board (16 corners) is in the
# image at every reference; Q is corner lb of tag 0. Everything else is the paper's.
scenario:
  name: board
  robot:
    model: panda.xml                 # file in clhbvs_ros/models/, or an absolute path
    ee_frame: panda_link8
    q0: [0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047]
  camera:
    K: [[612.0, 0.0, 322.0], [0.0, 612.0, 234.0], [0.0, 0.0, 1.0]]
    image_size: [640, 480]
    rate_hz: 30.0
    flange_T_camera:
      R: [[0.738606, -0.674126, -0.003973], [0.673812, 0.738420, -0.026708], [0.020938, 0.017050, 0.999635]]
      t: [-0.006138, -0.042151, 0.085620]
  tag:
    family: tag36h11
    side_m: 0.07                     # each tag's black square [m]
    board:                           # points: 4 per tag, tag by tag, corners lb, rb, rt, lt
      origin: [0.567304, -0.033356, 0.0433]   # board centre in {B} [m]
      R: [[0.663339, -0.748319, 0.0], [0.748319, 0.663339, 0.0], [0.0, 0.0, 1.0]]  # x, y, normal
      tags:                          # id and centre (x, y) in the board plane [m]
        - {id: 0, centre: [-0.055, -0.055]}
        - {id: 1, centre: [0.055, -0.055]}
        - {id: 2, centre: [0.055, 0.055]}
        - {id: 3, centre: [-0.055, 0.055]}
    translation_feature: {tag: 0, corner: lb}   # Q: point id 0
  references:                        # joint configurations the reference images are taught at
    pose1: [0.308755, -0.601676, -0.182584, -2.386139, -0.473597, 1.988595, 0.473137]
    pose2: [0.284198, -0.470163, -0.094517, -2.436637, -0.456968, 2.146401, 0.939629]
    pose3: [0.365965, -0.389970, -0.123301, -2.518562, -0.536532, 2.279001, 0.572907]
  schedule:                          # {0} -> {1} -> {2} -> {3} -> {2}, 25 s each
    switch_period_s: 25.0
    sequence: [pose1, pose2, pose3, pose2]
  controller:
    K_d: [22, 20, 22, 20, 5, 5, 4]
    K_p: [2.6e-4, 2.6e-4, 60]
    K_omega: [25, 25, 25]
    Gamma: [0.3, 0.3, 0.3]
    kappa: 15.0                      # CL-HBVS; the Ad-HBVS baseline uses kappa = 0
    rho: 1.0
    T_e: 5.0
    tau_d: 5.0
    x_hat0: [1.0, 0.5, 0.5]
  plant:                             # simulate --plant NAME, sim_bridge plant:=NAME
    ideal: {}                        # the paper's plant: no rotor inertia, friction, noise, latency
    realistic:                       # a real Panda/FR3 with a RealSense-class camera
      rotor_inertia: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]   # kg m^2 (MuJoCo Menagerie's Panda)
      friction: gaz2019              # Gaz et al. 2019 identified sigmoid friction, or none
      joint_position_noise_std: 0.0  # rad
      joint_velocity_noise_std: 1.0e-3   # rad/s
      encoder_resolution: 1.1984225e-5   # rad (2 pi / 2^19)
      camera_latency_s: 0.060        # capture to delivery
      camera_latency_jitter_s: 0.010 # +- (uniform)
      exposure_s: 0.0                # motion blur over the exposure (0: none)
