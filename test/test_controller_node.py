"""controller_node: closed loop through ROS, gravity-semantics equivalence, safety."""

import os

import numpy as np
import yaml

from conftest import ROOT
from ros_helpers import Proc

CONFIG = os.path.join(ROOT, "config")
NAMES = [f"panda_joint{i}" for i in range(1, 8)]
Q0 = [0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047]
K_D = np.array([22.0, 20.0, 22.0, 20.0, 5.0, 5.0, 4.0])


def _pipeline(tmp_path, bridge_args=(), controller_args=()):
    wait = "wait_for_publishers:=['/homography/points', '/features/corners']"
    # lockstep waits are free: as in demo_sim.sh, the controller waits up to 30 s for a
    # frame's measurement, the bridge 60 s for a command, so that every run is the same
    # whatever the load
    return [Proc("sim_bridge", "--params-file", os.path.join(CONFIG, "sim_bridge.yaml"),
                 "-p", wait, "-p", "lockstep_timeout_s:=60.0", *bridge_args,
                 log_path=tmp_path / "bridge.log"),
            Proc("feature_node", "--params-file", os.path.join(CONFIG, "feature_node.yaml"),
                 log_path=tmp_path / "features.log"),
            Proc("homography_node", "--params-file", os.path.join(CONFIG, "homography_node.yaml"),
                 log_path=tmp_path / "homography.log"),
            Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller_node.yaml"),
                 "-p", "vision_delay_s:=0.01", "-p", "vision_wait_timeout_s:=30.0",
                 *controller_args,
                 log_path=tmp_path / "controller.log")]


def _stop_all(procs):
    codes = [p.stop() for p in procs]
    assert codes == [0] * len(procs), "\n".join(p.output()[-1500:] for p in procs)


