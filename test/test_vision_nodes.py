"""feature_node and homography_node: end to end on rendered images, and their bad inputs."""

import os

import mujoco
import numpy as np
import pytest

from conftest import PAPER_SCENARIO, ROOT
from ros_helpers import Proc

CONFIG = os.path.join(ROOT, "config")


def _quat_to_R(q):
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=float))
    return R.reshape(3, 3)


def _key(msg):
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_vision_pipeline_matches_ground_truth_over_a_trajectory(ros_node, tmp_path):
    """Bridge (lockstep) + feature_node + homography_node: R_tilde and alpha_1 vs truth."""
    from geometry_msgs.msg import PolygonStamped, PoseStamped, TransformStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from clhbvs_ros.core.geometry import rotation_error
    from clhbvs_ros.core.robot_model import CameraMount, RobotModel
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.vision.reference import load_reference
    sc = load_scenario(PAPER_SCENARIO)
    ref = load_reference(os.path.join(CONFIG, "reference_pose_1.yaml"))
    mount = CameraMount(sc.e_R_c, sc.e_t_c)
    c_R_b_ref, c_t_b_ref = mount.world_in_camera(*RobotModel().ee_pose(ref.joint_positions))
    z_r1 = (c_R_b_ref @ sc.corners_world[0] + c_t_b_ref)[2]
    procs = [Proc("sim_bridge", "-p", "mode:=lockstep", "-p", "initial_pose:=pose1",
                  log_path=tmp_path / "bridge.log"),
             Proc("feature_node", "--params-file", os.path.join(CONFIG, "feature_node.yaml"),
                  log_path=tmp_path / "features.log"),
             Proc("homography_node", "--params-file", os.path.join(CONFIG, "homography_node.yaml"),
                  log_path=tmp_path / "homography.log")]
    try:
        got = {"tf": {}, "pts": {}, "pose": {}, "corners": {}}
        for topic, typ, name in (("/homography/transform", TransformStamped, "tf"),
                                 ("/homography/points", PolygonStamped, "pts"),
                                 ("/ground_truth/camera_pose", PoseStamped, "pose"),
                                 ("/ground_truth/tag_corners", PolygonStamped, "corners")):
            ros_node.create_subscription(typ, topic,
                                         lambda m, n=name: got[n].__setitem__(_key(m), m), 100)
        pub = ros_node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
        q_ref = ref.joint_positions
        cmd = Float64MultiArray()
        # joint PD (gravity by the bridge) along a slow trajectory around pose 1
        amp = np.array([0.12, 0.08, 0.1, 0.1, 0.15, 0.12, 0.3])

        def on_js(msg):
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            q_d = q_ref + amp * np.sin(0.8 * t) * np.minimum(t, 1.0)
            cmd.data = (60.0 * (q_d - np.array(msg.position))
                        - 8.0 * np.array(msg.velocity)).tolist()
            pub.publish(cmd)
        ros_node.create_subscription(JointState, "/joint_states", on_js, 10)
        assert ros_node.spin(lambda: len(got["tf"]) >= 90, 600.0), \
            "\n".join(p.output()[-2000:] for p in procs)
        rot, alpha, span = [], [], []
        for k in sorted(set(got["tf"]) & set(got["pose"]) & set(got["pts"])
                        & set(got["corners"])):
            r = got["tf"][k].transform.rotation
            R = _quat_to_R([r.w, r.x, r.y, r.z])
            o = got["pose"][k].pose.orientation
            R_true = _quat_to_R([o.w, o.x, o.y, o.z]).T @ c_R_b_ref.T
            rot.append(np.linalg.norm(rotation_error(R @ R_true.T)))
            span.append(np.linalg.norm(rotation_error(R_true)))
            alpha.append(abs(got["pts"][k].polygon.points[0].z
                             - z_r1 / got["corners"][k].polygon.points[0].z))
        assert len(rot) >= 80
        print(f"\n{len(rot)} frames, true |R_tilde| up to {max(span):.3f} rad: rotation error "
              f"median {np.median(rot):.2e}, max {max(rot):.2e} rad; alpha_1 error median "
              f"{np.median(alpha):.2e}, max {max(alpha):.2e}")
        assert max(span) > 0.1                     # the camera really moved
        # With the reference's normal held fixed (refine_with_known_normal, the default),
        # measured: R_tilde median 5.3e-4, max 2.2e-3 rad; alpha_1 max 5.2e-4 (decomposition
        # alone: 9.5e-4 / 4.1e-3 rad and 1.13e-3). 4 corners of a 12 cm tag with 0.02 px
        # corner error do not reach 1e-3 rad on every frame (see docs/nodes.md).
        assert np.median(rot) <= 1e-3
        assert max(rot) <= 3.5e-3
        assert np.median(alpha) <= 3e-4
        assert max(alpha) <= 1e-3                  # the goal: 1e-3
    finally:
        for p in procs:
            assert p.stop() == 0, p.output()[-2000:]


