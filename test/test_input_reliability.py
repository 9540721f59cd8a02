"""Hostile inputs to the vision nodes, the recorder, teach_reference, the bridge and the CLI.

Table-driven: each table's cases go to one node start-up; the count of cases tried per
input class is listed in docs/reliability.md (the tests assert the tables' lengths).
"""

import os
import re

import numpy as np
import pytest

from conftest import ROOT

CONFIG = os.path.join(ROOT, "config")


# -- integers for float parameters (every node declares through nodes.params.declare) -----
INT_FOR_FLOAT = [
    # (override as ROS parses it from -p, default, expected value)
    ("stop_at_sim_time_s", 100, -1.0, 100.0),
    ("drain_s", 0, 0.5, 0.0),
    ("hold_damping", [10, 10, 10, 10, 3, 3, 3], [1.0] * 7, [10.0] * 4 + [3.0] * 3),
    ("queue_depth", 7, 2000, 7),                 # integers stay integers
    ("flag", True, False, True),                 # a bool is no number
]


def test_integer_values_are_accepted_for_float_parameters():
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from clhbvs_ros.nodes.params import ConfigError, declare
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "142")))
    try:
        overrides = [Parameter(name, value=v) for name, v, _, _ in INT_FOR_FLOAT]
        node = Node("int_for_float", context=ctx, parameter_overrides=overrides)
        got = declare(node, {name: (d, "") for name, _, d, _ in INT_FOR_FLOAT})
        for name, _, _, want in INT_FOR_FLOAT:
            assert got[name] == want and type(got[name]) is type(want), (name, got[name])
        # at run time too
        res = node.set_parameters([Parameter("stop_at_sim_time_s", value=42)])
        assert res[0].successful and node.get_parameter("stop_at_sim_time_s").value == 42.0
        # a string for a float is still refused with the field named
        bad = Node("str_for_float", context=ctx,
                   parameter_overrides=[Parameter("drain_s", value="abc")])
        with pytest.raises(ConfigError, match="parameter drain_s = abc"):
            declare(bad, {"drain_s": (0.5, "")})
        node.destroy_node()
        bad.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert len(INT_FOR_FLOAT) == 5


