"""Controller-side safety for franka_ros2's held-command semantics (a ramp to zero torque on
shutdown, a silent or stopped robot), against a lone controller_node with config/fr3/ (it
starts disarmed: the fake robot shows it the tag and arms it)."""

import numpy as np
import pytest

# -- controller-side safety for the held-command semantics -----------------------------------

TAU_LIMIT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
FR3_Q0 = [0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047]


class _FakeFR3:
    """franka_ros2 stand-in for a lone controller_node: franka/joint_states in, commands out."""

    def __init__(self, node):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        import time
        self.node = node
        self.js = node.create_publisher(JointState, "/franka/joint_states", 100)
        self.cmds = []                      # (wall time, torques)
        node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 lambda m: self.cmds.append((time.monotonic(),
                                                             np.array(m.data))), 5000)
        from geometry_msgs.msg import PolygonStamped, TransformStamped
        from sensor_msgs.msg import CameraInfo
        self.info = node.create_publisher(CameraInfo, "/camera/camera/color/camera_info", 10)
        self.tf = node.create_publisher(TransformStamped, "/homography/transform", 10)
        self.pts = node.create_publisher(PolygonStamped, "/homography/points", 10)
        self.t = 0.0

    def ready(self):
        return all(p.get_subscription_count() > 0 for p in (self.js, self.info, self.tf,
                                                            self.pts)) and \
            self.node.count_publishers("/effort_controller/commands") > 0

    def arm(self):
        """Show the controller the tag at its reference and call ~/arm; return the number
        of commands before arming (the disarmed controller's zeros)."""
        import os
        import yaml
        from geometry_msgs.msg import Point32, PolygonStamped, TransformStamped
        from sensor_msgs.msg import CameraInfo
        from std_srvs.srv import Trigger
        from conftest import ROOT
        from clhbvs_ros.nodes.stamps import seconds_stamp
        ref = yaml.safe_load(open(os.path.join(ROOT, "config", "fr3", "reference_pose_1.yaml")))
        px = np.array(ref["/**"]["ros__parameters"]["reference"]["pixels"]).reshape(-1, 2)
        info = CameraInfo()
        info.width, info.height = 640, 480
        info.k = [612.0, 0.0, 322.0, 0.0, 612.0, 234.0, 0.0, 0.0, 1.0]
        self.info.publish(info)
        self.node.spin(lambda: False, 0.2)
        client = self.node.create_client(Trigger, "/controller_node/arm")
        assert self.node.spin(client.service_is_ready, 20.0)
        for _ in range(20):
            tf, pts = TransformStamped(), PolygonStamped()
            tf.header.stamp = pts.header.stamp = seconds_stamp(self.t + 0.001)
            tf.child_frame_id = "pose1"
            tf.transform.rotation.w = 1.0
            pts.polygon.points = [Point32(x=float(u), y=float(v), z=1.0) for u, v in px]
            self.tf.publish(tf)
            self.pts.publish(pts)
            self.states(5)
            future = client.call_async(Trigger.Request())
            assert self.node.spin(future.done, 10.0)
            if future.result().success:
                return len(self.cmds)
        raise AssertionError(f"not armed: {future.result().message}")

    def states(self, n, dq=0.05, frozen=False, period=0.002):
        """Publish n joint states (fresh stamps; frozen: identical q, dq, effort)."""
        import time
        from sensor_msgs.msg import JointState
        from clhbvs_ros.nodes.stamps import seconds_stamp
        for _ in range(n):
            self.t += 0.001
            m = JointState()
            m.header.stamp = seconds_stamp(self.t)
            m.name = [f"fr3_joint{i}" for i in range(1, 8)]
            drift = 0.0 if frozen else self.t * 1e-3
            m.position = [q + drift for q in FR3_Q0]
            m.velocity = [dq] * 7
            m.effort = [0.0] * 7
            self.js.publish(m)
            end = time.monotonic() + period
            while time.monotonic() < end:
                self.node.spin(lambda: False, 0.0005)

    def check_limits(self):
        tau = np.array([c for _, c in self.cmds])
        assert tau.size and np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= TAU_LIMIT + 1e-9)


