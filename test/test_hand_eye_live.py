"""calibrate_hand_eye --live over ROS: views taken from the live topics.

1. The simulated arm (sim_bridge, lockstep) is moved through still poses by a commander
   that answers every joint state with a joint PD torque along a min-jerk path; feature_node
   finds the tag in the bridge's images. The live mode takes one view per still pose, none
   while the arm moves, and solves as --bag does.
2. A fake publisher (no bridge): all joint states first, the corners after them (they
   arrive late, paired by stamp); then Ctrl-C with too few views: the one-line error.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

from conftest import PAPER_SCENARIO
from ros_helpers import domain_id, LIB, Proc

os.environ.setdefault("MUJOCO_GL", "egl")

HOLD_S, MOVE_S = 1.5, 1.5

COMMANDER = r"""
import json, sys
import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
poses = np.array(json.loads(sys.argv[1]))
hold, move = float(sys.argv[2]), float(sys.argv[3])
Kp = np.array([300.0, 300.0, 300.0, 300.0, 60.0, 60.0, 30.0])
Kd = np.array([40.0, 40.0, 40.0, 40.0, 6.0, 6.0, 4.0])
def desired(t):
    for k in range(len(poses)):
        t0 = k * (hold + move)
        if t < t0 + hold or k == len(poses) - 1:
            return poses[k], np.zeros(7)
        if t < t0 + hold + move:
            s = (t - t0 - hold) / move
            w = 10 * s**3 - 15 * s**4 + 6 * s**5
            dw = (30 * s**2 - 60 * s**3 + 30 * s**4) / move
            d = poses[k + 1] - poses[k]
            return poses[k] + w * d, dw * d
rclpy.init()
node = Node("commander")
pub = node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
def on_state(msg):
    t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    qd, dqd = desired(t)
    q, dq = np.array(msg.position[:7]), np.array(msg.velocity[:7])
    tau = Kp * (qd - q) + Kd * (dqd - dq)
    pub.publish(Float64MultiArray(data=np.clip(tau, -80, 80).tolist()))
