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
    return [Proc("sim_bridge", "--params-file", os.path.join(CONFIG, "sim_bridge.yaml"),
                 "-p", wait, *bridge_args, log_path=tmp_path / "bridge.log"),
            Proc("feature_node", "--params-file", os.path.join(CONFIG, "features.yaml"),
                 log_path=tmp_path / "features.log"),
            Proc("homography_node", "--params-file", os.path.join(CONFIG, "homography.yaml"),
                 log_path=tmp_path / "homography.log"),
            Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller.yaml"),
                 "-p", "vision_delay_s:=0.01", *controller_args,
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
        assert ros_node.spin(lambda: bool(xs) and xs[-1][0] >= 24.2, 240.0), \
            "\n".join(p.output()[-1500:] for p in procs)
        t = np.array([x[0] for x in xs])
        err = np.array([x[1] for x in xs])
        above = t[err >= 0.01]
        converged = above[-1] if above.size else 0.0
        i24 = int(np.argmin(np.abs(np.array([e[0] for e in evs]) - 24.0)))
        s24 = scal[int(np.argmin(np.abs(np.array([s[0] for s in scal]) - 24.0)))][1]
        print(f"\n||x~|| < 1 cm from t = {converged:.2f} s; at 24 s: u~ = {evs[i24][1]:+.3f} px, "
              f"v~ = {evs[i24][2]:+.3f} px, alpha = {s24['alpha']:.5f}, ||x~|| = {err[-1]:.2e} m")
        assert converged < 5.0
        assert abs(evs[i24][1]) < 1.0 and abs(evs[i24][2]) < 1.0
        assert abs(1.0 - s24["alpha"]) < 2e-3
    finally:
        _stop_all(procs)


def _trajectory(ros_node, tmp_path, robot_comp, seconds):
    from sensor_msgs.msg import JointState
    q = {}
    sub = ros_node.create_subscription(JointState, "/joint_states",
                                       lambda m: q.__setitem__(round(_t(m) * 1000),
                                                               np.array(m.position)), 1000)
    procs = _pipeline(tmp_path, ("-p", f"gravity_compensated_by_robot:={robot_comp}",
                                 "-p", "limit_torques:=false", "-p", "wait_for_subscribers:=2"),
                      ("-p", f"gravity_compensated_by_robot:={robot_comp}",
                       "-p", "tau_max:=[1e6,1e6,1e6,1e6,1e6,1e6,1e6]",
                       "-p", "dtau_max:=[1e9,1e9,1e9,1e9,1e9,1e9,1e9]"))
    try:
        assert ros_node.spin(lambda: len(q) > 0 and max(q) >= seconds * 1000, 120.0), \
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
        return self.js.get_subscription_count() > 0 and self.pts.get_subscription_count() > 0

    def state(self, dq=0.01, names=NAMES, position=None, t=None):
        from sensor_msgs.msg import JointState
        from clhbvs_ros.nodes.common import seconds_stamp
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
        from clhbvs_ros.nodes.common import seconds_stamp
        info = CameraInfo()
        info.header.stamp = seconds_stamp(self.t)
        info.k = [612.0, 0.0, 322.0, 0.0, 612.0, 234.0, 0.0, 0.0, 1.0]
        self.info.publish(info)

    def measurement(self, du=0.0, alpha=1.0, name="pose1"):
        from geometry_msgs.msg import Point32, PolygonStamped, TransformStamped
        from clhbvs_ros.nodes.common import seconds_stamp
        ref = yaml.safe_load(open(os.path.join(CONFIG, "reference_pose_1.yaml")))
        px = np.array(ref["/**"]["ros__parameters"]["reference"]["pixels"]).reshape(-1, 2)
        tf = TransformStamped()
        tf.header.stamp = seconds_stamp(self.t)
        tf.child_frame_id = name
        tf.transform.rotation.w = 1.0
        pts = PolygonStamped()
        pts.header.stamp = tf.header.stamp
        pts.polygon.points = [Point32(x=float(u + du), y=float(v), z=float(alpha))
                              for u, v in px]
        self.tf.publish(tf)
        self.pts.publish(pts)
        self.node.spin(lambda: False, 0.05)


def test_safety_holds_limits_and_bad_inputs(ros_node, tmp_path):
    ctl = Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller.yaml"),
               log_path=tmp_path / "c.log")
    try:
        robot = FakeRobot(ros_node)
        assert ros_node.spin(robot.ready, 20.0), ctl.output()
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        # no measurement yet: damping only (the robot adds gravity)
        assert robot.state(dq=0.01)
        assert np.allclose(robot.cmds[-1], -K_D * 0.01, atol=1e-9)
        assert ctl.wait_for("holding (damping, learning frozen): no measurement yet", 5.0)
        # a fresh measurement: servoing; a large pixel error is clamped and rate limited
        robot.measurement(du=5000.0)
        for _ in range(30):
            assert robot.state(dq=0.0)
        assert ctl.wait_for("measurements fresh: servoing", 5.0), ctl.output()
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


def test_persistence_saves_and_restores_the_estimate(ros_node, tmp_path):
    state = tmp_path / "learned.yaml"
    args = ("--params-file", os.path.join(CONFIG, "controller.yaml"),
            "-p", f"persistence_file:={state}")
    ctl = Proc("controller_node", *args, log_path=tmp_path / "c1.log")
    robot = FakeRobot(ros_node)
    try:
        assert ros_node.spin(robot.ready, 20.0)
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        robot.measurement(du=20.0)
        for _ in range(50):
            assert robot.state(dq=0.05)
    finally:
        assert ctl.stop() == 0, ctl.output()
    saved = yaml.safe_load(state.read_text())
    assert len(saved["x_hat"]) == 3 and saved["x_hat"] != [1.0, 0.5, 0.5]
    assert "Psi_e" in saved["memory"]
    ctl2 = Proc("controller_node", *args, log_path=tmp_path / "c2.log")
    try:
        assert ctl2.wait_for("loaded x_hat", 20.0), ctl2.output()
        assert f"{round(saved['x_hat'][0], 4)}" in ctl2.output()
    finally:
        assert ctl2.stop() == 0


def test_invalid_parameters_are_rejected_at_start(tmp_path):
    for arg, needle in (("kappa:=-1.0", "kappa must be >= 0"),
                        ("K_p:=[1.0, 2.0]", "parameter K_p"),
                        ("reference_sequence:=['pose9']", "pose9"),
                        ("executor:=fast", "parameter executor = 'fast'")):
        ctl = Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller.yaml"),
                   "-p", arg, log_path=tmp_path / "c.log")
        ctl.p.wait(timeout=30)
        out = ctl.output()
        assert ctl.stop() == 2, out
        assert needle in out and "Traceback" not in out, out