def _lone_controller(tmp_path, *args):
    import os
    from conftest import ROOT
    from ros_helpers import Proc
    return Proc("controller_node", "--params-file",
                os.path.join(ROOT, "config", "fr3", "controller_node.yaml"), *args,
                log_path=tmp_path / "controller.log")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_controller_publishes_zero_torque_on_shutdown(ros_node, tmp_path, sig):
    """The forward controller holds the last command forever: on SIGINT/SIGTERM the
    controller's last message is a zero torque (the robot then holds itself up), reached
    by a ramp at <= 1 N m per 1 ms step (no joint states come after the signal here: the
    ramp is paced by the wall clock)."""
    import signal
    ctl = _lone_controller(tmp_path, "-p", "robot_silence_s:=5.0")   # only the shutdown acts
    robot = _FakeFR3(ros_node)
    try:
        assert ros_node.spin(robot.ready, 30.0), ctl.output()
        robot.arm()
        robot.states(400, dq=0.3)                     # moving: hold torque -K_d dq != 0
        assert ros_node.spin(lambda: len(robot.cmds) >= 150, 10.0), ctl.output()
        assert np.abs(robot.cmds[-1][1]).max() > 5.0
        ctl.p.send_signal(getattr(signal, sig))
        assert ctl.p.wait(timeout=20) == 0, ctl.output()
        ros_node.spin(lambda: False, 1.0)
        robot.check_limits()
        assert np.array_equal(robot.cmds[-1][1], np.zeros(7)), robot.cmds[-1]
        tau = np.array([c for _, c in robot.cmds])
        assert np.abs(np.diff(tau, axis=0)).max() <= 1.0 + 1e-9      # never a step
        assert "controller disarming -> stopped: the command reached the safe torque " \
            "(zero)" in ctl.output()
    finally:
        ctl.stop()


def test_controller_stops_commanding_a_silent_robot(ros_node, tmp_path):
    """No joint state for robot_silence_s: one zero torque, then nothing until the robot
    is back; then it commands again."""
    import time
    ctl = _lone_controller(tmp_path, "-p", "robot_silence_s:=0.1")
    robot = _FakeFR3(ros_node)
    try:
        assert ros_node.spin(robot.ready, 30.0), ctl.output()
        robot.arm()
        robot.states(300)
        t_last = time.monotonic()
        assert ros_node.spin(lambda: robot.cmds and np.array_equal(robot.cmds[-1][1],
                                                                   np.zeros(7)), 2.0), \
            (robot.cmds[-1], ctl.output())
        t_zero = robot.cmds[-1][0]
        # about robot_silence_s after the last state (read on the test's clock, after
        # its own delivery: +- a few ms)
        assert 0.08 <= t_zero - t_last < 0.5, t_zero - t_last
        n = len(robot.cmds)
        ros_node.spin(lambda: False, 1.0)
        assert len(robot.cmds) == n                 # stopped commanding
        assert ctl.wait_for("the robot is silent", 2.0), ctl.output()
        robot.states(100)                           # back: commands again
        assert ros_node.spin(lambda: len(robot.cmds) > n + 50, 5.0)
        assert np.abs(robot.cmds[-1][1]).max() > 0.1
        robot.check_limits()
    finally:
        assert ctl.stop() == 0


def test_controller_stops_commanding_a_robot_whose_state_stopped_changing(ros_node, tmp_path):
    """Joint states that keep coming but are bit-identical (franka_hardware after a reflex)
    while commanding: one zero torque after robot_frozen_s, then no commands until they
    change again."""
    # robot_silence_s 1 s: a Python publisher on a loaded machine pauses > 0.1 s at times
    ctl = _lone_controller(tmp_path, "-p", "robot_frozen_s:=0.2", "-p", "robot_silence_s:=1.0")
    robot = _FakeFR3(ros_node)
    try:
        assert ros_node.spin(robot.ready, 30.0), ctl.output()
        n0 = robot.arm()
        robot.states(200)
        robot.states(400, frozen=True)              # ~0.8 s of identical states
        ros_node.spin(lambda: False, 0.5)
        zeros = [i for i, (_, c) in enumerate(robot.cmds) if not c.any() and i >= n0]
        assert len(zeros) == 1 and zeros[0] == len(robot.cmds) - 1, (zeros, len(robot.cmds))
        assert ctl.wait_for("the robot has stopped", 2.0), ctl.output()
        n = len(robot.cmds)
        robot.states(100)                           # changing again: commands again
        assert ros_node.spin(lambda: len(robot.cmds) > n + 50, 5.0)
        robot.check_limits()
    finally:
        assert ctl.stop() == 0
