"""Bad inputs refused or held, each with one line: joint states beyond the arm's bounds,
corner orders no rigid motion gives, a persistence file that cannot be used, unknown or
wrong-typed parameters, recorder and teach_reference start-up checks, reference names that
are numbers or hold a dot, a CameraInfo of another image size (docs/reliability.md)."""

import os
import time

import numpy as np
import pytest

from conftest import ROOT

CONFIG = os.path.join(ROOT, "config")


def _one_line_exit(proc, code, needle, timeout=60.0):
    """Wait for ``proc`` to exit; assert its code and one output line holding ``needle``."""
    import subprocess
    try:
        proc.p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pass
    out = proc.output()
    assert proc.stop() == code, out
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out, out
    return lines[0]


# -- joint states beyond the arm's bounds (core: runtime + core.joint_bounds) -------------
BAD_STATES = [
    # (dq of every joint or of joint 1, how many consecutive states, position offset)
    (1e3, 1, 0.0),
    (1e6, 1, 0.0),
    (100.0, 20, 0.0),                  # 100 rad/s for 20 ms
    (0.0, 1, 10.0),                    # joint 1 at 10.349 rad
]


def test_impossible_joint_states_are_held_and_never_learned():
    """A joint state beyond the model's bounds (|dq| above twice the datasheet's, q beyond
    the limits by 0.1 rad) is held like a NaN: x_hat and the learning memory equal a twin
    run that never got it."""
    from test_runtime import limits_hold, make, points, Q0, texts
    from clhbvs_ros.core.joint_bounds import JointBounds

    def run(with_bad):
        rt = make(T_e=0.3, tau_d=0.3)
        rt.joint_bounds = JointBounds.of_model(rt.robot)
        assert rt.camera_info(
            [612.0, 0.0, 322.0, 0.0, 612.0, 234.0, 0.0, 0.0, 1.0], 640, 480)
        t = 0.0
        for dq_bad, n_bad, dq_off in BAD_STATES:
            for k in range(150):
                t += 0.001
                if k % 10 == 0:
                    assert rt.measurement(t, "pose1", points(20.0 * np.sin(t)), np.eye(3))
                q = Q0 + 0.2 * np.sin(np.arange(1, 8) * t)
                rt.commands.append(rt.tick(t, q, np.full(7, 0.01)).copy())
            for _ in range(n_bad):
                t += 0.001
                if with_bad:
                    q = Q0 + [dq_off, 0, 0, 0, 0, 0, 0]
                    dq = np.full(7, 0.01) + [dq_bad, 0, 0, 0, 0, 0, 0]
                    rt.commands.append(rt.tick(t, q, dq).copy())
        limits_hold(rt)
        return rt

    bad, twin = run(True), run(False)
    assert np.array_equal(bad.law.x_hat, twin.law.x_hat), (bad.law.x_hat, twin.law.x_hat)
    assert np.array_equal(bad.law.memory.Psi_e, twin.law.memory.Psi_e)
    said = texts(bad)
    for needle in ("joint 1 velocity 1000.01 rad/s beyond 2 x its limit 2.175 rad/s",
                   "joint 1 velocity 1e+06 rad/s", "joint 1 velocity 100.01 rad/s",
                   "joint 1 position 10.349 rad outside its limits"):
        assert needle in said, said
    # one event per bad state, each a hold on the last good velocity (throttled by key)
    assert bad.counts["bad_js"] == sum(n for _, n, _ in BAD_STATES)
    assert len(BAD_STATES) == 4


# -- homography_node: corner orders no rigid motion of the reference gives ----------------
def _quads():
    from clhbvs_ros.vision.reference import load_reference
    ref = load_reference(os.path.join(CONFIG, "reference_pose_1.yaml"))
    p = ref.pixels + [6.0, -4.0]
    c = ref.pixels.mean(axis=0)
    return ref, p, [
        (p[::-1], "mirrored corner order"),                     # reversed
        (p * [-1.0, 1.0] + [640.0, 0.0], "mirrored corner order"),   # mirrored image
        (p[[1, 0, 2, 3]], "not a convex quad"),                 # two corners swapped
        (c + 1e-4 * (ref.pixels - c), "quad too small"),        # a 1e-4-scale quad
        (np.array([[300.0, 300], [200, 200], [100, 100], [100, 300]]),  # Q1, Q2, Q3 on a line
         "points 1, 2, 3 are collinear"),
    ]