def _image(arr, stamp_ns, encoding=None):
    from sensor_msgs.msg import Image
    from clhbvs_ros.nodes.stamps import ns_stamp
    msg = Image()
    msg.header.stamp = ns_stamp(stamp_ns)
    msg.header.frame_id = "camera_color_optical_frame"
    msg.height, msg.width = arr.shape[0], arr.shape[1]
    msg.encoding = encoding or ("mono8" if arr.ndim == 2 else "rgb8")
    msg.step = arr.shape[1] * (1 if arr.ndim == 2 else arr.shape[2])
    msg.data = arr.tobytes()
    return msg


def _info(stamp_ns, K):
    from sensor_msgs.msg import CameraInfo
    from clhbvs_ros.nodes.stamps import ns_stamp
    info = CameraInfo()
    info.header.stamp = ns_stamp(stamp_ns)
    info.width, info.height = 640, 480
    info.k = np.asarray(K, dtype=float).ravel().tolist()
    info.d = [0.0] * 5
    return info


@pytest.fixture(scope="module")
def tag_image():
    os.environ.setdefault("MUJOCO_GL", "egl")
    from clhbvs_ros.core.scenario import load_scenario
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    sc = load_scenario(PAPER_SCENARIO)
    b = BridgePhysics(sc)
    cam = CameraRenderer(b.model, 640, 480)
    img = cam.render(sc.q0).copy()
    cam.close()
    return img, sc.K


def _shifted_left(img, cols):
    """The image moved ``cols`` columns left, white behind: the same size as the CameraInfo's
    (a cropped image is refused for its size before any detection)."""
    out = np.full_like(img, 255)
    out[:, :img.shape[1] - cols] = img[:, cols:]
    return out


def test_feature_node_bad_inputs_are_named_and_survived(ros_node, tmp_path, tag_image):
    from geometry_msgs.msg import PolygonStamped
    from sensor_msgs.msg import CameraInfo, Image
    img, K = tag_image
    node = Proc("feature_node", "-p", "info_timeout_s:=0.3", log_path=tmp_path / "f.log")
    try:
        out = []
        ros_node.create_subscription(PolygonStamped, "/features/corners", out.append, 10)
        pub_img = ros_node.create_publisher(Image, "/camera/color/image_raw", 10)
        pub_info = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        assert ros_node.spin(lambda: pub_img.get_subscription_count() > 0
                             and pub_info.get_subscription_count() > 0, 20.0)
        t = [10**9]

        def send(arr, info_K=K, encoding=None, with_info=True):
            t[0] += 33_000_000
            if with_info:
                pub_info.publish(_info(t[0], info_K))
            pub_img.publish(_image(arr, t[0], encoding))
            ros_node.spin(lambda: False, 0.15)

        send(img)                                           # a good frame first
        assert ros_node.spin(lambda: len(out) == 1, 5.0), node.output()
        assert len(out[0].polygon.points) == 4
        cases = [
            (lambda: send(np.full_like(img, 255)), "no tag36h11 tag found"),
            (lambda: send(_shifted_left(img, 262)), "partially outside"),
            (lambda: send(img, encoding="32FC1"), "encoding '32FC1' is not supported"),
            (lambda: send(np.zeros((0, 0), np.uint8)), "zero size"),
            (lambda: send(img, info_K=np.zeros((3, 3))), "intrinsics K are invalid"),
            (lambda: send(img, with_info=False), "no CameraInfo with its stamp"),
        ]
        for i, (action, needle) in enumerate(cases):
            action()
            assert node.wait_for(needle, 5.0), (needle, node.output())
        # each bad frame but the one without CameraInfo gives an explicit empty message
        assert ros_node.spin(lambda: len(out) == 6, 5.0)
        assert node.alive() and all(len(m.polygon.points) == 0 for m in out[1:])
        send(img)                                            # and it still works
        assert ros_node.spin(lambda: len(out) == 7, 5.0)
        assert len(out[-1].polygon.points) == 4
    finally:
        assert node.stop() == 0