def _t(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def test_closed_loop_first_segment_through_ros(ros_node, tmp_path):
    """Bridge (lockstep) + features + homography + controller, pose {0} -> {1}."""
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from sensor_msgs.msg import JointState
    x_true = np.array([0.5328, -0.1074, 0.0433])
    procs = _pipeline(tmp_path, controller_args=("-p", "switch_period_s:=1000.0"))
    try:
        xs, evs, scal = [], [], []
        ros_node.create_subscription(PointStamped, "/clhbvs/x_hat", lambda m: xs.append(
            (_t(m), np.linalg.norm([m.point.x - x_true[0], m.point.y - x_true[1],
                                    m.point.z - x_true[2]]))), 100)
        ros_node.create_subscription(Vector3Stamped, "/clhbvs/e_v", lambda m: evs.append(
            (_t(m), m.vector.x, m.vector.y)), 100)
        ros_node.create_subscription(JointState, "/clhbvs/scalars", lambda m: scal.append(
            (_t(m), dict(zip(m.name, m.position)))), 100)
        assert ros_node.spin(lambda: bool(xs) and xs[-1][0] >= 24.2, 900.0), \
            "\n".join(p.output()[-1500:] for p in procs)
        t = np.array([x[0] for x in xs])
        err = np.array([x[1] for x in xs])
        above = t[err >= 0.01]
        converged = above[-1] if above.size else 0.0
        i24 = int(np.argmin(np.abs(np.array([e[0] for e in evs]) - 24.0)))
        s24 = scal[int(np.argmin(np.abs(np.array([s[0] for s in scal]) - 24.0)))][1]
        print(f"\n||x~|| < 1 cm from t = {converged:.2f} s; at 24 s: u~ = {evs[i24][1]:+.3f} px, "
              f"v~ = {evs[i24][2]:+.3f} px, alpha = {s24['alpha']:.5f}, ||x~|| = {err[-1]:.2e} m")
        # the README's figure: ||x~|| < 1 cm from 1.60 s (goal 5 s); and the estimate at
        # the end of the segment, the depth with it
        assert converged < 1.65
        assert err[-1] < 1e-3, err[-1]
        assert abs(evs[i24][1]) < 1.0 and abs(evs[i24][2]) < 1.0
        assert abs(1.0 - s24["alpha"]) < 2e-3
    finally:
        _stop_all(procs)


def _trajectory(ros_node, tmp_path, robot_comp, seconds):
    from sensor_msgs.msg import JointState
    from clhbvs_ros.nodes.qos import reliable
    q = {}
    # a queue deeper than the whole run (2001 states): the test's executor, one message per
    # spin, falls behind a loaded machine's lockstep and must not lose states
    sub = ros_node.create_subscription(JointState, "/joint_states",
                                       lambda m: q.__setitem__(round(_t(m) * 1000),
                                                               np.array(m.position)),
                                       reliable(int(seconds * 1000) + 1000))
    run_dir = tmp_path / f"gravity_by_robot_{robot_comp}"
    run_dir.mkdir()
    procs = _pipeline(run_dir, ("-p", f"gravity_compensated_by_robot:={robot_comp}",
                                "-p", "limit_torques:=false", "-p", "wait_for_subscribers:=2"),
                      ("-p", f"gravity_compensated_by_robot:={robot_comp}"))
    try:
        assert ros_node.spin(lambda: len(q) > 0 and max(q) >= seconds * 1000, 900.0), \
            "\n".join(p.output()[-1500:] for p in procs)
        ros_node.destroy_subscription(sub)
        return q
    finally:
        _stop_all(procs)


def test_gravity_by_robot_or_by_controller_gives_the_same_trajectory(ros_node, tmp_path):
    a = _trajectory(ros_node, tmp_path, True, 2.0)
    b = _trajectory(ros_node, tmp_path, False, 2.0)
    common = sorted(set(a) & set(b))
    assert len(common) > 1500
    diff = max(np.abs(a[k] - b[k]).max() for k in common)
    moved = max(np.abs(a[k] - np.array(Q0)).max() for k in common)
    print(f"\nmax joint difference {diff:.2e} rad over {len(common)} states (motion {moved:.3f})")
    assert moved > 0.05
    assert diff < 1e-6


class FakeRobot:
    """Publishes joint states, camera info and measurements to a lone controller_node."""

    def __init__(self, node):
        from geometry_msgs.msg import PolygonStamped, TransformStamped
        from sensor_msgs.msg import CameraInfo, JointState
        from std_msgs.msg import Float64MultiArray
        self.node = node
        self.js = node.create_publisher(JointState, "/joint_states", 100)
        self.info = node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
        self.tf = node.create_publisher(TransformStamped, "/homography/transform", 10)
        self.pts = node.create_publisher(PolygonStamped, "/homography/points", 10)
        self.cmds = []
        node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 lambda m: self.cmds.append(np.array(m.data)), 1000)
        self.t = 0.0

    def ready(self):
        return all(p.get_subscription_count() > 0 for p in (self.js, self.pts, self.tf,
                                                            self.info))

    def state(self, dq=0.01, names=NAMES, position=None, t=None):
        from sensor_msgs.msg import JointState
        from clhbvs_ros.nodes.stamps import seconds_stamp
        self.t = self.t + 0.001 if t is None else t
        m = JointState()
        m.header.stamp = seconds_stamp(self.t)
        m.name = list(names)
        m.position = list(Q0 if position is None else position)[:len(names)]
        m.velocity = [dq] * len(names)
        m.effort = [0.0] * len(names)
        n = len(self.cmds)
        self.js.publish(m)
        return self.node.spin(lambda: len(self.cmds) > n, 2.0)

    def camera_info(self):
        from sensor_msgs.msg import CameraInfo
        from clhbvs_ros.nodes.stamps import seconds_stamp
        info = CameraInfo()
        info.header.stamp = seconds_stamp(self.t)
        info.width, info.height = 640, 480
        info.k = [612.0, 0.0, 322.0, 0.0, 612.0, 234.0, 0.0, 0.0, 1.0]
        self.info.publish(info)

    def measurement(self, du=0.0, alpha=1.0, name="pose1", dv=0.0, n_points=4, t=None,
                    wait=0.05):
        from geometry_msgs.msg import Point32, PolygonStamped, TransformStamped
        from clhbvs_ros.nodes.stamps import seconds_stamp
        ref = yaml.safe_load(open(os.path.join(CONFIG, "reference_pose_1.yaml")))
        px = np.array(ref["/**"]["ros__parameters"]["reference"]["pixels"]).reshape(-1, 2)
        tf = TransformStamped()
        tf.header.stamp = seconds_stamp(self.t if t is None else t)
        tf.child_frame_id = name
        tf.transform.rotation.w = 1.0
        pts = PolygonStamped()
        pts.header.stamp = tf.header.stamp
        pts.polygon.points = [Point32(x=float(u + du), y=float(v + dv), z=float(alpha))
                              for u, v in px[:n_points]]
        self.tf.publish(tf)
        self.pts.publish(pts)
        self.node.spin(lambda: False, wait)


def limits_hold(cmds):
    """Assert the torque limits and the 1 N m step per 1 ms message over every command."""
    cmds = np.asarray(cmds)
    assert np.all(np.isfinite(cmds))
    assert np.all(np.abs(cmds) <= np.array([87, 87, 87, 87, 12, 12, 12]) + 1e-9), \
        np.abs(cmds).max(axis=0)
    if len(cmds) > 1:
        step = np.abs(np.diff(cmds, axis=0)).max()
        assert step <= 1.0 + 1e-9, step