def test_tracker_refuses_what_no_rigid_motion_gives():
    """The core check: reversed, mirrored, swapped, tiny quads raise HomographyError; a good
    frame and a 90-degree roll of the camera (corners shifted by one) still decompose."""
    from clhbvs_ros.core import homography as hg
    ref, p, bad = _quads()
    K = np.array([[612.0, 0, 322], [0, 612, 234], [0, 0, 1]])
    tr = hg.HomographyTracker(K, ref.pixels, ref.normal)
    assert np.all(np.isfinite(tr.update(p).alpha))
    for q, needle in bad:
        with pytest.raises(hg.HomographyError, match=needle):
            tr.update(q)
    assert np.all(np.isfinite(tr.update(np.roll(p, 1, axis=0)).alpha))


def test_homography_node_publishes_no_measurement_of_an_impossible_quad(ros_node, tmp_path):
    """Through ROS: each impossible quad gives an empty (invalid) frame and a line naming
    why; the controller then holds on 'no measurement'."""
    from ros_helpers import HomographyRig, Proc
    ref, p, bad = _quads()
    node = Proc("homography_node", "-p",
                f"reference_files:=[{os.path.join(CONFIG, 'reference_pose_1.yaml')}]",
                log_path=tmp_path / "h.log")
    try:
        rig = HomographyRig(ros_node, node)
        K = [[612.0, 0.0, 322.0], [0.0, 612.0, 234.0], [0.0, 0.0, 1.0]]
        end = time.monotonic() + 20.0              # until the CameraInfo has come
        stamp = 1
        while len(rig.frame(stamp * 33_000_000, p).polygon.points) != 4:
            assert time.monotonic() < end, node.output()
            rig.camera_info(K)
            stamp += 1
        for q, needle in bad:
            stamp += 1
            assert len(rig.frame(stamp * 33_000_000, q).polygon.points) == 0, \
                (needle, node.output())
            assert node.wait_for(needle, 5.0), (needle, node.output())
        assert len(rig.frame((stamp + 1) * 33_000_000, p).polygon.points) == 4
        assert node.alive()
    finally:
        assert node.stop() == 0, node.output()


# -- persistence_file ----------------------------------------------------------------------
def test_memory_frozen_under_another_rho_is_not_loaded():
    """The saved memory holds the rho, tau_d and T_e it was frozen under; another value (or
    none) refuses it, naming both."""
    from clhbvs_ros.core.learning import CompositeLearningMemory
    saved = CompositeLearningMemory(5.0, 5.0, 1e-12)
    saved.frozen = True
    state = saved.state()
    assert state["rho"] == 1e-12
    CompositeLearningMemory(5.0, 5.0, 1e-12).load_state(state)
    with pytest.raises(ValueError, match=r"frozen under rho = 1e-12, this controller has "
                                         r"rho = 1"):
        CompositeLearningMemory(5.0, 5.0, 1.0).load_state(state)
    with pytest.raises(ValueError, match="frozen under tau_d"):
        CompositeLearningMemory(2.0, 5.0, 1e-12).load_state(state)
    old = {k: v for k, v in state.items() if k != "rho"}
    with pytest.raises(ValueError, match="memory has no rho"):
        CompositeLearningMemory(5.0, 5.0, 1e-12).load_state(old)


def test_persistence_file_is_checked_at_start(tmp_path):
    """An unwritable persistence_file is refused at start; a file frozen under rho 1e-12 is
    not loaded under rho 1."""
    from ros_helpers import Proc
    state = tmp_path / "learned.yaml"
    state.write_text("x_hat: [0.5, 0.0, 0.0]\nmemory: {Psi_e: [[1, 0, 0], [0, 1, 0], "
                     "[0, 0, 1]], Phi_y: [0, 0, 0], frozen: true, rho: 1.0e-12, tau_d: 5.0, "
                     "T_e: 5.0}\n")
    cfg = ("--params-file", os.path.join(CONFIG, "controller_node.yaml"))
    procs = [(Proc("controller_node", *cfg, "-p", "persistence_file:=/proc/no/learned.yaml",
                   log_path=tmp_path / "c0.log"), "persistence_file = '/proc/no/learned.yaml'"),
             (Proc("controller_node", *cfg, "-p", f"persistence_file:={state}",
                   log_path=tmp_path / "c1.log"),
              "frozen under rho = 1e-12, this controller has rho = 1; not loaded")]
    _all_one_line_exit(procs, 2)


def _all_one_line_exit(procs, code):
    """_one_line_exit for each (proc, needle); every process is stopped whatever fails."""
    try:
        for proc, needle in procs:
            _one_line_exit(proc, code, needle)
    finally:
        for proc, _ in procs:
            proc.stop()


