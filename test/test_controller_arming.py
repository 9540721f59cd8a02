"""controller_node arming through ROS: ~/arm, ~/disarm, ~/state and the ramps, SIGTERM.

A lone controller_node (config/controller_node.yaml with auto_arm false) against the test's
fake robot; the torque limits and the rate limit per unit of robot time are asserted over
every command it published.
"""

import os
import signal

import numpy as np

from ros_helpers import Proc
from test_controller_node import CONFIG, FakeRobot

TAU_LIMIT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


def _call(node, client, timeout=10.0):
    from std_srvs.srv import Trigger
    assert node.spin(lambda: client.service_is_ready(), 20.0)
    future = client.call_async(Trigger.Request())
    assert node.spin(future.done, timeout)
    return future.result()


def _steps_hold(cmds, stamps):
    """Limits, and each change <= dtau_max * min(robot time since the last, 1 ms)."""
    cmds = np.asarray(cmds)
    assert np.all(np.isfinite(cmds)) and np.all(np.abs(cmds) <= TAU_LIMIT + 1e-9)
    steps = np.abs(np.diff(cmds, axis=0)).max(axis=1)
    allowed = 1000.0 * np.minimum(np.diff(np.asarray(stamps)), 1e-3)
    assert np.all(steps <= allowed + 1e-9), (steps.max(), int(np.argmax(steps - allowed)))
    return steps


def test_arm_disarm_and_sigterm_ramp_through_ros(ros_node, tmp_path):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    ctl = Proc("controller_node", "--params-file", os.path.join(CONFIG, "controller_node.yaml"),
               "-p", "auto_arm:=false", "-p", "K_p:=[0.05, 0.05, 60.0]",
               "-p", "torque_scale:=0.5", log_path=tmp_path / "c.log")
    states = []
    ros_node.create_subscription(String, "/controller_node/state",
                                 lambda m: states.append(m.data),
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
    arm = ros_node.create_client(Trigger, "/controller_node/arm")
    disarm = ros_node.create_client(Trigger, "/controller_node/disarm")
    robot = FakeRobot(ros_node)
    stamps = []

    def state(dt=0.001, **kw):
        stamps.append(robot.t + dt)
        ok = robot.state(t=robot.t + dt, **kw)
        assert ok, ctl.output()[-2000:]

    def servo(n, dt=0.001):
        for k in range(n):
            if k % 10 == 0:
                robot.measurement(du=200.0, t=robot.t + dt, wait=0.0)
            state(dt, dq=0.0)
    try:
        assert ros_node.spin(robot.ready, 20.0), ctl.output()
        assert ros_node.spin(lambda: states == ["disarmed"], 20.0), (states, ctl.output())
        assert ctl.wait_for("torque_scale = 0.5 (tau_max [43.5, 43.5, 43.5, 43.5, 6.0, 6.0, "
                            "6.0] N m), disarmed: arm with /controller_node/arm", 5.0)
        robot.camera_info()
        ros_node.spin(lambda: False, 0.2)
        for _ in range(20):                        # disarmed: zero, not damping
            state(dq=0.05)
        assert not np.any(robot.cmds), robot.cmds[-1]
        r = _call(ros_node, arm)
        assert not r.success and r.message == "cannot arm: no measurement yet (the tag is " \
            "not seen)", r.message
        servo(20)                                  # measurements, still disarmed
        assert not np.any(robot.cmds)
        r = _call(ros_node, arm)
        assert r.success, r.message
        assert ros_node.spin(lambda: states[-1:] == ["armed"], 5.0), states
        n_armed = len(robot.cmds)
        servo(60)
        armed = np.array(robot.cmds[n_armed:])
        assert np.abs(armed[0]).max() <= 1.0 + 1e-9            # ramps up from zero
        assert np.abs(armed[-1]).max() > 5.0                   # and pushes
        assert np.all(np.abs(armed) <= TAU_LIMIT * 0.5 + 1e-9)  # torque_scale 0.5
        # 10 kHz joint states: 0.1 N m per 0.1 ms message
        n_fast = len(robot.cmds)
        servo(100, dt=1e-4)
        fast = np.abs(np.diff(np.array(robot.cmds[n_fast - 1:]), axis=0)).max()
        assert fast <= 0.1 + 1e-9, fast
        # disarm: ramps down to zero, then zeros
        top = np.abs(robot.cmds[-1]).max()
        assert top > 5.0
        r = _call(ros_node, disarm)
        assert r.success, r.message
        n_dis = len(robot.cmds)
        for _ in range(int(top) + 10):
            state(dq=0.0)
        assert not np.any(robot.cmds[-1])
        assert len([c for c in robot.cmds[n_dis:] if c.any()]) >= int(top) - 1   # a ramp
        assert ros_node.spin(lambda: states[-2:] == ["disarming", "disarmed"], 5.0), states
        assert ctl.wait_for("controller disarming -> disarmed: the command reached the safe "
                            "torque (zero)", 5.0)
        # re-arm, push, then SIGTERM while the robot's joint states keep coming
        servo(5)
        r = _call(ros_node, arm)
        assert r.success, r.message
        servo(60)
        assert np.abs(robot.cmds[-1]).max() > 5.0
        ctl.p.send_signal(signal.SIGTERM)
        for _ in range(300):
            if not ctl.alive():
                break
            robot.t += 0.001
            stamps.append(robot.t)
            if not robot.state(t=robot.t, dq=0.0):   # no answer: it has gone
                stamps.pop()
        assert ctl.p.wait(timeout=20) == 0, ctl.output()
        ros_node.spin(lambda: False, 0.5)
        assert not np.any(robot.cmds[-1]), robot.cmds[-1]
        assert "controller disarming -> stopped: the command reached the safe torque " \
            "(zero)" in ctl.output()
        assert ros_node.spin(lambda: states[-1:] == ["stopped"], 5.0), states
        assert len(stamps) == len(robot.cmds), (len(stamps), len(robot.cmds))
        _steps_hold(robot.cmds, stamps)
    finally:
        ctl.stop()