def test_safety_holds_limits_and_bad_inputs(ros_node, tmp_path):
    ctl = Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller_node.yaml"),
               "-p", "K_p:=[0.05, 0.05, 60.0]", log_path=tmp_path / "c.log")
    try:
        robot = FakeRobot(ros_node)
        assert ros_node.spin(robot.ready, 20.0), ctl.output()
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        # no measurement yet: disarmed (auto_arm waits for it), zero torque
        assert robot.state(dq=0.01)
        assert not robot.cmds[-1].any(), robot.cmds[-1]
        # a fresh measurement: armed and servoing; a large pixel error is clamped and rate
        # limited
        robot.measurement(du=200.0)
        for _ in range(30):
            assert robot.state(dq=0.0)
        assert ctl.wait_for("measurements fresh: servoing", 5.0), ctl.output()
        assert "controller disarmed -> armed: auto_arm" in ctl.output()
        cmds = np.array(robot.cmds)
        assert np.all(np.abs(cmds) <= np.array([87, 87, 87, 87, 12, 12, 12]) + 1e-9)
        assert np.all(np.abs(np.diff(cmds, axis=0)) <= 1.0 + 1e-9)   # 1000 N m/s at 1 ms
        assert np.abs(cmds[-1]).max() > 5.0                           # it did push
        # stale measurement (> 0.2 s): hold again, logged once
        for _ in range(250):
            robot.state(dq=0.0)
        assert ctl.wait_for("measurement is 0.2", 5.0), ctl.output()
        # bad joint states: missing joint, wrong sizes, NaN, out of order -> hold, logged
        assert robot.state(names=NAMES[:6])
        assert ctl.wait_for("joint state lacks panda_joint7", 5.0)
        assert robot.state(position=[0.1] * 3)
        assert ctl.wait_for("7 names, 3 positions", 5.0)
        assert robot.state(position=[float("nan")] + Q0[1:])
        assert ctl.wait_for("joint state has NaN/inf", 5.0)
        assert robot.state(t=robot.t - 0.5)
        assert ctl.wait_for("is not newer than the previous one", 5.0)
        # a NaN measurement is rejected
        robot.t += 1.0
        robot.measurement(alpha=float("nan"))
        assert ctl.wait_for("rejected", 5.0), ctl.output()
        assert all(np.all(np.isfinite(c)) for c in robot.cmds)        # never NaN
        assert ctl.alive()
    finally:
        assert ctl.stop() == 0, ctl.output()


def _excite(robot, n, t0, every=10):
    """n joint states 1 ms apart moving every joint, a measurement every ``every`` states."""
    for k in range(n):
        t = t0 + 0.001 * k
        if k % every == 0:
            robot.t = t
            robot.measurement(du=20.0 * np.sin(3.0 * t), dv=20.0 * np.cos(2.0 * t), wait=0.0)
        q = np.array(Q0) + 0.2 * np.sin(np.arange(1, 8) * t + np.arange(7))
        assert robot.state(dq=0.05, position=q.tolist(), t=t)


def test_persistence_saves_and_restores_only_a_frozen_memory(ros_node, tmp_path):
    """The saved memory is what was learned (frozen) and is used after a restart;
    an unfrozen memory is not saved (its sums would never expire)."""
    state = tmp_path / "learned.yaml"
    args = ("--params-file", os.path.join(CONFIG, "controller_node.yaml"), "-p",
            f"persistence_file:={state}", "-p", "T_e:=0.4", "-p", "tau_d:=0.4")
    robot = FakeRobot(ros_node)
    # 1. too short to freeze: x_hat saved, the memory not
    ctl = Proc("controller_node", *args, log_path=tmp_path / "c0.log")
    try:
        assert ros_node.spin(robot.ready, 20.0)
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        _excite(robot, 100, 0.0)
    finally:
        assert ctl.stop() == 0, ctl.output()
    saved = yaml.safe_load(state.read_text())
    assert saved["memory"] is None, saved["memory"]
    assert "learning memory was not frozen: not saved" in ctl.output()
    state.unlink()
    # 2. long enough: frozen with IE, saved, reloaded and used
    from sensor_msgs.msg import JointState
    scal = []
    ros_node.create_subscription(JointState, "/clhbvs/scalars",
                                 lambda m: scal.append(dict(zip(m.name, m.position))), 100)
    ctl = Proc("controller_node", *args, log_path=tmp_path / "c1.log")
    robot.cmds.clear()
    try:
        assert ros_node.spin(robot.ready, 20.0)
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        _excite(robot, 800, 10.0)
        assert ctl.wait_for("Psi_e frozen at t = ", 5.0), ctl.output()
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()
    saved = yaml.safe_load(state.read_text())
    mem = saved["memory"]
    assert mem["frozen"] is True
    Psi = np.array(mem["Psi_e"])
    lam = np.linalg.eigvalsh(Psi)[0]
    assert lam >= 1.0                                    # IE reached (rho = 1)
    assert ros_node.spin(lambda: scal and scal[-1]["psi_frozen"] == 1.0, 2.0)
    assert abs(scal[-1]["lambda_min"] - lam) <= 1e-9 * lam     # what was learned
    scal.clear()
    ctl2 = Proc("controller_node", *args, log_path=tmp_path / "c2.log")
    try:
        assert ctl2.wait_for("loaded x_hat", 20.0), ctl2.output()
        assert f"the frozen learning memory (lambda_min {lam:.4g})" in ctl2.output()
        assert ros_node.spin(robot.ready, 20.0)
        robot.cmds.clear()
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        _excite(robot, 60, 20.0)
        assert ros_node.spin(lambda: bool(scal), 2.0)
        assert scal[-1]["psi_frozen"] == 1.0                  # used after the restart
        assert abs(scal[-1]["lambda_min"] - lam) <= 1e-9 * lam
        limits_hold(robot.cmds)
    finally:
        assert ctl2.stop() == 0