# -- feature_node: images and CameraInfo -------------------------------------------------
@pytest.fixture(scope="module")
def tag_image():
    """A rendered 640x480 view of the paper's tag, and K."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from clhbvs_ros.core.scenario import load_scenario
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    sc = load_scenario(os.path.join(CONFIG, "scenarios", "paper.yaml"))
    cam = CameraRenderer(BridgePhysics(sc).model, 640, 480)
    img = cam.render(sc.q0).copy()
    cam.close()
    return img, sc.K


def _image(arr, stamp_ns):
    from sensor_msgs.msg import Image
    from clhbvs_ros.nodes.stamps import ns_stamp
    msg = Image()
    msg.header.stamp = ns_stamp(stamp_ns)
    msg.height, msg.width = arr.shape[0], arr.shape[1]
    msg.encoding = "mono8" if arr.ndim == 2 else "rgb8"
    msg.step = arr.shape[1] * (1 if arr.ndim == 2 else 3)
    msg.data = arr.tobytes()
    return msg


def _info(stamp_ns, K, D=(0.0,) * 5):
    from sensor_msgs.msg import CameraInfo
    from clhbvs_ros.nodes.stamps import ns_stamp
    info = CameraInfo()
    info.header.stamp = ns_stamp(stamp_ns)
    info.width, info.height = 640, 480
    info.k = np.asarray(K, dtype=float).ravel().tolist()
    info.d = [float(v) for v in D]
    return info


_SMALL = "too small for tag detection"
_BAD_D = "CameraInfo D"
FEATURE_CASES = [
    # (image (None: the tag image), D, what the node must say): the AprilTag
    # library crashes on images <= 4 px high; distortion that cannot undistort
    (np.zeros((1, 1), np.uint8), None, _SMALL),
    (np.zeros((4, 4), np.uint8), None, _SMALL),
    (np.zeros((1, 640), np.uint8), None, _SMALL),
    (np.zeros((4, 640, 3), np.uint8), None, _SMALL),
    (np.zeros((1, 100000), np.uint8), None, _SMALL),
    (np.zeros((640, 1), np.uint8), None, _SMALL),
    (None, [float("nan"), 0, 0, 0, 0], _BAD_D),
    (None, [float("inf"), 0, 0, 0, 0], _BAD_D),
    (None, [0, 0, float("-inf"), 0, 0], _BAD_D),
    (None, [1e6, 0, 0, 0, 0], _BAD_D),
    (None, [-1e6, 0, 0, 0, 0], _BAD_D),
    (None, [1e6] * 5, _BAD_D),
    (None, [0.1, 0.0, 0.0], _BAD_D),              # no distortion model has 3 values
]


def test_feature_node_tiny_images_and_bad_distortion(ros_node, tmp_path, tag_image):
    """Each case gives an explicit empty frame and a named reason."""
    from geometry_msgs.msg import PolygonStamped
    from sensor_msgs.msg import CameraInfo, Image
    from ros_helpers import Proc
    img, K = tag_image
    node = Proc("feature_node", log_path=tmp_path / "f.log")
    try:
        out = []
        ros_node.create_subscription(PolygonStamped, "/features/corners", out.append, 50)
        pub_img = ros_node.create_publisher(Image, "/camera/color/image_raw", 10)
        pub_info = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        assert ros_node.spin(lambda: pub_img.get_subscription_count() > 0
                             and pub_info.get_subscription_count() > 0, 20.0)
        t = [10**9]

        def send(arr, D):
            t[0] += 33_000_000
            pub_info.publish(_info(t[0], K, (0.0,) * 5 if D is None else D))
            pub_img.publish(_image(img if arr is None else arr, t[0]))
            n = len(out)
            assert ros_node.spin(lambda: len(out) > n, 5.0), node.output()[-2000:]
            return out[-1]

        assert len(send(None, None).polygon.points) == 4        # a good frame first
        for i, (arr, D, needle) in enumerate(FEATURE_CASES):
            msg = send(arr, D)
            assert node.alive(), (i, node.output()[-2000:])
            assert len(msg.polygon.points) == 0, (i, D, [(p.x, p.y) for p in msg.polygon.points])
            assert node.wait_for(needle, 5.0), (i, needle)
        good = send(None, [0.02, -0.01, 0.0, 0.0, 0.0])           # plausible D still works
        assert len(good.polygon.points) == 4 and all(
            np.isfinite([p.x for p in good.polygon.points]))
    finally:
        assert node.stop() == 0, node.output()[-2000:]
    assert len(FEATURE_CASES) == 13


# -- homography_node: reference files that can never work, and an invalid CameraInfo -----
def _ref_file(tmp_path, fname, name, pixels, normal=(-0.369, 0.0514, 0.928)):
    from clhbvs_ros.vision.reference import ReferencePose
    n = None if normal is None else np.asarray(normal, float) / np.linalg.norm(normal)
    path = tmp_path / fname
    path.write_text(ReferencePose(name, pixels, n).to_yaml())
    return str(path)


_SQUARE = [[280, 260], [360, 262], [358, 180], [279, 178]]
REFERENCE_CASES = [
    # (pixels, normal, second file's name (duplicate) or None, needle)
    # (5 or more points are a board's reference, docs/scenarios.md#boards: fewer than 4 never work)
    (_SQUARE[:3], (-0.369, 0.0514, 0.928), None, "must be >= 4 (u, v) pairs"),
    ([[100, 100], [200, 200], [300, 300], [100, 300]], (0, 0, 1), None, "collinear"),
    ([[100, 100], [100, 100], [300, 300], [100, 300]], (0, 0, 1), None, "collinear or coincide"),
    ([[-20, 100], [200, 100], [200, 300], [-20, 300]], (0, 0, 1), None, "outside the image"),
    (_SQUARE, (0.369, -0.0514, -0.928), None, "points towards the camera"),
    (_SQUARE, (-0.369, 0.0514, 0.928), "pose1", "both name their reference 'pose1'"),
]


def test_homography_node_refuses_references_that_can_never_work(tmp_path):
    """Each bad reference file: one line naming the file and field, exit 2."""
    from ros_helpers import Proc
    for i, (pixels, normal, dup, needle) in enumerate(REFERENCE_CASES):
        files = [_ref_file(tmp_path, f"bad{i}.yaml", "pose1", pixels, normal)]
        if dup:
            files.insert(0, _ref_file(tmp_path, f"good{i}.yaml", dup, _SQUARE))
        node = Proc("homography_node", "-p", f"reference_files:=[{','.join(files)}]",
                    log_path=tmp_path / f"h{i}.log")
        try:
            node.p.wait(timeout=30)
        except Exception:
            pass                                   # still running: it accepted the file
        out = node.output()
        assert node.stop() == 2, (i, out)
        lines = [ln for ln in out.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out, (i, out)
    assert len(REFERENCE_CASES) == 6


def test_homography_node_names_an_invalid_camera_info(ros_node, tmp_path):
    """Features after an invalid CameraInfo: the reason is the bad K, not 'no
    CameraInfo yet'; a good CameraInfo then gives measurements again."""
    from geometry_msgs.msg import Point32, PolygonStamped
    from sensor_msgs.msg import CameraInfo
    from clhbvs_ros.nodes.stamps import ns_stamp
    from ros_helpers import Proc
    good = _ref_file(tmp_path, "good.yaml", "pose1", _SQUARE)
    node = Proc("homography_node", "-p", f"reference_files:=[{good}]",
                log_path=tmp_path / "h.log")
    try:
        pts = []
        ros_node.create_subscription(PolygonStamped, "/homography/points", pts.append, 10)
        pub = ros_node.create_publisher(PolygonStamped, "/features/corners", 10)
        pub_info = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        assert ros_node.spin(lambda: pub.get_subscription_count() > 0
                             and pub_info.get_subscription_count() > 0, 20.0)
        K = np.array([[612.0, 0, 322], [0, 612, 234], [0, 0, 1]])

        def frame(i):
            msg = PolygonStamped()
            msg.header.stamp = ns_stamp(i * 33_000_000)
            msg.polygon.points = [Point32(x=float(u), y=float(v)) for u, v in _SQUARE]
            n = len(pts)
            pub.publish(msg)
            assert ros_node.spin(lambda: len(pts) > n, 5.0), node.output()
            return pts[-1]

        singular = K.copy()
        singular[1, 0] = 612.0                     # rank 2
        pub_info.publish(_info(0, singular))
        ros_node.spin(lambda: False, 0.3)
        assert len(frame(1).polygon.points) == 0
        assert node.wait_for("the last CameraInfo's K is invalid", 5.0), node.output()
        assert "no CameraInfo yet" not in node.output()
        pub_info.publish(_info(0, K))
        ros_node.spin(lambda: False, 0.3)
        assert len(frame(2).polygon.points) == 4
    finally:
        assert node.stop() == 0, node.output()


