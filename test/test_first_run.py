"""A first run on a real arm: the bridge's controller-manager side, guard_node, run_robot.sh's
refusals (docs/real_robot.md, "First run").
"""

import os
import subprocess
import sys

import numpy as np
import pytest

TAU_MAX = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]


# -- guard_node's limits (offline) ----------------------------------------------------------

@pytest.mark.parametrize("tau, previous, needle", [
    ([0.0] * 7, None, None),
    ([1.0, 0, 0, 0, 0, 0, 0], np.zeros(7), None),                 # 1 N m per ms: the limit
    ([1.5, 0, 0, 0, 0, 0, 0], np.zeros(7), "tau_1 stepped 1.500 N m"),
    ([0, 0, 0, 0, 12.5, 0, 0], None, "tau_5 = 12.500 N m exceeds tau_max = 12"),
    ([0.0] * 6, None, "6 values, expected 7"),
    ([float("nan")] + [0.0] * 6, None, "not finite"),
])
def test_guard_sees_torque_and_rate_violations(tau, previous, needle):
    from clhbvs_ros.nodes.guard_node import command_violation
    why = command_violation(np.array(tau), previous, TAU_MAX, 1.0 + 1e-6)
    assert (why is None) if needle is None else (needle in why), why


# -- run_robot.sh refuses what must not drive a robot -----------------------------------------

def _write_params(tmp_path, mark, configure=True):
    """A params folder (controller_node.yaml + one reference) with the given taught_on mark."""
    d = tmp_path / "params"
    d.mkdir()
    ref = d / "reference_pose_1.yaml"
    ref.write_text("# Reference pose 'pose1', taught by showing (teach_reference): mean of 30 "
                   "frames, corner std <= 0.01 px.\n" + (f"# taught_on: {mark}\n" if mark else "")
                   + "/**:\n  ros__parameters:\n    reference:\n      name: pose1\n")
    head = ("# Parameters of controller_node, written by python -m clhbvs_ros.configure from\n"
            "# my_fr3.yaml: edit the scenario (or --set), not this file.\n") if configure else ""
    (d / "controller_node.yaml").write_text(
        head + "controller_node:\n  ros__parameters:\n    reference_files: "
        "[reference_pose_1.yaml]\n")
    return d


@pytest.mark.parametrize("mark, configure, ok, needle", [
    ("robot", True, True, ""),
    ("simulation", True, False, "was taught in simulation"),
    (None, True, False, "without a taught_on mark"),
    ("robot", False, False, "not written by python -m clhbvs_ros.configure"),
])
def test_robot_params_refuse_sim_taught_references(tmp_path, mark, configure, ok, needle):
    from clhbvs_ros.robot_params import check, RobotParamsError
    d = _write_params(tmp_path, mark, configure)
    if ok:
        assert check(str(d)) == [str(d / "reference_pose_1.yaml")]
    else:
        with pytest.raises(RobotParamsError, match=needle):
            check(str(d))


def test_the_package_fr3_references_are_refused():
    """config/fr3/ (the paper's hand-eye, references taught in simulation) cannot drive a
    robot."""
    from conftest import ROOT
    from clhbvs_ros.robot_params import check, RobotParamsError
    with pytest.raises(RobotParamsError, match="taught_on"):
        check(os.path.join(ROOT, "config", "fr3"), os.path.join(ROOT, "config"))


@pytest.mark.parametrize("args, needle", [
    ([], "--params is required on a robot"),
    (["--params", "CONFIG_FR3"], "taught without a taught_on mark"),
    (["--params", "PARAMS", "--torque-scale", "1.5"], "--torque-scale must be in (0, 1]"),
])
def test_run_robot_refuses_without_params_and_sim_references(tmp_path, args, needle):
    from conftest import ROOT
    from ros_helpers import domain_id
    d = _write_params(tmp_path, "simulation")
    args = [{"CONFIG_FR3": os.path.join(ROOT, "config", "fr3"), "PARAMS": str(d)}.get(a, a)
            for a in args]
    for f in ("feature_node", "homography_node"):
        (d / f"{f}.yaml").write_text(f"{f}:\n  ros__parameters: {{}}\n")
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "run_robot.sh"), *args,
                        "--out", str(tmp_path / "run"), "--wait", "1"],
                       capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id())))
    assert r.returncode == 2, r.stdout + r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and needle in errors[0], r.stderr
    assert not (tmp_path / "run" / "bag").exists()           # no node was started


# -- the bridge's franka_ros2 profile: controller manager's side -------------------------------

def _call(ros_node, name, timeout=20.0):
    from std_srvs.srv import Trigger
    client = ros_node.create_client(Trigger, name)
    assert client.wait_for_service(timeout_sec=timeout), name
    fut = client.call_async(Trigger.Request())
    assert ros_node.spin(fut.done, timeout), name
    return fut.result()


