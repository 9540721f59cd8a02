"""The FR3 model (clhbvs_ros/models/fr3.xml) against franka_description's published numbers.

Numbers: franka_description 1.0.1 (commit 566ba44), robots/fr3/{kinematics,inertials,
joint_limits}.yaml and end_effectors/franka_hand/inertials.yaml.
"""

import mujoco
import numpy as np
import pytest

from clhbvs_ros.core.robot_model import RobotModel, TAU_MAX, resolve_model_path
from clhbvs_ros.core.scenario import load_scenario
from clhbvs_ros.lib.paths import config_path

FR3_LOWER = [-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159]
FR3_UPPER = [2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159]
FR3_LINK_MASS = [2.9274653454, 2.9355370338, 2.2449013699, 2.6155955791, 2.3271207594,
                 1.8170376524, 0.6271432862]             # link1..link7 [kg]
HAND_MASS = 0.6544 + 2 * 0.0291                          # hand + two fingers [kg]


def test_fr3_is_named_like_franka_ros2_and_has_the_fr3_limits():
    path = resolve_model_path("fr3")
    m = mujoco.MjModel.from_xml_path(path)
    names = [m.joint(i).name for i in range(m.njnt)]
    assert names == [f"fr3_joint{i}" for i in range(1, 8)]
    assert np.allclose(m.jnt_range[:, 0], FR3_LOWER) and np.allclose(m.jnt_range[:, 1], FR3_UPPER)
    assert np.allclose(m.actuator_ctrlrange[:, 1], TAU_MAX)
    assert np.allclose([m.body(f"fr3_link{i}").mass[0] for i in range(1, 8)], FR3_LINK_MASS)
    hand = sum(m.body(b).mass[0] for b in ("fr3_hand", "fr3_leftfinger", "fr3_rightfinger"))
    assert abs(hand - HAND_MASS) < 1e-12
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0)
    # the FR3's masses are not the Panda's (Gaz et al.): link7 0.627 vs 0.736 kg
    panda = mujoco.MjModel.from_xml_path(resolve_model_path("panda"))
    assert abs(panda.body("panda_link7").mass[0] - m.body("fr3_link7").mass[0]) > 0.1


def test_fr3_kinematics_equal_the_pandas_and_pinocchio_matches_mujoco():
    """kinematics.yaml of fr3 equals fer's: the flange pose is the Panda model's to 1e-12."""
    path = resolve_model_path("fr3")
    fr3, panda = RobotModel(path, "fr3_link8"), RobotModel(None, "panda_link8")
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    bid = m.body("fr3_link8").id
    rng = np.random.default_rng(1)
    for _ in range(30):
        q = rng.uniform(fr3.q_min, fr3.q_max)
        (R1, t1), (R2, t2) = fr3.ee_pose(q), panda.ee_pose(q)
        assert np.abs(R1 - R2).max() < 1e-12 and np.abs(t1 - t2).max() < 1e-12
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        kin = fr3.kinematics(q)
        assert np.abs(kin.b_t_e - d.xpos[bid]).max() < 1e-9
        assert np.abs(kin.g - d.qfrc_bias).max() < 1e-9
        M = np.zeros((7, 7))
        mujoco.mj_fullM(m, d, M)
        assert np.abs(fr3.mass_matrix(q) - M).max() < 1e-9
        # the dynamics differ from the Panda's (other link masses)
    assert np.abs(fr3.gravity(q) - panda.gravity(q)).max() > 0.1


def test_fr3_scenario_names_the_package_model_and_stays_inside_the_fr3_ranges():
    sc = load_scenario(config_path("scenarios", "fr3.yaml"))
    assert sc.model_path == resolve_model_path("fr3") and sc.ee_frame == "fr3_link8"
    robot = RobotModel(sc.model_path, sc.ee_frame)
    for q in [sc.q0, *sc.references.values()]:
        assert np.all(q > robot.q_min) and np.all(q < robot.q_max)


# -- sim_bridge's franka_ros2 profile, over ROS --------------------------------------------

def _stamp(m):
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


