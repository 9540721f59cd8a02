"""controller_node against hostile inputs, each through ROS.

Every test starts its own controller_node, feeds it with a fake robot (joint states,
CameraInfo, measurements) and asserts the torque limits and the <= 1 N m step per 1 ms
command over every command it received.
"""

import ast
import os
import time

import numpy as np

from conftest import ROOT
from ros_helpers import Proc
from test_controller_node import CONFIG, FakeRobot, K_D, limits_hold, NAMES, Q0


def _controller(tmp_path, *args, name="c.log"):
    return Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller_node.yaml"),
                *args, log_path=tmp_path / name)


def _start(ros_node, ctl, t0=0.0):
    robot = FakeRobot(ros_node)
    robot.t = t0
    assert ros_node.spin(robot.ready, 20.0), ctl.output()
    robot.camera_info()
    ros_node.spin(lambda: False, 0.2)
    return robot


def _servo(robot, n, du=20.0, every=10, dq=0.0):
    for k in range(n):
        if k % every == 0:
            robot.measurement(du=du, wait=0.0)
        assert robot.state(dq=dq)


def _scalars(ros_node):
    from sensor_msgs.msg import JointState
    out = []
    ros_node.create_subscription(JointState, "/clhbvs/scalars",
                                 lambda m: out.append(dict(zip(m.name, m.position))), 100)
    return out


def _x_hat(ros_node):
    from geometry_msgs.msg import PointStamped
    out = []
    ros_node.create_subscription(PointStamped, "/clhbvs/x_hat", lambda m: out.append(
        np.array([m.point.x, m.point.y, m.point.z])), 100)
    return out


def test_one_outlier_measurement_does_not_poison_the_estimate(ros_node, tmp_path):
    """alpha = 1e30, u = 1e30 px, u + 1e6 px, u + 300 px: rejected with a line;
    x_hat stays put, the commands stay within the limits."""
    ctl = _controller(tmp_path, "-p", "K_p:=[0.01, 0.01, 60.0]")
    xs = _x_hat(ros_node)
    scal = _scalars(ros_node)
    try:
        robot = _start(ros_node, ctl)
        _servo(robot, 100)
        assert ros_node.spin(lambda: bool(xs), 2.0)
        for bad in ({"alpha": 1e30}, {"du": 1e30}, {"du": 1e6}, {"du": 300.0}):
            robot.measurement(wait=0.0, **bad)
            _servo(robot, 100)
        out = ctl.output()
        assert np.abs(np.array(xs)).max() < 2.0, np.abs(np.array(xs)).max()
        limits_hold(robot.cmds)
        assert ros_node.spin(lambda: scal and scal[-1]["rejected_measurements"] == 4, 2.0), \
            (scal[-1:], out)
        assert "outside alpha_range" in out and "outside the 640x480 image" in out
        assert "jump from the last accepted one" in out
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_persisted_state_is_validated_on_load(tmp_path):
    """A persisted x_hat of 1e28 m (or a non-frozen, non-symmetric memory) is refused
    at start with one line naming the field."""
    state = tmp_path / "learned.yaml"
    for content, needle in (
            ("x_hat: [1.0e+28, 0.0, 0.0]\nmemory: null\n", "x_hat[0] = 1e+28 is outside"),
            ("x_hat: [0.5, 0.0, 0.0]\nmemory: {Psi_e: [[1, 2, 0], [0, 1, 0], [0, 0, 1]], "
             "Phi_y: [0, 0, 0], frozen: true}\n", "is not symmetric"),
            ("x_hat: [0.5, 0.0, 0.0]\nmemory: {Psi_e: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "
             "Phi_y: [0, 0, 0], frozen: false}\n", "only a frozen memory")):
        state.write_text(content)
        ctl = _controller(tmp_path, "-p", f"persistence_file:={state}")
        ctl.p.wait(timeout=30)
        out = ctl.output()
        assert ctl.stop() == 2, out
        assert needle in out and "Traceback" not in out, out
        assert len([ln for ln in out.splitlines() if "error" in ln]) == 1, out


