"""The rotation prior of homography_node for reference files without ``normal``.

An ambiguous first frame (two physical decompositions) against such a reference is told
apart with c_R_cr from forward kinematics of the latest joint state and the reference's
joint_positions; without joint states, one log line says what is missing and a later frame
with a prior recovers.
"""

import numpy as np
import pytest
import yaml

from conftest import PAPER_SCENARIO
from ros_helpers import Proc

#: R_tilde error allowed with the prior: exact pixels, rounded to float32 by Point32
#: (~3e-5 px; measured 5e-7 rad); the other physical solution is 0.1-0.23 rad off
R_TOL_RAD = 1e-5


def _scene():
    from clhbvs_ros.core.robot_model import CameraMount, RobotModel
    from clhbvs_ros.core.scenario import load_scenario
    sc = load_scenario(PAPER_SCENARIO)
    return sc, RobotModel(), CameraMount(sc.e_R_c, sc.e_t_c)


def _view(sc, robot, mount, q):
    """(pixels of the tag's corners, c_R_b) of the camera at joint positions q."""
    c_R_b, c_t_b = mount.world_in_camera(*robot.ee_pose(np.asarray(q, float)))
    c = sc.corners_world @ c_R_b.T + c_t_b
    return (c @ sc.K.T)[:, :2] / c[:, 2:3], c_R_b


def _reference_file(path, name, sc, robot, mount, q_r):
    """A reference pose file without ``normal``: pixels seen at q_r, its joint positions."""
    p_r, _ = _view(sc, robot, mount, q_r)
    ref = {"name": name, "pixels": [float(v) for v in p_r.ravel()], "frames": 1,
           "stamp": 0.0, "joint_positions": [float(v) for v in q_r]}
    with open(path, "w") as f:
        yaml.safe_dump({"/**": {"ros__parameters": {"reference": ref}}}, f)
    return str(path)


def _angle(R):
    from clhbvs_ros.core.geometry import rotation_error
    return float(np.linalg.norm(rotation_error(R)))


def test_rotation_prior_from_serialized_joint_states():
    """c_R_cr from the raw bytes (names in any order, extra joints) equals the truth; a
    missing joint, no message or no joint_positions give a reason, not an exception."""
    from clhbvs_ros.lib.cdr import JointStateSerializer
    from clhbvs_ros.vision.rotation_prior import RotationPrior
    sc, robot, mount = _scene()
    names = [f"panda_joint{i}" for i in range(1, 8)]
    prior = RotationPrior(robot, mount, names, "/joint_states")
    q_r = sc.references["pose1"]
    assert prior.rotation(q_r) == (None, "no joint state received on /joint_states")
    order = [6, 2, 0, 4, 1, 5, 3]
    wire = ["panda_finger_joint1"] + [names[i] for i in order]
    q = sc.q0
    prior.store(JointStateSerializer(wire).serialize(
        1, 0, np.r_[0.04, q[order]], np.zeros(8), np.zeros(8)))
    R, why = prior.rotation(q_r)
    _, c_R_b = _view(sc, robot, mount, q)
    _, cr_R_b = _view(sc, robot, mount, q_r)
    assert why is None and _angle(R @ (c_R_b @ cr_R_b.T).T) < 1e-12
    assert prior.rotation(None)[1] == "the reference file has no joint_positions"
    assert "are not 7 finite numbers" in prior.rotation(q_r[:6])[1]
    prior.store(JointStateSerializer(names[:6]).serialize(2, 0, q[:6], np.zeros(6),
                                                          np.zeros(6)))
    assert prior.rotation(q_r)[1].startswith("the joint state on /joint_states has no "
                                             "panda_joint7")
    prior.store(b"\x07junk")
    assert "cannot be parsed" in prior.rotation(q_r)[1]