node.create_subscription(JointState, "/joint_states", on_state, 10)
rclpy.spin(node)
"""


def _poses(paper):
    """q0 and the scenario's three references: the tag in sight at each, 9.8-39.7 deg of
    flange rotation between any two."""
    return [np.asarray(paper.q0, float)] + [np.asarray(paper.references[k], float)
                                            for k in ("pose1", "pose2", "pose3")]


def _calibrator(out, *extra, log):
    return subprocess.Popen(
        [os.path.join(LIB, "calibrate_hand_eye"), "--live", "--scenario", PAPER_SCENARIO,
         "--out", str(out), *extra], stdout=log, stderr=subprocess.STDOUT,
        start_new_session=True, env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id()),
                                         PYTHONUNBUFFERED="1"))


def _stop(p, timeout=10.0):
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=5)
    return p.returncode


def test_live_views_of_the_simulated_arm_one_per_still_pose(paper, tmp_path):
    """Four still poses (q0 and the scenario's references, held 1.5 s, 1.5 s moves between
    them): exactly one view in each hold, at least still_s after it began, none in a move;
    the calibration is written as from a bag, within 0.1 deg and 1 mm of the true mount."""
    poses = _poses(paper)
    out = tmp_path / "cal"
    bridge = Proc("sim_bridge", "-p", "mode:=lockstep", "-p", "wait_for_subscribers:=2",
                  "-p", "wait_for_publishers:=[/features/corners]",
                  "-p", "image_encoding:=mono8",
                  "-p", "joint_armature:=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                  log_path=tmp_path / "bridge.log")
    feature = Proc("feature_node", log_path=tmp_path / "feature.log")
    cal_log = open(tmp_path / "calibrate.log", "w")
    cal = _calibrator(out, "--views", "4", log=cal_log)
    cmd_log = open(tmp_path / "commander.log", "w")
    commander = subprocess.Popen(
        [sys.executable, "-c", COMMANDER, json.dumps([p.tolist() for p in poses]),
         str(HOLD_S), str(MOVE_S)], stdout=cmd_log, stderr=subprocess.STDOUT,
        start_new_session=True, env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id())))
    try:
        code = cal.wait(timeout=400)
    finally:
        _stop(cal)
        cal_log.close()
        _stop(commander)
        cmd_log.close()
        feature.stop()
        bridge.stop()
    text = (tmp_path / "calibrate.log").read_text()
    assert code == 0, text + bridge.output()[-3000:] + feature.output()[-2000:]
    print(text)
    taken = [ln for ln in text.splitlines() if " taken at t = " in ln]
    assert len(taken) == 4, text
    stamps = [float(ln.split(" taken at t = ")[1].split(" s")[0]) for ln in taken]
    holds = [(k * (HOLD_S + MOVE_S), k * (HOLD_S + MOVE_S) + HOLD_S) for k in range(4)]
    for k, (t, (t0, t1)) in enumerate(zip(stamps, holds)):
        # the arm settles after the move; the pose's view comes in its hold, none in a move
        assert t0 + 0.5 <= t <= t1 + (0.0 if k < 3 else 5.0), (k, t, t0, t1, text)
    assert taken[0].startswith("view 1/4 taken") and "the first view" in taken[0]
    assert "rotation" in taken[1] and "still missing: 2 usable views" in taken[1]
    assert "progress: 0/4 views;" in text
    rep = json.loads((out / "report.json").read_text())
    assert rep["source"] == "live" and rep["views_used"] == 4
    assert (out / "residuals.png").stat().st_size > 0
    assert "flange_T_camera" in (out / "scenario.yaml").read_text()
    for v, q in zip(rep["view_joint_positions"], poses):
        assert np.abs(np.array(v) - q).max() < 1e-3      # the hold's pose (PD settled)
    from clhbvs_ros.core.hand_eye import MethodResult, errors_against
    m = rep["methods"]["refined"]
    res = MethodResult(np.array(m["flange_T_camera"]["R"]), np.array(m["flange_T_camera"]["t"]),
                       None, None, None, m["residual_px_rms"])
    rot, trans = errors_against(res, paper.true_e_R_c, paper.true_e_t_c)
    print(f"live, 4 views of the bridge: refined residual {m['residual_px_rms']:.3f} px, "
          f"error {rot:.3f} deg {trans:.2f} mm")
    assert m["residual_px_rms"] < 0.1 and rot < 0.1 and trans < 1.0


def _fake_stream(paper, n):
    """(joint states [(t, q, dq)], frames [(t, pixels or None)]) of n simulated views:
    each held 1 s, 0.5 s linear moves between them; joint states at 200 Hz."""
    from clhbvs_ros.core.hand_eye import simulate_views
    from clhbvs_ros.core.robot_model import RobotModel
    robot = RobotModel(paper.model_path, paper.ee_frame)
    views = simulate_views(paper, robot, n, seed=2)
    js, frames = [], []
    for k, v in enumerate(views):
        t0 = 1.5 * k
        for i in range(200 + (100 if k + 1 < n else 0)):
            t = t0 + i * 0.005
            if i < 200:
                js.append((t, v.q, np.zeros(7)))
            else:
                d = (views[k + 1].q - v.q) / 0.5
                js.append((t, v.q + d * (t - t0 - 1.0), d))
        for i in range(45):
            t = t0 + i / 30.0
            # while moving: the previous view's corners (a pairing by arrival would use them)
            frames.append((t, v.pixels if t < t0 + 1.0 else views[max(k - 1, 0)].pixels))
    return views, js, frames


def _publish(ros_node, js, frames, prefix="panda_"):
    from geometry_msgs.msg import Point32, PolygonStamped
    from sensor_msgs.msg import JointState
    from clhbvs_ros.nodes.qos import reliable
    from clhbvs_ros.nodes.stamps import seconds_stamp
    pub_js = ros_node.create_publisher(JointState, "/joint_states", reliable(2000))
    pub_f = ros_node.create_publisher(PolygonStamped, "/features/corners", reliable(500))
    assert ros_node.spin(lambda: pub_js.get_subscription_count() > 0
                         and pub_f.get_subscription_count() > 0, 60.0)
    ros_node.spin(lambda: False, 1.0)
    names = [f"{prefix}joint{i}" for i in range(1, 8)]
    for t, q, dq in js:                       # all joint states first
        m = JointState(name=names, position=[float(x) for x in q],
                       velocity=[float(x) for x in dq])
        m.header.stamp = seconds_stamp(t)
        pub_js.publish(m)
        ros_node.spin(lambda: False, 0.001)
    for t, px in frames:                      # the corners after them: late, by stamp
        m = PolygonStamped()
        m.header.stamp = seconds_stamp(t)
        if px is not None:
            m.polygon.points = [Point32(x=float(u), y=float(v)) for u, v in px]
        pub_f.publish(m)
        ros_node.spin(lambda: False, 0.002)


def test_live_fake_stream_pairs_late_corners_by_stamp_and_solves(paper, ros_node, tmp_path):
    views, js, frames = _fake_stream(paper, 4)
    out = tmp_path / "cal"
    log = open(tmp_path / "calibrate.log", "w")
    cal = _calibrator(out, "--views", "4", log=log)
    try:
        _publish(ros_node, js, frames)
        end = time.monotonic() + 120
        while cal.poll() is None and time.monotonic() < end:
            ros_node.spin(lambda: False, 0.1)
    finally:
        code = _stop(cal)
        log.close()
    text = (tmp_path / "calibrate.log").read_text()
    assert code == 0, text
    assert text.count(" taken at t = ") == 4, text
    rep = json.loads((out / "report.json").read_text())
    for v, view in zip(rep["view_joint_positions"], views):
        assert np.abs(np.array(v) - view.q).max() < 1e-5
    m = rep["methods"]["refined"]
    from clhbvs_ros.core.hand_eye import MethodResult, errors_against
    res = MethodResult(np.array(m["flange_T_camera"]["R"]), np.array(m["flange_T_camera"]["t"]),
                       None, None, None, m["residual_px_rms"])
    rot, trans = errors_against(res, paper.true_e_R_c, paper.true_e_t_c)
    assert rot < 0.01 and trans < 0.1, (rot, trans)       # noise-free corners


def test_live_ctrl_c_with_too_few_views_writes_nothing(paper, ros_node, tmp_path):
    views, js, frames = _fake_stream(paper, 2)
    out = tmp_path / "cal"
    log = open(tmp_path / "calibrate.log", "w")
    cal = _calibrator(out, "--views", "5", log=log)
    try:
        _publish(ros_node, js, frames)
        end = time.monotonic() + 60
        while time.monotonic() < end and \
                "view 2/5 taken" not in (tmp_path / "calibrate.log").read_text():
            ros_node.spin(lambda: False, 0.1)
    finally:
        code = _stop(cal)
        log.close()
    text = (tmp_path / "calibrate.log").read_text()
    assert code == 2, text
    errors = [ln for ln in text.splitlines() if "error" in ln]
    assert errors == ["calibrate_hand_eye: error: 2 usable views (of 2), at least 3 are "
                      "needed: add views with the tag in sight"], text
    assert "stopped (SIGINT) with 2 of 5 views" in text
    assert not out.exists()