def test_no_import_inside_the_callbacks():
    """Every import of controller_node is at module level: an import inside a callback
    stalls the 1 kHz loop (hundreds of ms) on the first measurement."""
    path = os.path.join(ROOT, "clhbvs_ros", "nodes", "controller_node.py")
    tree = ast.parse(open(path).read())
    inner = [f"{node.name}: line {sub.lineno}" for node in ast.walk(tree)
             if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
             for sub in ast.walk(node) if isinstance(sub, (ast.Import, ast.ImportFrom))]
    assert not inner, inner


def test_rate_limit_holds_per_message_after_a_bad_joint_state_hold(ros_node, tmp_path):
    """After a hold caused by bad joint states, the next good state stamped 10 ms
    later moves the command by at most 1 N m."""
    ctl = _controller(tmp_path, "-p", "K_p:=[0.05, 0.05, 60.0]")
    try:
        robot = _start(ros_node, ctl)
        _servo(robot, 60, du=200.0)
        assert np.abs(robot.cmds[-1]).max() > 5.0
        for _ in range(10):
            assert robot.state(position=[float("nan")] + Q0[1:])
        robot.t += 0.01
        robot.measurement(du=200.0, wait=0.0)
        _servo(robot, 20, du=200.0)
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_bad_joint_state_hold_damps_with_the_last_good_velocity(ros_node, tmp_path):
    """The hold of a bad joint state is -K_d dq of the last good state, not zero."""
    ctl = _controller(tmp_path)
    try:
        robot = _start(ros_node, ctl)
        _servo(robot, 1)                               # a measurement: auto_arm arms
        assert robot.state(dq=0.3)
        for _ in range(30):
            assert robot.state(position=[float("nan")] + Q0[1:], dq=5.0)
        assert np.allclose(robot.cmds[-1], -K_D * 0.3, atol=1e-9), robot.cmds[-1]
        assert ctl.wait_for("holding (damping on the last good velocity)", 5.0)
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_a_single_outlier_stamp_moves_neither_schedule_nor_memory(ros_node, tmp_path):
    """A joint state stamped 0, one with a negative stamp and one 1e6 s ahead, among
    wall-clock stamps: no reference switch, no freeze of the learning memory."""
    from std_msgs.msg import String
    refs = []
    ros_node.create_subscription(String, "/clhbvs/reference", lambda m: refs.append(m.data),
                                 10)
    scal = _scalars(ros_node)
    ctl = _controller(tmp_path)
    try:
        robot = _start(ros_node, ctl, t0=1.7e9)
        _servo(robot, 50)
        for bad in (0.0, -5.0, 1.7e9 + 1e6):
            good = robot.t
            assert robot.state(t=bad)
            robot.t = good
            _servo(robot, 30)
        assert ros_node.spin(lambda: len(scal) > 5, 2.0)
        out = ctl.output()
        assert "switched" not in out and "Psi_e frozen" not in out, out
        assert scal[-1]["psi_frozen"] == 0.0
        assert set(refs) <= {"pose1"}, refs
        assert out.count("held until 3 consecutive states confirm it") >= 1
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_vision_delay_with_a_frame_never_measured_does_not_stall(ros_node, tmp_path):
    """A frame announced by its CameraInfo but never measured: the joint states
    keep being answered after vision_wait_timeout_s, and the timeout is logged."""
    ctl = _controller(tmp_path, "-p", "vision_delay_s:=0.01", "-p",
                      "vision_wait_timeout_s:=0.3")
    try:
        robot = FakeRobot(ros_node)
        assert ros_node.spin(robot.ready, 20.0), ctl.output()
        assert robot.state()
        robot.camera_info()                            # announces the frame at t = 0.001
        ros_node.spin(lambda: False, 0.2)
        from sensor_msgs.msg import JointState
        from clhbvs_ros.nodes.stamps import seconds_stamp
        start = len(robot.cmds)
        for k in range(600):                            # ~1 kHz, not waiting for answers
            m = JointState()
            robot.t += 0.001
            m.header.stamp = seconds_stamp(robot.t)
            m.name = NAMES
            m.position = list(Q0)
            m.velocity = [0.0] * 7
            robot.js.publish(m)
            ros_node.spin(lambda: False, 0.001)
        ros_node.spin(lambda: False, 0.5)
        answered = len(robot.cmds) - start
        print(f"\n{answered} of 600 joint states answered")
        assert answered >= 400, answered
        assert ctl.wait_for("no measurement of the frame at t = 0.001 s within "
                            "vision_wait_timeout_s", 2.0), ctl.output()
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_a_dropped_frame_is_not_waited_for(ros_node, tmp_path):
    """A frame rejected in pairing (against another reference) leaves the wait
    list: the next joint state is answered at once, not after vision_wait_timeout_s."""
    ctl = _controller(tmp_path, "-p", "vision_delay_s:=0.01", "-p",
                      "vision_wait_timeout_s:=3.0")
    try:
        robot = FakeRobot(ros_node)
        assert ros_node.spin(robot.ready, 20.0), ctl.output()
        assert robot.state()
        robot.camera_info()
        robot.measurement(name="pose3")
        ros_node.spin(lambda: False, 0.2)
        for _ in range(10):
            assert robot.state()
        t0 = time.monotonic()
        assert robot.state()
        assert time.monotonic() - t0 < 1.0
        assert ctl.wait_for("is against reference 'pose3' while 'pose1' is active", 2.0)
        assert ctl.wait_for("waiting for a measurement against 'pose1' (measurements are "
                            "against 'pose3')", 2.0), ctl.output()
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_parameters_out_of_range_are_refused_at_start(tmp_path):
    """One line naming field and value, exit 2, for each."""
    cases = (("tau_max:=[100.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]",
              "tau_max[0] = 100.0 exceeds the robot's limit 87 N m"),
             ("dtau_max:=[1e9, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3]", "dtau_max[0] = 1000000000.0"),
             ("switch_period_s:=.nan", "parameter switch_period_s = nan"),
             ("time_jump_s:=-1.0", "parameter time_jump_s = -1.0: must be in"),
             ("measurement_timeout_s:=1e9", "parameter measurement_timeout_s = 1000000000.0"),
             ("x_hat0:=[1e9, 0.0, 0.0]", "x_hat0[0] = 1000000000.0 is outside"),
             ("switch_period_s:=0.001", "parameter switch_period_s = 0.001"))
    procs = [(needle, _controller(tmp_path, "-p", arg, name=f"c{i}.log"))
             for i, (arg, needle) in enumerate(cases)]
    for needle, ctl in procs:
        ctl.p.wait(timeout=60)
        out = ctl.output()
        assert ctl.stop() == 2, out
        assert needle in out and "Traceback" not in out, out


