"""Faults in the full ROS pipeline: each is survived, then the servo re-converges.

Bridge in lockstep + feature, homography and controller nodes; faults injected by the
bridge in a sim-time window after the first convergence; checked from the topics: the
controller holds while it has no fresh measurement, the pixel error is back under 1 px
afterwards, and the torque commands and their rate stay within the robot's limits.
"""

import numpy as np
import pytest

from test_controller_node import _pipeline, _stop_all, _t

LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


def _run(ros_node, tmp_path, fault_args, until):
    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import Float64MultiArray
    cmds, evs = [], []
    ros_node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 lambda m: cmds.append(np.array(m.data)), 1000)
    ros_node.create_subscription(Vector3Stamped, "/clhbvs/e_v",
                                 lambda m: evs.append((_t(m), m.vector.x, m.vector.y)), 100)
    procs = _pipeline(tmp_path, fault_args,
                      ("-p", "switch_period_s:=1000.0"))
    try:
        assert ros_node.spin(lambda: bool(evs) and evs[-1][0] >= until, 900.0), \
            "\n".join(p.output()[-1500:] for p in procs)
        log = procs[-1].output()
    finally:
        _stop_all(procs)
    tau = np.array(cmds)
    assert np.all(np.abs(tau) <= LIMITS + 1e-9)
    assert np.all(np.abs(np.diff(tau, axis=0)) <= 1.0 + 1e-9)      # 1000 N m/s at 1 kHz
    return np.array(evs), log


@pytest.mark.parametrize("name, fault", [
    ("tag occluded for 1 s", ("-p", "fault_occlude:=true")),
    ("50 % of frames dropped and +100 ms latency", ("-p", "fault_drop_fraction:=0.5",
                                                    "-p", "fault_latency_s:=0.1")),
])
def test_fault_is_survived_and_the_servo_reconverges(ros_node, tmp_path, name, fault):
    start, length, end = 8.0, 1.0, 18.0
    evs, log = _run(ros_node, tmp_path, ("-p", f"fault_start_s:={start}", "-p",
                                         f"fault_duration_s:={length}", *fault), end)
    before = evs[(evs[:, 0] > start - 0.5) & (evs[:, 0] < start)]
    after = evs[evs[:, 0] > end - 0.5]
    print(f"\n{name}: |u~|, |v~| before the fault <= {np.abs(before[:, 1:]).max():.3f} px, at "
          f"the end <= {np.abs(after[:, 1:]).max():.3f} px")
    assert np.abs(after[:, 1:]).max() < 1.0
    if "occluded" in name:
        assert "holding (damping, learning frozen): measurement is" in log
        assert log.count("measurements fresh: servoing") >= 2          # and resumed
        # each transition is logged once, not once per 1 kHz tick of the 1 s occlusion
        assert log.count("measurement is") <= 3, log.count("measurement is")


def test_controller_restart_and_bridge_reset_are_survived(ros_node, tmp_path):
    """The controller is stopped and restarted mid-run (it keeps its learned estimate),
    then the simulator is reset to q0: the servo re-converges after each."""
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    from ros_helpers import Proc
    from test_controller_node import CONFIG
    import os
    state = tmp_path / "learned.yaml"
    cmds, evs, xs = [], [], []
    ros_node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 lambda m: cmds.append(np.array(m.data)), 1000)
    ros_node.create_subscription(Vector3Stamped, "/clhbvs/e_v",
                                 lambda m: evs.append((_t(m), m.vector.x, m.vector.y)), 100)
    ros_node.create_subscription(PointStamped, "/clhbvs/x_hat",
                                 lambda m: xs.append(np.array([m.point.x, m.point.y,
                                                               m.point.z])), 100)
    procs = _pipeline(tmp_path, (), ("-p", "switch_period_s:=1000.0",
                                     "-p", f"persistence_file:={state}"))
    args = ["--params-file", os.path.join(CONFIG, "controller_node.yaml"), "-p",
            "vision_delay_s:=0.01", "-p", "switch_period_s:=1000.0", "-p",
            f"persistence_file:={state}"]
    x_true = np.array([0.5328, -0.1074, 0.0433])
    try:
        assert ros_node.spin(lambda: bool(evs) and evs[-1][0] >= 7.0, 600.0)
        assert procs[3].stop() == 0                      # SIGINT: it saves what it learned
        assert state.exists()
        n = len(evs)
        procs[3] = Proc("controller_node", *args, log_path=tmp_path / "controller2.log")
        assert procs[3].wait_for("loaded x_hat", 30.0), procs[3].output()
        assert ros_node.spin(lambda: len(evs) > n and evs[-1][0] >= 16.0, 600.0)
        after_restart = np.array(evs[-20:])
        assert np.abs(after_restart[:, 1:]).max() < 1.0, after_restart[-1]
        assert np.linalg.norm(xs[-1] - x_true) < 1e-3    # the learned estimate was kept
        reset = ros_node.create_client(Trigger, "/sim/reset")
        assert reset.wait_for_service(timeout_sec=10.0)
        fut = reset.call_async(Trigger.Request())
        assert ros_node.spin(fut.done, 10.0) and fut.result().success
        n = len(evs)
        assert ros_node.spin(lambda: len(evs) > n + 5 and evs[-1][0] >= 14.0
                             and evs[-1][0] < 20.0, 600.0), procs[3].output()[-2000:]
        assert "time jumped back" in procs[3].output()
        assert np.abs(np.array(evs[-20:])[:, 1:]).max() < 1.0
    finally:
        _stop_all(procs)
    tau = np.array(cmds)
    assert np.all(np.abs(tau) <= LIMITS + 1e-9)