def test_franka_ros2_profile_topics_rates_stamps_names_in_a_namespace(ros_node, tmp_path):
    """franka/joint_states at 1 kHz, joint_states at 30 Hz (previous tick, own stamp),
    RealSense topic names, fr3_ names; everything moves with the node's namespace."""
    from sensor_msgs.msg import CameraInfo, Image, JointState
    from ros_helpers import Proc
    bridge = Proc("sim_bridge", "-r", "__ns:=/arm", "-p", "profile:=franka_ros2",
                  "-p", "mode:=realtime", log_path=tmp_path / "bridge.log")
    try:
        fast, slow, img, info = [], [], [], []
        ros_node.create_subscription(JointState, "/arm/franka/joint_states", fast.append, 1000)
        ros_node.create_subscription(JointState, "/arm/joint_states", slow.append, 100)
        ros_node.create_subscription(Image, "/arm/camera/camera/color/image_raw", img.append, 5)
        ros_node.create_subscription(CameraInfo, "/arm/camera/camera/color/camera_info",
                                     info.append, 5)

        def tick_pairs():     # 30 Hz states with the 1 kHz states of their tick and the one before
            by_t = {round(_stamp(m), 6): m for m in fast}
            found = [(m, by_t.get(round(_stamp(m) - 1e-3, 6)), by_t.get(round(_stamp(m), 6)))
                     for m in slow]
            return [pr for pr in found if pr[1] is not None and pr[2] is not None]
        # wait on the data the checks need (on a loaded machine the 1 kHz subscription can
        # match later than the 30 Hz one)
        assert ros_node.spin(lambda: len(slow) > 8 and len(info) > 3 and img and
                             len(fast) > 200 and len(tick_pairs()) >= 3, 120.0), bridge.output()
        assert list(fast[-1].name) == [f"fr3_joint{i}" for i in range(1, 8)]
        assert list(slow[-1].name) == [f"fr3_joint{i}" for i in range(1, 8)]
        t_fast = np.array([_stamp(m) for m in fast])
        # on the 1 ms grid, increasing, at 1 kHz: a run of 100 consecutive ticks (a loaded
        # machine may drop samples between the bridge and this subscriber, not reorder them)
        d = np.diff(t_fast)
        assert np.allclose(t_fast * 1e3, np.round(t_fast * 1e3), atol=1e-4) and np.all(d > 0)
        ticks = np.isclose(d, 1e-3, atol=1e-7)
        longest = max(len(r) for r in "".join("1" if k else "0" for k in ticks).split("0"))
        assert longest >= 100, longest
        t_slow = np.array([_stamp(m) for m in slow])
        assert np.allclose(np.diff(t_slow[1:]), 0.033, atol=1e-7)       # 30 Hz (33 ticks)
        pairs = tick_pairs()
        assert len(pairs) >= 3, (len(slow), len(fast), t_slow[:3], t_fast[:3])
        for m, prev, same in pairs:              # the data is a tick older than the stamp
            assert list(m.position) == list(prev.position)
        assert img[-1].header.frame_id == "camera_color_optical_frame"
        assert img[-1].encoding == "rgb8"
        assert _stamp(img[-1]) in {_stamp(i) for i in info}                # same stamps
    finally:
        assert bridge.stop() == 0