# -- scenario validation (offline CLI and sim_bridge) and the CLI's output paths ----------
def _paper_dict():
    import yaml
    with open(os.path.join(CONFIG, "scenarios", "paper.yaml")) as f:
        return yaml.safe_load(f)


def _scenario_file(tmp_path, name, path, value):
    import copy
    import yaml
    d = copy.deepcopy(_paper_dict())
    node = d["scenario"]
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value(node[keys[-1]]) if callable(value) else value
    f = tmp_path / f"{name}.yaml"
    f.write_text(yaml.safe_dump(d))
    return str(f)


_Q0 = [0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047]
SCENARIO_CASES = [
    # (name, field, value, needle of the one-line error)
    ("singular_K", "camera.K", [[612, 612, 322], [612, 612, 234], [0, 0, 1]], "camera.K"),
    ("principal_point_outside", "camera.K", [[612, 0, 900], [0, 612, 234], [0, 0, 1]],
     "principal point"),
    ("collinear_corners", "tag.corners_world",
     [[0.5, -0.1, 0.0433], [0.6, 0.0, 0.0433], [0.7, 0.1, 0.0433], [0.45, -0.03, 0.0433]],
     "corners 1, 2, 3 are collinear"),
    ("q0_10_rad", "robot.q0", _Q0[:6] + [10.0], "'robot.q0': joint 7 = 10 rad is outside"),
    ("q0_joint4_limit", "robot.q0", _Q0[:3] + [0.5] + _Q0[4:], "joint 4 = 0.5 rad"),
    ("reference_out_of_limits", "references.pose2", lambda q: q[:6] + [4.0],
     "'references.pose2': joint 7 = 4 rad"),
    ("tag_behind_camera", "tag.corners_world",
     lambda c: [[x, y, 1.5] for x, y, _ in c], "behind the camera"),
    ("tag_outside_reference_image", "references.pose3",
     lambda q: [q[0] + 0.3] + q[1:], "'references.pose3': the tag is not inside"),
    ("bad_ee_frame", "robot.ee_frame", "panda_link99", "'panda_link99' is not a body"),
    ("urdf_model", "robot.model", "URDF", "is not a 7-joint arm"),
    ("garbage_model", "robot.model", "GARBAGE", "is not a MuJoCo MJCF model"),
    ("tiny_switch_period", "schedule.switch_period_s", 1e-6, "shorter than one camera frame"),
]