def test_bridge_inactive_at_start_activation_deactivation_and_reflex(ros_node, tmp_path):
    """franka_ros2 profile (realtime): effort_controller inactive at start (commands ignored,
    the arm holds position), active after the stand-in activation, holding position after
    deactivation; a reflex silences the joint states with one line naming the recovery
    steps, which bring them back (hardware active, effort_controller inactive)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from ros_helpers import Proc
    bridge = Proc("sim_bridge", "-p", "profile:=franka_ros2", "-p", "mode:=realtime",
                  log_path=tmp_path / "bridge.log")
    try:
        got = []
        ros_node.create_subscription(JointState, "/joint_states", got.append, 100)
        pub = ros_node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
        push = Float64MultiArray(data=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
        assert ros_node.spin(lambda: len(got) > 5 and pub.get_subscription_count() > 0,
                             30.0), bridge.output()
        q_start = np.array(got[-1].position)
        n = len(got)
        pub.publish(push)                       # inactive: ignored
        assert ros_node.spin(lambda: len(got) > n + 15, 10.0)   # 0.5 s of the 30 Hz stream
        assert np.abs(np.array(got[-1].position) - q_start).max() < 1e-4, "moved while inactive"
        res = _call(ros_node, "/controller_manager/effort_controller/activate")
        assert res.success and "no torque until the first command" in res.message
        pub.publish(push)
        assert ros_node.spin(lambda: abs(got[-1].velocity[6]) > 0.05, 10.0), bridge.output()
        res = _call(ros_node, "/controller_manager/effort_controller/deactivate")
        assert res.success and "holds position" in res.message
        assert ros_node.spin(lambda: abs(got[-1].velocity[6]) < 1e-3, 10.0)
        n = len(got)
        q_held = np.array(got[-1].position)
        pub.publish(push)                       # inactive again: ignored, the arm holds
        assert ros_node.spin(lambda: len(got) > n + 15, 10.0)
        assert np.abs(np.array(got[-1].position) - q_held).max() < 1e-3   # (settling)
        assert np.abs(np.array(got[-1].velocity)).max() < 1e-3
        # a reflex: the stream goes silent (it does not freeze), one line with the steps
        res = _call(ros_node, "/sim/reflex")
        assert res.success
        assert bridge.wait_for("reflex at t =", 5.0)
        line = next(ln for ln in bridge.output().splitlines() if "reflex at t =" in ln)
        for step in ("error_recovery", "controller_manager/hardware/activate",
                     "controller_manager/effort_controller/activate", "relaunch"):
            assert step in line, line
        ros_node.spin(lambda: False, 0.3)        # what was on its way
        n = len(got)
        ros_node.spin(lambda: False, 1.0)
        assert len(got) == n, "joint states after a reflex"
        res = _call(ros_node, "/controller_manager/effort_controller/activate")
        assert not res.success and "UNCONFIGURED" in res.message   # recovery first
        assert _call(ros_node, "/action_server/error_recovery").success
        assert _call(ros_node, "/controller_manager/hardware/activate").success
        assert ros_node.spin(lambda: len(got) > n + 5, 10.0)       # the stream is back
        q_after = np.array(got[-1].position)
        assert np.abs(q_after - q_held).max() < 1e-3               # held where it stopped
    finally:
        assert bridge.stop() == 0


# -- guard_node: SIGKILL of the commander, a torque-rate violation ---------------------------

COMMANDER = r"""
import sys, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
mode = sys.argv[1]
rclpy.init()
node = Node("commander")
pub = node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
n = [0]
def on_state(msg):
    n[0] += 1
    tau = [0.0] * 7
    if mode == "violation" and n[0] >= 300:
        tau[0] = 5.0                          # a 5 N m step in one command
    pub.publish(Float64MultiArray(data=tau))