# -- unknown and wrong-typed parameters (nodes.params.declare) ------------------------------
UNKNOWN = [
    # (executable, arguments, what the line must say)
    ("controller_node", ("-p", "kapa:=0.0"), "kapa = 0.0: controller_node has no such "
     "parameter (closest: kappa"),
    ("controller_node", ("-p", "no_such_param:=1"), "no_such_param = 1: controller_node has "
     "no such parameter (closest: "),
    ("feature_node", ("-p", "tag_familly:=tag36h11"), "(closest: tag_family"),
    ("homography_node", ("-p", "max_reprojection:=1.0"), "(closest: max_reprojection_px"),
    ("teach_reference", ("-p", "frame:=3"), "(closest: frames"),
    ("recorder", ("-p", "topic:=[/a]"), "(closest: topics"),
    ("sim_bridge", ("--params-file", os.path.join(CONFIG, "sim_bridge.yaml"), "-p",
                    "no_such_param:=1"), "sim_bridge has no such parameter"),
    ("controller_node", ("--params-file", os.path.join(CONFIG, "controller_node.yaml"),
                         "--params-file", "SECOND"), "kappa = 'abc' in "),
]


def test_unknown_and_wrong_typed_parameters_are_refused(tmp_path):
    """Every executable refuses a name it does not have with the closest known one, and a
    value of the wrong type in a second --params-file."""
    from ros_helpers import Proc
    second = tmp_path / "second.yaml"
    second.write_text("controller_node:\n  ros__parameters:\n    kappa: abc\n")
    procs = []
    for i, (exe, args, needle) in enumerate(UNKNOWN):
        args = tuple(str(second) if a == "SECOND" else a for a in args)
        procs.append((Proc(exe, *args, log_path=tmp_path / f"p{i}.log"), needle))
    _all_one_line_exit(procs, 2)                 # started together: one start-up's wait
    assert len(UNKNOWN) == 8