def test_first_frame_at_the_reference_does_not_fix_a_noise_normal():
    """A first frame at the reference (|t_d| ~ 1e-3 with 0.02 px corner noise) decomposed
    with the prior must not hand its noise normal to later frames far from the reference:
    with ``prior_min_translation`` = 0.05 (homography_node's default) the prior keeps
    selecting and every later frame is right; keeping that normal (0) picks the wrong
    solution on a good part of them."""
    from clhbvs_ros.core import homography as hg
    from clhbvs_ros.core.robot_model import camera_rotation
    sc, robot, mount = _scene()
    rng = np.random.default_rng(7)
    wrong = {0.0: 0, 0.05: 0}
    frames = 0
    for name in ("pose1", "pose2", "pose3"):
        q_r = sc.references[name]
        p_r, _ = _view(sc, robot, mount, q_r)
        later = [sc.q0] + [q for n, q in sc.references.items() if n != name]
        for _ in range(40):
            p_first = p_r + rng.normal(0.0, 0.02, p_r.shape)       # at the reference
            views = [(q, _view(sc, robot, mount, q)[0] + rng.normal(0.0, 0.02, (4, 2)))
                     for q in later]
            frames += len(views)
            for min_t in wrong:
                tracker = hg.HomographyTracker(sc.K, p_r, prior_min_translation=min_t)
                tracker.update(p_first, R_prior=np.eye(3))
                for q, p in views:
                    R_true = camera_rotation(robot, mount, q, q_r)
                    R_prior = R_true if tracker.n_r is None else None
                    wrong[min_t] += _angle(tracker.update(p, R_prior).R @ R_true.T) > 0.02
    print(f"\nlater frames with a wrong R_tilde (> 0.02 rad) of {frames}: {wrong[0.0]} keeping "
          f"the first frame's normal, {wrong[0.05]} with prior_min_translation = 0.05")
    assert wrong[0.05] == 0
    assert wrong[0.0] > frames // 10          # the hazard is real


def test_homography_node_ambiguous_first_frame_without_normal(ros_node, tmp_path):
    """Reference files without ``normal``, first frames ambiguous (two physical solutions).

    Without joint states: invalid frames and ONE log line naming the missing joint state.
    Then with joint states: the prior picks R_tilde within R_TOL_RAD of the truth (the other
    solution is > 0.05 rad off), the learned normal keeps later frames right, and after a
    switch to another such reference the prior picks again.
    """
    from geometry_msgs.msg import Point32, PolygonStamped, TransformStamped
    from sensor_msgs.msg import CameraInfo, JointState
    from std_msgs.msg import String
    from clhbvs_ros.core import homography as hg
    from clhbvs_ros.core.geometry import rotation_from_quaternion
    from clhbvs_ros.nodes.stamps import ns_stamp
    sc, robot, mount = _scene()
    files = [_reference_file(tmp_path / f"ref_{n}.yaml", n, sc, robot, mount,
                             sc.references[n]) for n in ("pose1", "pose2")]
    cr_R_b = {n: _view(sc, robot, mount, sc.references[n])[1] for n in ("pose1", "pose2")}
    p_r = {n: _view(sc, robot, mount, sc.references[n])[0] for n in ("pose1", "pose2")}
    # current views: the start q0 and reference pose 3, both ambiguous against both
    views = {"q0": sc.q0, "pose3": sc.references["pose3"]}
    for n in ("pose1", "pose2"):
        for q in views.values():
            p, _ = _view(sc, robot, mount, q)
            with pytest.raises(hg.HomographyError, match="ambiguous"):
                hg.compute(p, p_r[n], sc.K)
    node = Proc("homography_node", "-p", f"reference_files:=[{files[0]}, {files[1]}]",
                log_path=tmp_path / "h.log")
    try:
        out, invalid = [], []
        ros_node.create_subscription(TransformStamped, "/homography/transform", out.append, 10)
        ros_node.create_subscription(PolygonStamped, "/homography/points",
                                     lambda m: invalid.append(m) if not m.polygon.points
                                     else None, 10)
        pub = ros_node.create_publisher(PolygonStamped, "/features/corners", 10)
        pub_info = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        pub_js = ros_node.create_publisher(JointState, "/joint_states", 10)
        pub_ref = ros_node.create_publisher(String, "/clhbvs/reference", 10)
        assert ros_node.spin(lambda: pub.get_subscription_count() > 0
                             and pub_ref.get_subscription_count() > 0, 20.0), node.output()
        ros_node.spin(lambda: pub_js.get_subscription_count() > 0, 5.0)
        info = CameraInfo()
        info.width, info.height = 640, 480
        info.k = sc.K.ravel().tolist()
        pub_info.publish(info)
        ros_node.spin(lambda: False, 0.3)
        t = [0]

        def send(q):
            t[0] += 33_000_000
            msg = PolygonStamped()
            msg.header.stamp = ns_stamp(t[0])
            msg.polygon.points = [Point32(x=float(u), y=float(v), z=0.0)
                                  for u, v in _view(sc, robot, mount, q)[0]]
            pub.publish(msg)

        def joint_state(q):
            js = JointState()
            js.name = [f"panda_joint{i}" for i in range(1, 8)]
            js.position = [float(v) for v in q]
            pub_js.publish(js)
            ros_node.spin(lambda: False, 0.2)

        def check(n, q, k):
            assert ros_node.spin(lambda: len(out) > k, 5.0), node.output()
            r = out[k].transform.rotation
            R = rotation_from_quaternion((r.w, r.x, r.y, r.z))
            R_true = _view(sc, robot, mount, q)[1] @ cr_R_b[n].T
            assert out[k].child_frame_id == n
            err = _angle(R @ R_true.T)
            p, _ = _view(sc, robot, mount, q)
            x_r = np.c_[p_r[n], np.ones(4)] @ np.linalg.inv(sc.K).T
            x = np.c_[p, np.ones(4)] @ np.linalg.inv(sc.K).T
            H = hg.euclidean_homography(hg.estimate_projective_homography(p, p_r[n]), sc.K,
                                        x_r)
            other = max(_angle(s.R @ R_true.T)
                        for s in hg.visible_solutions(hg.decompose(H), x_r, x))
            print(f"\n{n} seen from {[k_ for k_, v in views.items() if v is q][0]}: R_tilde "
                  f"error {err:.2e} rad (the other physical solution: {other:.3f} rad)")
            assert err < R_TOL_RAD and other > 0.05

        # 1. no joint state yet: invalid frames, one line naming what is missing
        for _ in range(4):
            send(sc.q0)
            ros_node.spin(lambda: False, 0.1)
        assert ros_node.spin(lambda: len(invalid) >= 4, 5.0), node.output()
        assert not out
        log = node.output()
        print(f"\nwithout joint states: {len(invalid)} invalid frames, "
              f"{log.count('no rotation prior')} line(s) 'no rotation prior'")
        assert log.count("no rotation prior") == 1, log
        assert "no joint state received on /joint_states" in log, log
        # 2. joint states come: the next ambiguous frame recovers with the prior
        joint_state(sc.q0)
        send(sc.q0)
        check("pose1", views["q0"], 0)
        assert node.wait_for("decomposition chosen by the joint-state rotation prior", 5.0)
        assert "its n_r = " in node.output()         # far from the reference: normal kept
        # 3. later frames: the normal learned from that frame selects (stale joint state)
        send(views["pose3"])
        check("pose1", views["pose3"], 1)
        # 4. switch to another reference without normal: the prior again
        pub_ref.publish(String(data="pose2"))
        ros_node.spin(lambda: False, 0.3)
        joint_state(views["pose3"])
        send(views["pose3"])
        check("pose2", views["pose3"], 2)
        assert node.output().count("no rotation prior") == 1
        assert node.alive()
    finally:
        assert node.stop() == 0, node.output()[-3000:]