node.create_subscription(JointState, "/franka/joint_states", on_state, 10)
rclpy.spin(node)
"""


@pytest.mark.parametrize("fault", ["sigkill", "violation"])
def test_guard_deactivates_on_controller_sigkill_and_on_a_violation(ros_node, tmp_path, fault):
    """Lockstep bridge (franka_ros2 profile, effort_controller active), a commander that
    answers every joint state, guard_node on robot time. SIGKILL of the commander: the
    guard deactivates effort_controller within 100 ms of robot time after the last command
    the arm received; a 5 N m step in one command: it deactivates too. The arm then holds
    position (the bridge's applied log)."""
    import signal
    from ros_helpers import domain_id, Proc
    log = tmp_path / "applied.npz"
    bridge = Proc("sim_bridge", "-p", "profile:=franka_ros2", "-p", "mode:=lockstep",
                  "-p", "effort_controller_active:=true", "-p", f"applied_log:={log}",
                  "-p", "wait_for_subscribers:=2", "-p", "lockstep_timeout_s:=0.5",
                  "-p", "image_encoding:=mono8", log_path=tmp_path / "bridge.log")
    guard = Proc("guard", "-p", "time_source:=robot", log_path=tmp_path / "guard.log")
    cmd_log = open(tmp_path / "commander.log", "w")
    commander = subprocess.Popen([sys.executable, "-c", COMMANDER, fault], stdout=cmd_log,
                                 stderr=subprocess.STDOUT, start_new_session=True,
                                 env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id())))
    try:
        from rosgraph_msgs.msg import Clock
        clock = []
        ros_node.create_subscription(Clock, "/clock", lambda m: clock.append(
            m.clock.sec + 1e-9 * m.clock.nanosec), 10)
        assert ros_node.spin(lambda: clock and clock[-1] > 0.5, 600.0), \
            bridge.output() + guard.output()
        if fault == "sigkill":
            os.killpg(commander.pid, signal.SIGKILL)
        assert guard.wait_for("deactivated via stand-in", 60.0), guard.output()
        t_trip = clock[-1]
        assert ros_node.spin(lambda: clock[-1] > t_trip + 1.0, 60.0), bridge.output()
    finally:
        if commander.poll() is None:
            os.killpg(commander.pid, signal.SIGKILL)
        commander.wait(timeout=10)
        cmd_log.close()
        assert guard.stop() == 0
        assert bridge.stop() == 0
    trips = [ln for ln in guard.output().splitlines() if "guard:" in ln and "deactivated" in ln]
    assert len(trips) == 1, guard.output()                   # one line per event
    assert ("no command for" if fault == "sigkill" else "stepped 5.000 N m") in trips[0]
    a = np.load(log)
    t, fresh, active = a["t"], a["fresh"], a["active"]
    events = [e for e in __import__("json").loads(str(a["events"]))
              if e[1] == "deactivated"]
    assert len(events) == 1, events
    t_deact = events[0][0]
    t_last = t[np.where(fresh & active)[0][-1]]
    if fault == "sigkill":
        reaction_ms = (t_deact - t_last) * 1e3
        print(f"\nguard reaction {reaction_ms:.1f} ms of robot time after the last command")
        assert 50.0 <= reaction_ms <= 100.0, reaction_ms
    assert np.all(np.abs(a["effort"]) <= np.array(TAU_MAX) + 1e-9)   # every command
    after = t > t_deact + 0.5
    cam = a["camera"][after]
    assert after.sum() > 200 and np.ptp(cam, axis=0).max() < 1e-4    # holds position


# -- the first-run sequence through the FR3 pipeline (what run_robot.sh runs) ---------------

def test_first_run_sequence_activates_arms_and_ends_in_a_hold(ros_node, tmp_path):
    """controller_node disarmed, effort_controller inactive, guard_node on robot time; the
    sequence (clhbvs_ros.nodes.sequencer) activates, arms and, at 1.5 s of sim time (its
    Ctrl-C), disarms and deactivates: exit 0, every transition one line; over every command
    the arm applied no step above 1 N m per ms, no torque at activation, and the arm holds
    position after the deactivation."""
    import json
    from ros_helpers import domain_id, Proc
    from test_fr3 import _fr3_pipeline
    from clhbvs_ros.safety import figures, load_events
    log = tmp_path / "applied.npz"
    procs = _fr3_pipeline(tmp_path, bridge_args=("-p", f"applied_log:={log}",
                                                 "-p", "effort_controller_active:=false",
                                                 "-p", "lockstep_timeout_s:=10.0"),
                          controller_args=("-p", "auto_arm:=false", "-p", "torque_scale:=0.3"))
    procs.append(Proc("guard", "-p", "time_source:=robot", log_path=tmp_path / "guard.log"))
    events = tmp_path / "sequence.jsonl"
    seq = subprocess.run([sys.executable, "-m", "clhbvs_ros.nodes.sequencer", "--wait", "300",
                          "--events", str(events), "--stop-at-sim-time", "1.5"],
                         capture_output=True, text=True, timeout=900,
                         env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id())))
    try:
        out = seq.stdout + seq.stderr
        assert seq.returncode == 0, out + "\n".join(p.output()[-1500:] for p in procs)
        from rosgraph_msgs.msg import Clock
        clock = []
        ros_node.create_subscription(Clock, "/clock", lambda m: clock.append(
            m.clock.sec + 1e-9 * m.clock.nanosec), 10)
        assert ros_node.spin(lambda: clock and clock[-1] > 2.8, 900.0), procs[0].output()
    finally:
        for p in procs:
            p.stop()
    lines = [ln for ln in seq.stdout.splitlines() if ln.startswith("run_sequence:")]
    names = [ln.split(": ", 2)[1].split(", ")[-1] for ln in lines]
    assert [n for n in names if n in ("ready", "activated", "armed", "stop", "disarmed",
                                      "deactivated")] == \
        ["ready", "activated", "armed", "stop", "disarmed", "deactivated"], lines
    f = figures(np.load(log), load_events(events))
    print("\n" + json.dumps({k: v for k, v in f.items() if k != "controller_manager_events"}))
    assert f["max_step_Nm_per_ms"] <= 1.0 and f["torque_at_activation_Nm"] < 0.1, f
    # stopped at 1.5 s, still servoing at speed: the hold brakes it within millimetres
    # (demo_sim.sh --first-run --duration 15 stops a converged arm: 0.008 mm)
    assert f["arm_motion_after_stop_mm"] < 5.0, f
    a = np.load(log)
    assert np.all(np.abs(a["effort"]) <= np.array(TAU_MAX) * 0.3 + 1e-9)   # torque_scale
    t_deact = [t for t, what in json.loads(str(a["events"])) if what == "deactivated"][0]
    after = a["t"] > t_deact + 0.2
    assert after.sum() > 100 and not a["active"][after].any()
    # the stiff position hold caught a moving arm: it settles within a fraction of a mm
    assert np.ptp(a["camera"][after], axis=0).max() < 5e-4, "no hold after deactivation"