def test_invalid_parameters_are_rejected_at_start(tmp_path):
    for arg, needle in (("kappa:=-1.0", "parameter kappa = -1.0: must be in [0.0, 1000000.0]"),
                        ("K_p:=[1.0, 2.0]", "parameter K_p"),
                        ("reference_sequence:=['pose9']", "pose9"),
                        ("executor:=fast", "parameter executor = 'fast'")):
        ctl = Proc("controller_node", "--params-file",
                   os.path.join(CONFIG, "controller_node.yaml"),
                   "-p", arg, log_path=tmp_path / "c.log")
        ctl.p.wait(timeout=30)
        out = ctl.output()
        assert ctl.stop() == 2, out
        assert needle in out and "Traceback" not in out, out


def test_start_with_vision_8_s_late_still_learns(ros_node, tmp_path):
    """The vision nodes start when the bridge and the controller are 8 s into the run
    (T_e would have passed if it counted from the first joint state): b_x is still learned
    to < 1 mm. Lockstep, so that the machine's load does not decide the outcome."""
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    x_true = np.array([0.5328, -0.1074, 0.0433])
    xs, js = [], []
    ros_node.create_subscription(PointStamped, "/clhbvs/x_hat", lambda m: xs.append(
        (_t(m), np.linalg.norm([m.point.x - x_true[0], m.point.y - x_true[1],
                                m.point.z - x_true[2]]))), 100)
    ros_node.create_subscription(JointState, "/joint_states", lambda m: js.append(_t(m)), 10)
    procs = [Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller_node.yaml"),
                  "-p", "switch_period_s:=1000.0", "-p", "vision_delay_s:=0.01",
                  "-p", "vision_wait_timeout_s:=1.0", log_path=tmp_path / "controller.log"),
             Proc("sim_bridge", "--params-file", os.path.join(CONFIG, "sim_bridge.yaml"),
                  "-p", "wait_for_subscribers:=2", "-p", "lockstep_timeout_s:=10.0",
                  log_path=tmp_path / "bridge.log")]
    try:
        assert ros_node.spin(lambda: bool(js) and js[-1] >= 8.0, 600.0), procs[1].output()
        procs += [Proc("feature_node", "--params-file", os.path.join(CONFIG, "feature_node.yaml"),
                       log_path=tmp_path / "features.log"),
                  Proc("homography_node", "--params-file",
                       os.path.join(CONFIG, "homography_node.yaml"),
                       log_path=tmp_path / "homography.log")]
        assert procs[0].wait_for("measurements fresh: servoing", 120.0), procs[0].output()
        assert ros_node.spin(lambda: bool(xs) and xs[-1][1] < 1e-3, 900.0), \
            (xs[-1:], procs[0].output()[-3000:])
        assert procs[0].wait_for("Psi_e frozen at t = ", 60.0), procs[0].output()
        out = procs[0].output()
        start = float(out.split("measurements fresh: servoing (t = ")[1].split(" s")[0])
        frozen = float(out.split("Psi_e frozen at t = ")[1].split(" s")[0])
        print(f"\nservoing from t = {start:.2f} s, Psi_e frozen at {frozen:.2f} s, "
              f"||x~|| = {xs[-1][1] * 1e3:.3f} mm at t = {xs[-1][0]:.2f} s")
        assert start > 8.0 and frozen >= start + 5.0 - 1e-3
    finally:
        _stop_all(procs)