def test_franka_ros2_profile_forward_controller_semantics(ros_node, tmp_path):
    """Last command held with no timeout; NaN dropped; a wrong length deactivates the
    controller (the arm holds) until /sim/activate_controller."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    from ros_helpers import Proc
    bridge = Proc("sim_bridge", "-p", "profile:=franka_ros2", "-p", "mode:=realtime",
                  "-p", "effort_controller_active:=true", log_path=tmp_path / "bridge.log")
    try:
        got = []
        # the 30 Hz republish: a Python test node keeps up with it (1 kHz would lag)
        ros_node.create_subscription(JointState, "/joint_states", got.append, 100)
        pub = ros_node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
        assert ros_node.spin(lambda: len(got) > 10 and pub.get_subscription_count() > 0,
                             30.0), bridge.output()

        def speed_after(wall_s):
            ros_node.spin(lambda: False, wall_s)
            return got[-1].velocity[0]
        pub.publish(Float64MultiArray(data=[0.5, 0, 0, 0, 0, 0, 0]))
        assert ros_node.spin(lambda: got[-1].velocity[0] > 1e-3, 10.0)
        v1 = speed_after(0.3)
        # well past the basic profile's 50 ms hold: still accelerating, the command is held
        # (waits on the 30 Hz stream, which a loaded machine delivers late)
        assert ros_node.spin(lambda: got[-1].velocity[0] > v1 + 0.02, 5.0), v1
        v2 = got[-1].velocity[0]
        pub.publish(Float64MultiArray(data=[float("nan")] + [0.0] * 6))
        # NaN dropped: the 0.5 N m stay applied
        assert ros_node.spin(lambda: got[-1].velocity[0] > v2 + 0.02, 5.0), v2
        assert bridge.wait_for("command with NaN/inf dropped", 5.0)
        pub.publish(Float64MultiArray(data=[0.0] * 6))
        assert bridge.wait_for("effort controller is deactivated", 5.0), bridge.output()
        speed_after(1.0)
        assert abs(got[-1].velocity[0]) < 0.02   # deactivated: the arm holds (damped)
        pub.publish(Float64MultiArray(data=[0.5, 0, 0, 0, 0, 0, 0]))
        v4 = speed_after(0.3)
        assert abs(v4) < 0.02                    # inactive: commands are not applied
        client = ros_node.create_client(Trigger, "/sim/activate_controller")
        assert client.wait_for_service(timeout_sec=10.0)
        fut = client.call_async(Trigger.Request())
        assert ros_node.spin(fut.done, 10.0) and fut.result().success
        pub.publish(Float64MultiArray(data=[0.5, 0, 0, 0, 0, 0, 0]))
        assert ros_node.spin(lambda: got[-1].velocity[0] > v4 + 0.02, 5.0), v4   # active
    finally:
        assert bridge.stop() == 0


@pytest.mark.parametrize("ns", ["", "arm"])
def test_run_robot_dry_run_publishes_torques_without_commanding(ros_node, tmp_path, ns):
    """run_robot.sh --dry-run against the bridge's franka_ros2 profile (realtime, like a
    robot): torques on /clhbvs/dry_run/commands, nothing on /effort_controller/commands,
    the arm does not move; Ctrl-C stops it with exit 0 and a bag. With --namespace NS
    against a bridge in /NS (franka.launch.py namespace:=NS) every topic is under /NS."""
    import os
    import signal
    import subprocess
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from conftest import ROOT
    from ros_helpers import domain_id, Proc
    P = f"/{ns}" if ns else ""
    bridge = Proc("sim_bridge", *(["-r", f"__ns:={P}"] if ns else []),
                  "-p", "profile:=franka_ros2", "-p", "mode:=realtime",
                  log_path=tmp_path / "bridge.log")
    log = open(tmp_path / "run_robot.log", "w")
    run = subprocess.Popen(["bash", os.path.join(ROOT, "scripts", "run_robot.sh"), "--dry-run",
                            "--out", str(tmp_path / "run"), "--wait", "30"]
                           + (["--namespace", ns] if ns else []),
                           stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                           env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id())))
    try:
        dry, live, js = [], [], []
        ros_node.create_subscription(Float64MultiArray, f"{P}/clhbvs/dry_run/commands",
                                     lambda m: dry.append(list(m.data)), 2000)
        ros_node.create_subscription(Float64MultiArray, f"{P}/effort_controller/commands",
                                     lambda m: live.append(list(m.data)), 10)
        ros_node.create_subscription(JointState, f"{P}/joint_states",
                                     lambda m: js.append(list(m.position)), 100)
        servo = lambda: any(np.abs(t).max() > 0.05 for t in dry[-200:])  # noqa: E731
        assert ros_node.spin(lambda: len(dry) > 500 and servo(), 90.0), \
            open(tmp_path / "run_robot.log").read() + bridge.output()
        out = open(tmp_path / "run_robot.log").read()
        assert "ros2 launch franka_bringup franka.launch.py robot_type:=fr3" in out
        assert "ros2 launch realsense2_camera rs_launch.py" in out
        assert "DRY RUN" in out and "load_controller" not in out
        assert live == [] and ros_node.count_publishers(f"{P}/effort_controller/commands") == 0
        tau = np.array(dry)
        assert tau.shape[1] == 7 and np.all(np.isfinite(tau))
        assert np.all(np.abs(tau) <= np.array([87, 87, 87, 87, 12, 12, 12]) + 1e-9)
        q = np.array(js)
        assert np.ptp(q, axis=0).max() < 1e-6        # not commanded: the arm stays put
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
        try:
            code = run.wait(timeout=30)
        except subprocess.TimeoutExpired:      # still stop the bridge; the leak guard reaps
            os.killpg(run.pid, signal.SIGKILL)
            code = run.wait()
        log.close()
        assert bridge.stop() == 0
    assert code == 0, open(tmp_path / "run_robot.log").read()
    assert (tmp_path / "run" / "bag" / "metadata.yaml").is_file()


def test_config_fr3_is_what_configure_fr3_writes(tmp_path):
    """config/fr3/ is the generator's output for config/scenarios/fr3.yaml (one scenario
    configures every node), with franka_ros2's and realsense2_camera's names."""
    import os
    import subprocess
    import yaml
    from conftest import ROOT
    cfg = os.path.join(ROOT, "config", "fr3")
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "configure_fr3.sh"),
                        os.path.join(ROOT, "config", "scenarios", "fr3.yaml"), cfg,
                        str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    for node in ("controller_node", "feature_node", "homography_node", "sim_bridge",
                 "teach_reference"):
        with open(tmp_path / f"{node}.yaml") as f:
            got = yaml.safe_load(f)[node]["ros__parameters"]
        with open(os.path.join(cfg, f"{node}.yaml")) as f:
            shipped = yaml.safe_load(f)[node]["ros__parameters"]
        assert got == shipped, node
    with open(os.path.join(cfg, "controller_node.yaml")) as f:
        c = yaml.safe_load(f)["controller_node"]["ros__parameters"]
    assert c["joint_states_topic"] == "franka/joint_states" and c["joint_prefix"] == "fr3_"
    assert c["camera_info_topic"] == "camera/camera/color/camera_info"
    with open(os.path.join(cfg, "franka_ros2_controllers.yaml")) as f:
        ctl = yaml.safe_load(f)["/**"]
    cm = ctl["controller_manager"]["ros__parameters"]
    assert cm["update_rate"] == 1000
    assert cm["effort_controller"]["type"] == "forward_command_controller/ForwardCommandController"
    assert "joint_state_broadcaster" in cm and "franka_robot_state_broadcaster" in cm
    eff = ctl["effort_controller"]["ros__parameters"]
    assert eff == {"joints": [f"fr3_joint{i}" for i in range(1, 8)], "interface_name": "effort"}


# -- the FR3 pipeline through the franka_ros2 profile ----------------------------------------

def _fr3_pipeline(tmp_path, bridge_args=(), controller_args=()):
    """Bridge (franka_ros2 profile, lockstep) + vision nodes + controller, config/fr3/."""
    import os
    from conftest import ROOT
    from ros_helpers import Proc
    cfg = os.path.join(ROOT, "config", "fr3")
    wait = "wait_for_publishers:=['/homography/points', '/features/corners']"
    # effort_controller active from the start and the controller arming itself (what
    # run_robot.sh's sequence does: test_first_run.py, demo_sim.sh --first-run)
    return [Proc("sim_bridge", "--params-file", os.path.join(cfg, "sim_bridge.yaml"),
                 "-p", wait, "-p", "effort_controller_active:=true", *bridge_args,
                 log_path=tmp_path / "bridge.log"),
            Proc("feature_node", "--params-file", os.path.join(cfg, "feature_node.yaml"),
                 log_path=tmp_path / "features.log"),
            Proc("homography_node", "--params-file", os.path.join(cfg, "homography_node.yaml"),
                 log_path=tmp_path / "homography.log"),
            Proc("controller_node", "--params-file", os.path.join(cfg, "controller_node.yaml"),
                 "-p", "vision_delay_s:=0.01", "-p", "vision_wait_timeout_s:=5.0",
                 "-p", "robot_silence_s:=10.0",    # lockstep pauses the stream by design
                 "-p", "auto_arm:=true", *controller_args, log_path=tmp_path / "controller.log")]


@pytest.mark.parametrize("plant", ["ideal", "realistic"])
def test_sigkilled_controller_leaves_its_last_torque_applied(ros_node, tmp_path, plant):
    """SIGKILL of controller_node while servoing (t = 1 s) in the franka_ros2 profile: the
    bridge, like franka_hardware, goes on applying the last command; what the arm does is
    measured and printed (docs/real_robot.md, "Safety"), in the paper's plant and in the
    realistic one (rotor inertia 0.1 kg m^2, Gaz friction)."""
    import os
    import signal
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    # lockstep_timeout_s above the controller's vision_wait_timeout_s (5 s): while the
    # controller lives, every step waits for its command; after the kill the bridge steps on
    procs = _fr3_pipeline(tmp_path, bridge_args=("-p", "lockstep_timeout_s:=6.0",
                                                 "-p", f"plant:={plant}"))
    bridge, ctl = procs[0], procs[3]
    try:
        js, cmds, cam = [], [], []
        ros_node.create_subscription(JointState, "/joint_states", js.append, 1000)
        ros_node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                     lambda m: cmds.append(np.array(m.data)), 5000)
        ros_node.create_subscription(PoseStamped, "/ground_truth/camera_pose", cam.append, 1000)
        # (and commands seen: this subscription can match after the run reached 1 s)
        assert ros_node.spin(lambda: js and _stamp(js[-1]) >= 1.0 and cmds, 600.0), \
            "\n".join(p.output()[-1500:] for p in procs)
        os.killpg(ctl.p.pid, signal.SIGKILL)
        ctl.p.wait(timeout=10)
        t_kill = _stamp(js[-1])
        n_sent = len(cmds)
        # the commands still on their way: until none has come for 1 s (a loaded machine
        # delivers the last ones late; the held command is the last one published)
        last = {"n": -1, "t": 0.0}

        def quiet():
            import time
            if len(cmds) != last["n"]:
                last["n"], last["t"] = len(cmds), time.monotonic()
            return time.monotonic() - last["t"] > 1.0
        assert ros_node.spin(quiet, 120.0)
        held = cmds[-1]
        assert ros_node.spin(lambda: _stamp(js[-1]) >= t_kill + 2.0, 60.0), bridge.output()
        assert bridge.wait_for("the last command stays applied", 5.0), bridge.output()
        assert "stays applied at t = 0" not in bridge.output()   # waited while it lived
        # every joint state after the kill: applied torque (effort - g(q)) == the held command
        # (effort's g is MuJoCo's at the step's start, 1 ms before q: 0.02 N m while moving)
        assert np.abs(held).max() > 0.1               # servoing: a torque worth holding
        robot = RobotModel(resolve_model_path("fr3"), "fr3_link8")
        after = [m for m in js if _stamp(m) > t_kill + 0.6]
        assert len(after) > 30
        if plant == "ideal":                           # effort = command + g(q) exactly
            applied = np.array([np.array(m.effort) - robot.gravity(np.array(m.position))
                                for m in after])
            assert np.abs(applied - held).max() < 0.02, (held, applied[:3], n_sent, len(cmds))
        q = np.array([m.position for m in js if _stamp(m) >= t_kill])
        dq = np.array([m.velocity for m in js if _stamp(m) >= t_kill])
        t = np.array([_stamp(m) for m in js if _stamp(m) >= t_kill]) - t_kill
        p_cam = np.array([[c.pose.position.x, c.pose.position.y, c.pose.position.z]
                          for c in cam if _stamp(c) >= t_kill])
        hit = (q <= robot.q_min + 1e-3) | (q >= robot.q_max - 1e-3)
        at_limit = [(i + 1, round(float(t[np.argmax(hit[:, i])]), 3))
                    for i in range(7) if hit[:, i].any()]
        i1 = int(np.argmin(np.abs(t - 1.0)))
        print(f"\n{plant} plant: SIGKILL at t = {t_kill:.3f} s; held torque "
              f"{np.round(held, 3).tolist()} N m; "
              f"after 1 s: joints moved {np.round(q[i1] - q[0], 3).tolist()} rad, "
              f"|dq| max {np.abs(dq[:i1 + 1]).max():.3f} rad/s, camera moved "
              f"{np.linalg.norm(p_cam[min(30, len(p_cam) - 1)] - p_cam[0]) * 1000:.1f} mm; "
              f"after 2 s: |dq| max {np.abs(dq).max():.3f} rad/s, joints at a limit (joint, "
              f"s after the kill): {at_limit}")
    finally:
        codes = [p.stop() for p in (procs[0], procs[1], procs[2])]
        ctl.stop()
    assert codes == [0, 0, 0]