# -- the sequence against a controller that has not received its first measurement yet -----

FAKE_CONTROLLER = r"""
import sys, rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PolygonStamped
from std_msgs.msg import String
from std_srvs.srv import Trigger
refusals, reason = int(sys.argv[1]), sys.argv[2]
rclpy.init()
node = Node("controller_node")
latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
state = node.create_publisher(String, "~/state", latched)
state.publish(String(data="disarmed: arm with /controller_node/arm"))
points = node.create_publisher(PolygonStamped, "/homography/points", 10)
node.create_timer(0.01, lambda: points.publish(PolygonStamped()))
calls = [0]
def arm(req, res):
    calls[0] += 1
    res.success = calls[0] > refusals
    res.message = "armed" if res.success else f"cannot arm: {reason}"   # core.arming
    print(f"arm call {calls[0]}: {res.message}", flush=True)
    if res.success:
        state.publish(String(data="armed"))
    return res
def disarm(req, res):
    res.success, res.message = True, "disarming"
    state.publish(String(data="disarmed: arm with /controller_node/arm"))
    return res
def switch(req, res):
    res.success, res.message = True, ""
    return res
node.create_service(Trigger, "~/arm", arm)
node.create_service(Trigger, "~/disarm", disarm)
for verb in ("activate", "deactivate"):
    node.create_service(Trigger, f"/controller_manager/effort_controller/{verb}", switch)
try:
    rclpy.spin(node)
except Exception:
    pass
"""


@pytest.mark.parametrize("refusals,reason,code", [
    (3, "no measurement yet (the tag is not seen)", 0),
    (1, "no joint state yet", 0),
    (1, "invalid CameraInfo: K[0] (fx) = 0.0 is not positive", 1)])
def test_sequence_retries_an_arm_refused_until_the_controller_has_its_inputs(
        tmp_path, refusals, reason, code):
    """The sequence sees a measurement on homography/points before controller_node has
    received its own (two subscribers, served apart): controller_node refuses to arm with
    "no measurement yet". The sequence retries such a refusal (and "no joint state yet")
    and arms; a refusal that does not pass on its own (an invalid CameraInfo) ends the
    sequence at once with that reason and effort_controller deactivated."""
    import signal
    import time
    from ros_helpers import domain_id
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()), PYTHONUNBUFFERED="1")
    fake = subprocess.Popen([sys.executable, "-c", FAKE_CONTROLLER, str(refusals), reason],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)
    seq = subprocess.Popen([sys.executable, "-m", "clhbvs_ros.nodes.sequencer", "--wait",
                            "60"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True, env=env, start_new_session=True)
    try:
        lines = []
        end = time.monotonic() + 120
        while time.monotonic() < end:             # until armed or ended
            line = seq.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "armed: servoing" in line:
                seq.send_signal(signal.SIGINT)    # the user's Ctrl-C
        assert seq.wait(timeout=60) == code, "".join(lines)
    finally:
        for p in (seq, fake):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    out = "".join(lines)
    events = [ln.split(": ", 2)[1] for ln in lines if ln.startswith("run_sequence:")]
    if code == 0:
        assert events == ["waiting", "ready", "activated", "arming", "armed", "stop",
                          "disarming", "disarmed", "deactivated"], out
    else:
        assert f"refused: cannot arm: {reason}" in out, out
        assert events[-2:] == ["error", "deactivated"], out
        assert "armed" not in events, out