def test_homography_node_refuses_a_bad_robot_for_the_prior(tmp_path):
    """The prior's robot parameters are checked at start (one line, exit code 2) when a
    reference file has no normal."""
    sc, robot, mount = _scene()
    ref = _reference_file(tmp_path / "ref.yaml", "pose1", sc, robot, mount,
                          sc.references["pose1"])
    for arg, needle in (("robot_model:=/nonexistent/arm.xml", "parameter robot_model/ee_frame"),
                        ("flange_T_camera.R:=[1.0, 0.0, 0.0, 0.0, 1.0, 0.2, 0.0, 0.0, 1.0]",
                         "parameter flange_T_camera.R = "),
                        ("prior_min_translation:=-0.1", "parameter prior_min_translation = -0.1")):
        node = Proc("homography_node", "-p", f"reference_files:=[{ref}]", "-p", arg,
                    log_path=tmp_path / "h.log")
        node.p.wait(timeout=30)
        out = node.output()
        assert node.stop() == 2, out
        assert needle in out and "Traceback" not in out, out


def test_rendered_pipeline_with_a_reference_without_normal(ros_node, tmp_path):
    """sim_bridge (lockstep, 1 kHz /joint_states) + feature_node + homography_node against
    reference pose 2's rendered file without its normal, the arm moving around pose 1:
    every frame with the tag from the first measured one on is measured and none takes the
    wrong solution (R_tilde vs ground truth)."""
    from geometry_msgs.msg import PolygonStamped, PoseStamped, TransformStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from clhbvs_ros.core import homography as hg
    from clhbvs_ros.core.geometry import rotation_from_quaternion
    from clhbvs_ros.lib.paths import config_path
    from clhbvs_ros.vision.reference import load_reference
    sc, robot, mount = _scene()
    ref = load_reference(config_path("reference_pose_2.yaml"))
    ref.normal = None
    ref_file = tmp_path / "pose2_without_normal.yaml"
    ref_file.write_text(ref.to_yaml())
    cr_R_b = _view(sc, robot, mount, ref.joint_positions)[1]
    p1, c_R_b1 = _view(sc, robot, mount, sc.references["pose1"])
    p2 = _view(sc, robot, mount, ref.joint_positions)[0]
    x_r = np.c_[p2, np.ones(4)] @ np.linalg.inv(sc.K).T
    x = np.c_[p1, np.ones(4)] @ np.linalg.inv(sc.K).T
    H = hg.euclidean_homography(hg.estimate_projective_homography(p1, p2), sc.K, x_r)
    wrong = max(_angle(s.R @ (c_R_b1 @ cr_R_b.T).T)
                for s in hg.visible_solutions(hg.decompose(H), x_r, x))
    procs = [Proc("sim_bridge", "-p", "mode:=lockstep", "-p", "initial_pose:=pose1",
                  log_path=tmp_path / "bridge.log"),
             Proc("feature_node", "--params-file", config_path("feature_node.yaml"),
                  log_path=tmp_path / "features.log"),
             Proc("homography_node", "--params-file", config_path("homography_node.yaml"), "-p",
                  f"reference_files:=[{ref_file}]", "-p", "reference:=pose2",
                  log_path=tmp_path / "homography.log")]
    try:
        tf, pose, invalid, seen = {}, {}, [], set()
        key = _stamp_key
        ros_node.create_subscription(PolygonStamped, "/features/corners",
                                     lambda m: seen.add(key(m)) if m.polygon.points
                                     else None, 100)
        done = set()                 # frames with a transform or an invalid message
        held = []                    # a joint state waiting for its frame (as the controller)

        def on_tf(m):
            tf[key(m)] = m

        def on_points(m):
            done.add(key(m))
            if not m.polygon.points:
                invalid.append(key(m))
            if held:
                on_js(held.pop())
        ros_node.create_subscription(TransformStamped, "/homography/transform", on_tf, 100)
        ros_node.create_subscription(PoseStamped, "/ground_truth/camera_pose",
                                     lambda m: pose.__setitem__(key(m), m), 100)
        ros_node.create_subscription(PolygonStamped, "/homography/points", on_points, 100)
        pub = ros_node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
        q_ref = sc.references["pose1"]
        amp = 0.5 * np.array([0.12, 0.08, 0.1, 0.1, 0.15, 0.12, 0.3])   # the tag in view
        cmd = Float64MultiArray()

        def on_js(msg):          # joint PD (gravity by the bridge) around pose 1
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            # like controller_node in lockstep (vision_delay_s 0.01): a joint state 10 ms
            # after a frame waits for that frame's measurement, so that the arm has not
            # moved on by seconds when homography_node takes its prior (under load it had)
            due = [k for k in pose if k not in done and k * 1e-9 <= t - 0.01 + 1e-9]
            if due:
                held[:] = [msg]
                return
            q_d = q_ref + amp * np.sin(0.8 * t) * np.minimum(t, 1.0)
            cmd.data = (60.0 * (q_d - np.array(msg.position))
                        - 8.0 * np.array(msg.velocity)).tolist()
            pub.publish(cmd)
        ros_node.create_subscription(JointState, "/joint_states", on_js, 10)
        assert ros_node.spin(lambda: len(tf) >= 60, 600.0), \
            "\n".join(p.output()[-2000:] for p in procs)
        err = []
        for k in sorted(set(tf) & set(pose)):
            r, o = tf[k].transform.rotation, pose[k].pose.orientation
            R = rotation_from_quaternion((r.w, r.x, r.y, r.z))
            R_true = rotation_from_quaternion((o.w, o.x, o.y, o.z)).T @ cr_R_b.T
            err.append(_angle(R @ R_true.T))
        # the tag was seen; frames before the first measured one may be invalid: under load
        # the node's joint-state subscription can match after the first frames, which then
        # have no prior (one warning), and the first frame with a prior recovers
        first = min(tf)
        invalid = [k for k in invalid if k in seen and k > first]
        print(f"\n{len(err)} frames against pose 2 without normal, invalid {len(invalid)}: "
              f"R_tilde error median {np.median(err):.1e}, max {max(err):.1e} rad (the wrong "
              f"solution at pose 1: {wrong:.3f} rad)")
        assert len(err) >= 55 and not invalid
        assert max(err) < 0.02 < wrong
        assert "decomposition chosen by the joint-state rotation prior" in procs[2].output()
    finally:
        for p in procs:
            assert p.stop() == 0, p.output()[-2000:]


def _stamp_key(msg):
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