def test_feature_node_wrong_tag_id(ros_node, tmp_path, tag_image):
    from sensor_msgs.msg import CameraInfo, Image
    img, K = tag_image
    node = Proc("feature_node", "-p", "tag_id:=5", log_path=tmp_path / "f.log")
    try:
        pub_img = ros_node.create_publisher(Image, "/camera/color/image_raw", 10)
        pub_info = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        # both matched: a CameraInfo published before its subscriber matched is lost
        assert ros_node.spin(lambda: pub_img.get_subscription_count() > 0
                             and pub_info.get_subscription_count() > 0, 20.0)
        pub_info.publish(_info(5, K))
        pub_img.publish(_image(img, 5))
        assert node.wait_for("tag id 5 not found (saw ids [0])", 10.0), node.output()
    finally:
        assert node.stop() == 0


def test_feature_node_rejects_a_bad_family_at_start(tmp_path):
    node = Proc("feature_node", "-p", "tag_family:=tag99x", log_path=tmp_path / "f.log")
    node.p.wait(timeout=30)
    assert node.stop() == 2 and "parameter tag_family = 'tag99x'" in node.output()


def test_homography_node_degenerate_frames_and_switch(ros_node, tmp_path):
    from geometry_msgs.msg import Point32, PolygonStamped, TransformStamped
    from sensor_msgs.msg import CameraInfo
    from std_msgs.msg import String
    from clhbvs_ros.nodes.stamps import ns_stamp
    from clhbvs_ros.vision.reference import load_reference
    ref1 = load_reference(os.path.join(CONFIG, "reference_pose_1.yaml"))
    node = Proc("homography_node", "--params-file", os.path.join(CONFIG, "homography_node.yaml"),
                "-p", "max_reprojection_px:=1.0", log_path=tmp_path / "h.log")
    try:
        out = []
        ros_node.create_subscription(TransformStamped, "/homography/transform", out.append, 10)
        invalid = []
        ros_node.create_subscription(PolygonStamped, "/homography/points",
                                     lambda m: invalid.append(m) if not m.polygon.points
                                     else None, 10)
        pub = ros_node.create_publisher(PolygonStamped, "/features/corners", 10)
        pub_info = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        pub_ref = ros_node.create_publisher(String, "/clhbvs/reference", 10)
        assert ros_node.spin(lambda: pub.get_subscription_count() > 0
                             and pub_ref.get_subscription_count() > 0, 20.0)
        pub_info.publish(_info(0, [[612, 0, 322], [0, 612, 234], [0, 0, 1]]))
        ros_node.spin(lambda: False, 0.3)
        t = [0]

        def send(points):
            t[0] += 33_000_000
            msg = PolygonStamped()
            msg.header.stamp = ns_stamp(t[0])
            msg.polygon.points = [Point32(x=float(u), y=float(v), z=0.0) for u, v in points]
            pub.publish(msg)
            ros_node.spin(lambda: False, 0.15)

        send(ref1.pixels)                                    # at the reference: R = I
        assert ros_node.spin(lambda: len(out) == 1, 5.0), node.output()
        assert abs(out[0].transform.rotation.w - 1.0) < 1e-9
        send([[100, 100], [200, 200], [300, 300], [100, 300]])
        assert node.wait_for("collinear", 5.0), node.output()
        send(ref1.pixels[:3])
        assert node.wait_for("do not match", 5.0), node.output()
        assert ros_node.spin(lambda: len(invalid) == 2, 5.0)     # explicit "invalid" frames
        pub_ref.publish(String(data="pose7"))
        assert node.wait_for("unknown reference 'pose7'", 5.0)
        pub_ref.publish(String(data="pose2"))
        ros_node.spin(lambda: False, 0.3)
        send(ref1.pixels)
        assert node.wait_for("reference switched from 'pose1' to 'pose2'", 5.0), node.output()
        assert ros_node.spin(lambda: len(out) == 2, 5.0)
        assert abs(out[1].transform.rotation.w - 1.0) > 1e-4  # pose 1 seen from pose 2
        assert node.alive()
    finally:
        assert node.stop() == 0