# -- recorder: queue_depth 0, a /clock that never ticks -----------------------------------
def test_recorder_refuses_queue_depth_0_and_warns_of_a_silent_clock(ros_node, tmp_path):
    """queue_depth:=0 is refused at start; with a
    /clock publisher that never publishes, one warning says the bag time is 0."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String
    from ros_helpers import Proc
    zero = Proc("recorder", "-p", f"output:={tmp_path / 'b0'}", "-p", "topics:=[/a]", "-p",
                "queue_depth:=0", log_path=tmp_path / "r0.log")
    rec = Proc("recorder", "-p", f"output:={tmp_path / 'b1'}", "-p", "topics:=[/rec_a]",
               log_path=tmp_path / "r1.log")
    try:
        ros_node.create_publisher(Clock, "/clock", 10)          # never publishes
        pub = ros_node.create_publisher(String, "/rec_a", 10)
        assert ros_node.spin(lambda: pub.get_subscription_count() > 0, 30.0), rec.output()
        for i in range(5):
            pub.publish(String(data=str(i)))
        assert rec.wait_for("/clock has a publisher but no /clock message has come", 10.0), \
            rec.output()
        _one_line_exit(zero, 2, "parameter queue_depth = 0: must be in [1, 1000000]")
    finally:
        zero.stop()
        assert rec.stop() == 0, rec.output()
    assert rec.output().count("no /clock message has come") == 1


# -- teach_reference: an unwritable output, SIGINT -----------------------------------------
def test_teach_reference_checks_its_output_at_start_and_says_when_interrupted(
        ros_node, tmp_path):
    """An unwritable output: one line with the true reason at start, exit 2; SIGINT before the
    frames came: one line, exit 1."""
    import signal
    from ros_helpers import Proc
    t0 = time.monotonic()
    bad = Proc("teach_reference", "-p", "output:=/proc/no/ref.yaml",
               log_path=tmp_path / "t0.log")
    _one_line_exit(bad, 2, "parameter output = '/proc/no/ref.yaml': cannot create the "
                   "folder", timeout=30.0)
    assert time.monotonic() - t0 < 30.0
    out = tmp_path / "ref.yaml"
    teach = Proc("teach_reference", "-p", f"output:={out}", log_path=tmp_path / "t1.log")
    try:
        from geometry_msgs.msg import PolygonStamped
        pub = ros_node.create_publisher(PolygonStamped, "/features/corners", 10)
        assert ros_node.spin(lambda: pub.get_subscription_count() > 0, 30.0), teach.output()
        teach.p.send_signal(signal.SIGINT)
        teach.p.wait(timeout=20.0)
    finally:
        code = teach.stop()
    text = teach.output()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert code == 1, text
    assert len(lines) == 1 and "interrupted after 0 of 30 feature frames; nothing written" \
        in lines[0], text
    assert not out.exists()


# -- reference names that are numbers or hold a dot ----------------------------------------
def test_reference_names_that_are_numbers_or_hold_a_dot(tmp_path):
    """Integer and dotted reference names load and schedule; a bad one is named correctly."""
    import yaml
    from clhbvs_ros.core.scenario import load_scenario, ScenarioError
    with open(os.path.join(CONFIG, "scenarios", "paper.yaml")) as f:
        data = yaml.safe_load(f)
    s = data["scenario"]
    s["robot"]["model"] = os.path.join(ROOT, "clhbvs_ros", "models", "panda.xml")
    r = s["references"]
    s["references"] = {1: r["pose1"], "pose.2": r["pose2"], 3: r["pose3"]}
    s["schedule"]["sequence"] = [1, "pose.2", 3, "pose.2"]
    path = tmp_path / "names.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load_scenario(str(path))
    assert sc.sequence == ["1", "pose.2", "3", "pose.2"]
    assert np.allclose(sc.references["pose.2"], r["pose2"])
    s["references"]["pose.2"] = r["pose2"][:6]
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=r"field 'references\.'pose\.2'' = \[.*\]: "
                       r"expected 7 numbers"):
        load_scenario(str(path))


# -- a CameraInfo of another size than its image --------------------------------------------
def test_camera_info_of_another_image_size_is_refused():
    """K of a 1280x960 CameraInfo does not fit a 640x480 image: the frame is not used, and
    the reason names both sizes."""
    from clhbvs_ros.vision.tag_features import FeatureError, TagFeatureExtractor
    gray = np.zeros((480, 640), np.uint8)
    ext = TagFeatureExtractor("tag36h11", 0)
    with pytest.raises(FeatureError, match="CameraInfo width x height = 1280x960 differs "
                                           "from the image's 640x480"):
        ext.extract(gray, np.array([[612.0, 0, 322], [0, 612, 234], [0, 0, 1]]), None,
                    (1280, 960))
    with pytest.raises(FeatureError, match="no tag"):
        ext.extract(gray, None, None, (640, 480))


# -- recorder on a full disk -----------------------------------------------------------------
def test_recorder_on_a_full_disk_closes_the_bag_with_what_was_written(ros_node, tmp_path):
    """The file system refuses the bag's writes (RLIMIT_FSIZE: EFBIG, the write path of
    ENOSPC): one line, the bag cut back to its last flush and closed (metadata, readable),
    every later message counted as lost; received = in the bag + lost."""
    import re
    import resource
    import signal
    import subprocess
    import rclpy.duration
    from rosbags.highlevel import AnyReader
    from std_msgs.msg import String
    from ros_helpers import domain_id, LIB
    limit = 2_500_000
    bag = tmp_path / "bag"
    log = open(tmp_path / "rec.log", "w")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()), PYTHONUNBUFFERED="1",
               RCUTILS_LOGGING_BUFFERED_STREAM="0", ROS_LOG_DIR=str(tmp_path / "roslog"),
               # UDP only: no shared-memory segment (the file-size limit would refuse it)
               FASTRTPS_DEFAULT_PROFILES_FILE=os.path.join(CONFIG, "fastdds_udp.xml"))
    rec = subprocess.Popen(
        [os.path.join(LIB, "recorder"), "--ros-args", "-p", f"output:={bag}", "-p",
         "topics:=[/big]", "-p", "flush_period_s:=0.2", "-p", "progress_period_s:=0.0"],
        stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)))

    def text():
        log.flush()
        return (tmp_path / "rec.log").read_text()
    sent = 0
    try:
        pub = ros_node.create_publisher(String, "/big", 100)
        assert ros_node.spin(lambda: pub.get_subscription_count() > 0, 30.0), text()
        payload = "x" * 100_000
        while "cannot write the bag" not in text() and sent < 200:
            for _ in range(5):
                pub.publish(String(data=payload))
                sent += 1
            ros_node.spin(lambda: "cannot write the bag" in text(), 0.3)
        assert "cannot write the bag" in text(), text()
        for _ in range(5):                             # after the error: counted as lost
            pub.publish(String(data=payload))
            sent += 1
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
        try:
            code = rec.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(rec.pid, signal.SIGKILL)
            code = rec.wait(timeout=5)
        log.close()
    out = (tmp_path / "rec.log").read_text()
    assert code == 0, out
    errors = [ln for ln in out.splitlines() if "ERROR" in ln or "Traceback" in ln]
    assert len(errors) == 1 and "cannot write the bag" in errors[0] and \
        "closed with the messages up to the last flush" in errors[0], out
    m = re.search(r"closed \S+: /big: (\d+); lost \(not in the bag\): /big: (\d+)", out)
    assert m, out
    kept, lost = int(m.group(1)), int(m.group(2))
    with AnyReader([bag]) as reader:
        in_bag = sum(1 for _ in reader.messages())
    assert in_bag == kept > 0 and lost >= 5 and kept + lost == sent, (in_bag, kept, lost, sent)