def test_cli_refuses_scenarios_that_cannot_work(tmp_path, capsys):
    """One line naming the field and value, exit 2, before any simulation."""
    from clhbvs_ros import simulate
    (tmp_path / "arm.urdf").write_text('<robot name="x"><link name="a"/></robot>')
    (tmp_path / "garbage.xml").write_text("not xml at all {")
    models = {"URDF": str(tmp_path / "arm.urdf"), "GARBAGE": str(tmp_path / "garbage.xml")}
    for name, field, value, needle in SCENARIO_CASES:
        f = _scenario_file(tmp_path, name, field, models.get(value, value)
                           if isinstance(value, str) else value)
        capsys.readouterr()
        code = simulate.main(["--scenario", f, "--duration", "0.2", "--quiet",
                              "--metrics", str(tmp_path / f"{name}.json")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and needle in err[0], (name, code, err)
        assert not (tmp_path / f"{name}.json").exists()
    assert len(SCENARIO_CASES) == 12


def test_cli_checks_output_paths_before_the_run(tmp_path, capsys):
    """A bad --metrics / --plot is refused at once (not after the whole run)."""
    import time
    from clhbvs_ros import simulate
    (tmp_path / "adir").mkdir()
    cases = [
        (["--metrics", str(tmp_path / "adir")], "--metrics: ", "is a directory"),
        (["--metrics", "/proc/m.json"], "--metrics: ", "not writable"),
        (["--metrics", str(tmp_path / "m.json"), "--plot", str(tmp_path / "p.xyz")],
         "--plot: ", "extension 'xyz'"),
        (["--metrics", str(tmp_path / "m.json"), "--plot", str(tmp_path / "adir")],
         "--plot: ", "is a directory"),
        (["--metrics", str(tmp_path / "m.json"), "--plot", "/proc/x/p.png"],
         "--plot: ", "cannot create the folder"),
    ]
    for args, option, needle in cases:
        capsys.readouterr()
        t0 = time.perf_counter()
        code = simulate.main(["--duration", "20", "--quiet", *args])
        wall = time.perf_counter() - t0
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and option in err[0] and needle in err[0], (args, err)
        assert wall < 5.0, (args, wall)              # 20 s of simulation take ~10x longer
        assert not (tmp_path / "m.json").exists()
    assert len(cases) == 5


def test_sim_bridge_refuses_scenarios_that_cannot_work(tmp_path):
    """The bridge side: a singular K and an out-of-limit q0 (the arm snapped at
    the limit) are refused at start with one line, exit 2."""
    from ros_helpers import Proc
    cases = [SCENARIO_CASES[0], SCENARIO_CASES[3]]
    for name, field, value, needle in cases:
        f = _scenario_file(tmp_path, name, field, value)
        node = Proc("sim_bridge", "-p", f"scenario:={f}", log_path=tmp_path / f"{name}.log")
        try:
            node.p.wait(timeout=30)
        except Exception:
            pass
        out = node.output()
        assert node.stop() == 2, (name, out[-2000:])
        lines = [ln for ln in out.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0], (name, out)


# -- recorder: SIGKILL, a topic that never appears, no /clock, unwritable output ----------
def test_recorder_killed_bag_is_recovered_and_nothing_waits_for_a_missing_topic(
        ros_node, tmp_path):
    """Recorder with an integer stop_at_sim_time_s, a listed topic
    nobody publishes and no /clock; SIGKILLed mid-run, its bag is recovered with
    bag_recover up to the last flush, stamped with wall time."""
    import signal
    import subprocess
    import sys
    import time
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from ros_helpers import Proc
    bag = str(tmp_path / "bag")
    rec = Proc("recorder", "-p", f"output:={bag}",
               "-p", "topics:=[/chatter,/never_published,/joint_states]",
               "-p", "stop_at_sim_time_s:=100", "-p", "flush_period_s:=0.5",
               log_path=tmp_path / "rec.log")
    try:
        pub = ros_node.create_publisher(String, "/chatter", 100)
        pub_js = ros_node.create_publisher(JointState, "/joint_states", 100)
        # /joint_states (subscribe_last) is subscribed within subscribe_last_wait_s (5 s),
        # not after type_timeout_s (30 s), although /never_published never appears
        t0 = time.monotonic()
        assert ros_node.spin(lambda: pub_js.get_subscription_count() > 0
                             and pub.get_subscription_count() > 0, 15.0), rec.output()
        waited = time.monotonic() - t0
        assert waited < 25.0, waited           # incl. the recorder's start-up under load
        assert rec.wait_for("no publisher yet for /never_published", 5.0), rec.output()
        wall0 = time.time_ns()
        sent = 0
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            pub.publish(String(data=f"m{sent}"))
            pub_js.publish(JointState(name=["j"], position=[float(sent)]))
            sent += 1
            ros_node.spin(lambda: False, 0.01)
        ros_node.spin(lambda: False, 1.2)              # > 2 flush periods after the last
        os.killpg(rec.p.pid, signal.SIGKILL)
        rec.p.wait(timeout=10)
    finally:
        rec.stop()
    assert not os.path.exists(os.path.join(bag, "metadata.yaml"))   # a killed recorder
    r = subprocess.run([sys.executable, "-m", "clhbvs_ros.bag_recover", bag],
                       capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode == 0, r.stderr
    with AnyReader([__import__("pathlib").Path(bag + "_recovered")]) as reader:
        got = {}
        stamps = []
        for conn, t_ns, raw in reader.messages():
            got[conn.topic] = got.get(conn.topic, 0) + 1
            stamps.append(t_ns)
    print(f"\nsent {sent} per topic; recovered {got}")
    assert got.get("/chatter") == sent and got.get("/joint_states") == sent, (got, sent)
    # no /clock: the bag time is the wall time of reception, not 0 for every message
    assert min(stamps) >= wall0 - 1e9 and max(stamps) <= time.time_ns()


def test_recorder_bad_outputs_one_line_exit_2(tmp_path):
    from ros_helpers import Proc
    cases = [("/proc/no/bag", "cannot create the bag"),
             (str(tmp_path), "exists already")]
    for i, (out, needle) in enumerate(cases):
        rec = Proc("recorder", "-p", f"output:={out}", "-p", "topics:=[/a]",
                   log_path=tmp_path / f"r{i}.log")
        try:
            rec.p.wait(timeout=30)
        except Exception:
            pass
        text = rec.output()
        assert rec.stop() == 2, text
        lines = [ln for ln in text.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in text, text


# -- sim_bridge: image sizes above 640x480, competing command publishers ------------------
def _lockstep_client(ros_node, torque=None):
    """Answer every joint state with zero torques (or ``torque(msg)``); return the log."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    pub = ros_node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
    states = []

    def on_js(msg):
        states.append(msg)
        pub.publish(Float64MultiArray(data=[0.0] * 7 if torque is None else torque(msg)))
    ros_node.create_subscription(JointState, "/joint_states", on_js, 10)
    return pub, states


def test_sim_bridge_renders_above_640x480_and_refuses_impossible_sizes(ros_node, tmp_path):
    """A 1280x960 camera renders in lockstep (no buffer error, no hang after one joint
    state, SIGINT exits cleanly); an image too large for the GL buffer
    is refused at start with one line naming camera.image_size, exit 2."""
    from sensor_msgs.msg import Image
    from ros_helpers import Proc
    hd = _scenario_file(tmp_path, "hd", "camera", lambda c: dict(
        c, image_size=[1280, 960], K=[[1224.0, 0, 644], [0, 1224.0, 468], [0, 0, 1]]))
    bridge = Proc("sim_bridge", "-p", f"scenario:={hd}", "-p", "mode:=lockstep",
                  log_path=tmp_path / "hd.log")
    try:
        images = []
        ros_node.create_subscription(Image, "/camera/color/image_raw", images.append, 5)
        _, states = _lockstep_client(ros_node)
        assert ros_node.spin(lambda: (len(images) >= 3 and len(states) >= 100)
                             or not bridge.alive(), 60.0) and bridge.alive(), \
            (len(images), len(states), bridge.output()[-3000:])
        assert (images[-1].width, images[-1].height) == (1280, 960)
        assert "camera disabled" not in bridge.output()
    finally:
        assert bridge.stop() == 0, bridge.output()[-3000:]         # SIGINT: a clean exit
    huge = _scenario_file(tmp_path, "huge", "camera", lambda c: dict(
        c, image_size=[40000, 30000], K=[[38250.0, 0, 20125], [0, 38250.0, 14625], [0, 0, 1]]))
    bridge = Proc("sim_bridge", "-p", f"scenario:={huge}", log_path=tmp_path / "huge.log")
    try:
        bridge.p.wait(timeout=60)
    except Exception:
        pass
    out = bridge.output()
    assert bridge.stop() == 2, out[-3000:]
    errors = [ln for ln in out.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and "camera.image_size = [40000, 30000]" in errors[0], out


def test_sim_bridge_second_command_publisher_holds_and_names_them(ros_node, tmp_path):
    """A second publisher of
    commands makes the bridge hold the arm, say so with both names, and keep stepping in
    lockstep; with one publisher left it applies commands again."""
    import subprocess
    import sys
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    from ros_helpers import domain_id, Proc
    bridge = Proc("sim_bridge", "-p", "mode:=lockstep", "-p", "initial_pose:=pose1",
                  log_path=tmp_path / "bridge.log")
    extra = []
    typed = None
    try:
        _, states = _lockstep_client(ros_node)
        assert ros_node.spin(lambda: len(states) >= 200, 60.0), bridge.output()[-3000:]
        ctx = ros_node.context
        # a wrong-type publisher from a node that appears now: named, not _NODE_NAME_UNKNOWN_
        # (another process: one participant cannot have both types on a topic)
        code = ("import rclpy, time; from std_msgs.msg import String; rclpy.init(); "
                "n = rclpy.create_node('wrong_typed'); "
                "n.create_publisher(String, '/effort_controller/commands', 10); "
                "time.sleep(60)")
        typed = subprocess.Popen([sys.executable, "-c", code], env=dict(
            os.environ, ROS_DOMAIN_ID=str(domain_id())), start_new_session=True)
        assert ros_node.spin(lambda: "type std_msgs/msg/String" in bridge.output(), 20.0), \
            bridge.output()[-3000:]
        # a second publisher of commands: +10 N m on the wrist at every joint state
        rogue = Node("rogue_commander", context=ctx)
        extra.append(rogue)
        rpub = rogue.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        rogue.create_subscription(JointState, "/joint_states", lambda m: rpub.publish(
            Float64MultiArray(data=[0.0] * 6 + [10.0])), 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(rogue)
        n0 = len(states)

        def spin_both(pred, timeout):
            import time
            end = time.monotonic() + timeout
            while time.monotonic() < end and not pred():
                ros_node.spin(lambda: False, 0.002)
                ex.spin_once(timeout_sec=0.0)
            return pred()
        assert spin_both(lambda: "2 publishers on /effort_controller/commands"
                         in bridge.output(), 15.0), bridge.output()[-3000:]
        n1 = len(states)
        assert spin_both(lambda: len(states) >= n1 + 500, 60.0)     # lockstep goes on
        wrist = [abs(m.velocity[6]) for m in states[n1 + 100:]]
        print(f"\nwrist |dq| while two publish: max {max(wrist):.3f} rad/s over "
              f"{len(wrist)} steps ({n1 - n0} steps before it was noticed)")
        assert max(wrist) < 0.5, max(wrist)     # held, not moving
        line = [ln for ln in bridge.output().splitlines() if "2 publishers" in ln][0]
        assert "/rogue_commander" in line and "/test_client" in line, line
        out = bridge.output()
        assert "_NODE_NAME_UNKNOWN_" not in out and "/wrong_typed" in out, out[-3000:]
        ex.remove_node(rogue)
        rogue.destroy_node()
        extra.remove(rogue)
        assert ros_node.spin(lambda: "one stream of commands on /effort_controller/commands"
                             in bridge.output(), 15.0), bridge.output()[-3000:]
    finally:
        for node in extra:
            node.destroy_node()
        if typed is not None:
            typed.kill()
            typed.wait(timeout=10)
        assert bridge.stop() == 0, bridge.output()[-3000:]


# -- teach_reference: poisoned and unusable frames ----------------------------------------
def _teach_frames(kind, good):
    """The feature messages' corners of one case (None: an empty "invalid" frame)."""
    rng = np.random.default_rng(3)
    frames = [good + rng.normal(0, 0.05, good.shape) for _ in range(60)]   # 30 are needed
    if kind == "nan":
        frames[7] = frames[7].copy()
        frames[7][2, 0] = np.nan
    elif kind == "huge":
        frames[12] = frames[12] + 2e29
    elif kind == "one_off":
        frames[3] = frames[3] + [[30.0, 0.0], [0, 0], [0, 0], [0, 0]]
    elif kind == "three_points":
        frames = [f[:3] for f in frames]
    elif kind == "empty":
        frames = [None] * 60
    elif kind == "collinear":
        line = np.array([[100.0, 100], [200, 200], [300, 300], [100, 300]])
        frames = [line + rng.normal(0, 0.05, line.shape) for _ in range(60)]
    elif kind == "moved":
        frames = [f + 20.0 * (i % 3) for i, f in enumerate(frames)]    # 3 places, 20 each
    elif kind == "outside":
        frames = [f + [700.0, 0.0] for f in frames]
    return frames


TEACH_CASES = [
    # (kind, CameraInfo K ("good", "zero", None: none sent), exit code, needle)
    ("nan", "good", 0, r"1 frame\(s\) left out: 1 not finite"),
    ("huge", "good", 0, r"1 frame\(s\) left out: 0 not finite, 1 farther than 2.0 px"),
    ("one_off", "good", 0, "1 farther than 2.0 px from the median"),
    ("good", None, 1, r"no CameraInfo on /t3/info within 20.0 s \(\d+ feature frames came\)"),
    ("good", "zero", 1, "CameraInfo K is invalid"),
    ("three_points", "good", 1, r"\d+ messages with 3 points \(expected the 4 corners\)"),
    ("empty", "good", 1, r"\d+ messages without a valid tag"),
    ("collinear", "good", 1, "are collinear"),
    ("moved", "good", 1, "frames agree within max_outlier_px"),
    ("outside", "good", 1, "outside the image 640x480"),
]


def test_teach_reference_rejects_outliers_and_never_writes_a_bad_file(ros_node, tmp_path):
    """One poisoned frame (NaN, 2e29 px, 30 px off) is left out and the file is the
    mean of the good ones; every unusable input exits 1 with its own reason and writes
    nothing. All cases run at once (one teach_reference per case, own topics)."""
    import time
    from geometry_msgs.msg import Point32, PolygonStamped
    from sensor_msgs.msg import CameraInfo
    from clhbvs_ros.nodes.stamps import ns_stamp
    from clhbvs_ros.vision.reference import load_reference
    from ros_helpers import Proc
    good = load_reference(os.path.join(CONFIG, "reference_pose_1.yaml")).pixels
    K = np.array([[612.0, 0, 322], [0, 612, 234], [0, 0, 1]])
    procs, pubs = [], []
    for i, (kind, k, code, _) in enumerate(TEACH_CASES):
        # the failures end at timeout_s after their start (all ten start at once; under
        # load that takes seconds): long enough for every frame to have come
        procs.append(Proc("teach_reference", "-p", f"output:={tmp_path}/ref{i}.yaml",
                          "-p", f"features_topic:=/t{i}/features",
                          "-p", f"camera_info_topic:=/t{i}/info",
                          "-p", f"timeout_s:={20.0 if code else 90.0}",
                          log_path=tmp_path / f"teach{i}.log"))
        pubs.append((ros_node.create_publisher(PolygonStamped, f"/t{i}/features", 50),
                     ros_node.create_publisher(CameraInfo, f"/t{i}/info", 5)))
    try:
        assert ros_node.spin(lambda: all(f.get_subscription_count() and c.get_subscription_count()
                                         for f, c in pubs), 60.0)
        for i, (kind, k, _, _) in enumerate(TEACH_CASES):
            if k is not None:
                pubs[i][1].publish(_info(0, K if k == "good" else np.zeros((3, 3))))
        ros_node.spin(lambda: False, 0.3)
        frames = [_teach_frames(kind, good) for kind, _, _, _ in TEACH_CASES]
        for j in range(60):            # more than needed: messages can be lost under load
            for i in range(len(TEACH_CASES)):
                msg = PolygonStamped()
                msg.header.stamp = ns_stamp((j + 1) * 33_000_000)
                if frames[i][j] is not None:
                    msg.polygon.points = [Point32(x=float(u), y=float(v)) for u, v in frames[i][j]]
                pubs[i][0].publish(msg)
            ros_node.spin(lambda: False, 0.01)
        end = time.monotonic() + 60.0
        while time.monotonic() < end and any(p.alive() for p in procs):
            time.sleep(0.2)
        for i, (kind, _, code, needle) in enumerate(TEACH_CASES):
            out = procs[i].output()
            assert procs[i].stop() == code, (kind, out)
            assert re.search(needle, out), (kind, needle, out)
            path = tmp_path / f"ref{i}.yaml"
            if code:
                assert not path.exists(), kind
            else:
                ref = load_reference(str(path))
                assert np.all(np.isfinite(ref.pixels)) and \
                    np.abs(ref.pixels - good).max() < 0.1, (kind, ref.pixels)
    finally:
        for p in procs:
            p.stop()
    assert len(TEACH_CASES) == 10


def test_vision_nodes_name_a_wrong_type_publisher(tmp_path):
    """A publisher of another type on an input topic (DDS never delivers its
    messages) is named with its node - feature_node, homography_node, teach_reference."""
    import subprocess
    import sys
    from ros_helpers import domain_id, Proc
    ref = _ref_file(tmp_path, "good.yaml", "pose1", _SQUARE)
    nodes = [Proc("feature_node", log_path=tmp_path / "f.log"),
             Proc("homography_node", "-p", f"reference_files:=[{ref}]",
                  log_path=tmp_path / "h.log"),
             Proc("teach_reference", "-p", f"output:={tmp_path}/r.yaml",
                  log_path=tmp_path / "t.log")]
    wrong = None
    try:
        for n, text in zip(nodes, ("feature_node:", "homography_node:", "")):
            assert n.wait_for(text, 20.0), n.output()     # up; the publisher comes later
        code = ("import rclpy, time; from std_msgs.msg import String; rclpy.init(); "
                "n = rclpy.create_node('wrong_typed'); "
                "[n.create_publisher(String, t, 10) for t in ('/camera/color/image_raw', "
                "'/features/corners', '/joint_states')]; time.sleep(30)")
        wrong = subprocess.Popen([sys.executable, "-c", code], env=dict(
            os.environ, ROS_DOMAIN_ID=str(domain_id())), start_new_session=True)
        needles = [(0, "publisher /wrong_typed on /camera/color/image_raw has type "
                       "std_msgs/msg/String, expected sensor_msgs/msg/Image"),
                   (1, "publisher /wrong_typed on /features/corners has type std_msgs/msg/String, "
                       "expected geometry_msgs/msg/PolygonStamped"),
                   (2, "publisher /wrong_typed on /features/corners has type"),
                   (2, "publisher /wrong_typed on /joint_states has type")]
        for i, needle in needles:
            assert nodes[i].wait_for(needle, 20.0), nodes[i].output()
        for n in nodes:
            assert "_NODE_NAME_UNKNOWN_" not in n.output() and n.alive(), n.output()
    finally:
        if wrong is not None:
            wrong.kill()
            wrong.wait(timeout=10)
        for n in nodes:
            n.stop()