def test_scalar_parameters_have_ros_ranges(ros_node, tmp_path):
    """The ranges are in the ParameterDescriptor (what ros2 param describe shows)."""
    from rcl_interfaces.srv import DescribeParameters
    ctl = _controller(tmp_path)
    try:
        cli = ros_node.create_client(DescribeParameters, "/controller_node/describe_parameters")
        assert cli.wait_for_service(timeout_sec=20.0), ctl.output()
        req = DescribeParameters.Request(names=["kappa", "time_jump_s", "stamp_confirm"])
        fut = cli.call_async(req)
        assert ros_node.spin(fut.done, 10.0)
        kappa, jump, confirm = fut.result().descriptors
        assert kappa.floating_point_range[0].from_value == 0.0
        assert jump.floating_point_range[0].from_value > 0.0
        assert confirm.integer_range[0].from_value == 1
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_a_second_publisher_on_the_command_topic_is_logged(ros_node, tmp_path):
    """controller_node names another publisher on its own command topic in its log."""
    from std_msgs.msg import Float64MultiArray
    ctl = _controller(tmp_path)
    try:
        assert ctl.wait_for("controller_node: kappa", 20.0)
        ros_node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
        # the graph first (the controller's publisher and this one), then the line: both are
        # discovery, which a loaded machine delays; generous timeouts, no fixed wait
        assert ros_node.spin(lambda: ros_node.count_publishers(
            "/effort_controller/commands") == 2, 60.0)
        assert ctl.wait_for("2 publishers on /effort_controller/commands: another node also "
                            "sends torques (/test_client)", 60.0), ctl.output()
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_duplicated_joint_names_are_rejected(ros_node, tmp_path):
    """Duplicated joint names: a hold with a line naming the name, not the first copy."""
    ctl = _controller(tmp_path)
    try:
        robot = _start(ros_node, ctl)
        _servo(robot, 30, dq=0.01)
        for _ in range(30):                            # panda_joint1 twice
            assert robot.state(names=[NAMES[0]] + NAMES, position=[0.0] + Q0, dq=3.0)
        assert ctl.wait_for("joint state names panda_joint1 more than once", 5.0), \
            ctl.output()
        assert np.allclose(robot.cmds[-1], -K_D * 0.01, atol=1e-9), robot.cmds[-1]
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_messages_name_what_is_wrong(ros_node, tmp_path):
    """A CameraInfo with k[8] = 2.0 is named ("invalid CameraInfo: k[8]=2.0", not "no
    CameraInfo yet"), holding against another reference said, 3- and 1-point
    measurements rejected with a line."""
    from sensor_msgs.msg import CameraInfo
    from clhbvs_ros.nodes.stamps import seconds_stamp
    ctl = _controller(tmp_path)
    try:
        robot = FakeRobot(ros_node)
        assert ros_node.spin(robot.ready, 20.0), ctl.output()
        info = CameraInfo()
        info.header.stamp = seconds_stamp(0.0)
        info.width, info.height = 640, 480
        info.k = [612.0, 0.0, 322.0, 0.0, 612.0, 234.0, 0.0, 0.0, 2.0]
        robot.info.publish(info)
        ros_node.spin(lambda: False, 0.2)
        assert ctl.wait_for("invalid CameraInfo: k[8]=2.0", 5.0), ctl.output()
        assert robot.state()                           # (disarmed until a measurement)
        assert ctl.wait_for("auto_arm waits: invalid CameraInfo: k[8]=2.0",
                            5.0), ctl.output()
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        robot.measurement(n_points=3)
        robot.measurement(n_points=1)
        assert robot.state()
        assert ctl.wait_for("rejected: 3 points, the reference has 4", 5.0), ctl.output()
        assert ctl.wait_for("rejected: 1 points, the reference has 4", 5.0), ctl.output()
        robot.measurement(name="pose2")
        assert robot.state()
        assert ctl.wait_for("waiting for a measurement against 'pose1'", 5.0), ctl.output()
        limits_hold(robot.cmds)
    finally:
        assert ctl.stop() == 0, ctl.output()


def test_first_command_includes_gravity_when_the_controller_adds_it(ros_node, tmp_path):
    """With gravity_compensated_by_robot false the first command is g(q) - K_d dq
    (the rate limit starts from g(q)), not a 1 N m step from zero: the arm does not sag."""
    from clhbvs_ros.core.robot_model import RobotModel
    ctl = _controller(tmp_path, "-p", "gravity_compensated_by_robot:=false")
    try:
        robot = _start(ros_node, ctl)
        assert robot.state(dq=0.0)
        g = RobotModel().gravity(np.array(Q0))
        assert np.allclose(robot.cmds[0], g, atol=1e-9), (robot.cmds[0], g)
        assert np.abs(g).max() > 10.0
        for _ in range(20):
            assert robot.state(dq=0.0)
        assert np.all(np.abs(np.diff(robot.cmds, axis=0)) <= 1.0 + 1e-9)
    finally:
        assert ctl.stop() == 0, ctl.output()
