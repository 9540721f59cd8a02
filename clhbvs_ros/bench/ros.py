"""ROS benchmarks: controller latency at 1 kHz, vision pipeline latency; figures printed.

Usage (environment of .venv/env.sh): ``python -m clhbvs_ros.bench.ros [--seconds S]``, or
``--in-process N``: N joint-state callbacks of controller_node timed in one process.

* joint_state -> command round trip of controller_node (another process) at 1 kHz real
  time, with fresh measurements (it servos), p50/p99 and the share of cycles over 1 ms and
  2 ms; its callback-to-publish time per tick (p50/p99, from /clhbvs/scalars); the same
  round trip through a bare rclpy echo node with the default and with the EventsExecutor
  (the peers: what rclpy itself costs);
* image -> /homography/transform latency across processes (sim_bridge realtime +
  feature_node + homography_node), p50/p99, with and without the shared-memory profile.
"""

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from clhbvs_ros.lib.procs import stop_process

# <repository>/install/clhbvs_ros/lib/clhbvs_ros (this file is <repository>/clhbvs_ros/bench/)
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
_LIB = os.path.join(_ROOT, "install", "clhbvs_ros", "lib", "clhbvs_ros")
_ECHO_TEMPLATE = """
import rclpy, signal
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
rclpy.init()
n = Node('echo')
pub = n.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
out = Float64MultiArray()
def cb(m):
    out.data = [0.0] * 7
    pub.publish(out)
n.create_subscription(JointState, '/joint_states', cb, 10)
ex = {executor}()
ex.add_node(n)
signal.signal(signal.SIGINT, lambda *a: rclpy.try_shutdown())
while rclpy.ok():
    ex.spin_once(timeout_sec=0.1)
"""
#: The peer: a bare rclpy echo node with rclpy's default executor ...
_ECHO = _ECHO_TEMPLATE.format(executor="SingleThreadedExecutor")
#: ... and with the EventsExecutor (the controller's default).
_ECHO_EVENTS = _ECHO_TEMPLATE.format(executor="EventsExecutor")


def _config(name):
    from clhbvs_ros.lib.paths import config_path
    return config_path(name)


def _measurement_messages(stamp, ref):
    """CameraInfo, R_tilde = I and the reference's pixels + 3 px at ``stamp``: it servos."""
    from geometry_msgs.msg import Point32, PolygonStamped, TransformStamped
    from sensor_msgs.msg import CameraInfo
    info = CameraInfo()
    info.header.stamp = stamp
    info.width, info.height = 640, 480
    info.k = [612.0, 0.0, 322.0, 0.0, 612.0, 234.0, 0.0, 0.0, 1.0]
    tf = TransformStamped()
    tf.header.stamp = stamp
    tf.child_frame_id = ref.name
    tf.transform.rotation.w = 1.0
    pts = PolygonStamped()
    pts.header.stamp = stamp
    pts.polygon.points = [Point32(x=float(u + 3.0), y=float(v), z=1.01) for u, v in ref.pixels]
    return info, tf, pts


def round_trip(cmd, seconds, measure_ticks=False):
    """Publish /joint_states at 1 kHz to the process ``cmd``; time each command's arrival."""
    import rclpy
    from geometry_msgs.msg import PolygonStamped, TransformStamped
    from rclpy.node import Node
    from sensor_msgs.msg import CameraInfo, JointState
    from std_msgs.msg import Float64MultiArray
    from clhbvs_ros.nodes.stamps import seconds_stamp
    from clhbvs_ros.vision.reference import load_reference
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = Node("bench_round_trip")
    state = {"sent": None, "got": None}
    lat, ticks, missed = [], [], [0]
    js_pub = node.create_publisher(JointState, "/joint_states", 10)
    info_pub = node.create_publisher(CameraInfo, "/camera/color/camera_info", 10)
    tf_pub = node.create_publisher(TransformStamped, "/homography/transform", 10)
    pts_pub = node.create_publisher(PolygonStamped, "/homography/points", 10)

    def on_cmd(msg):
        if state["sent"] is not None and state["got"] is None:
            state["got"] = time.perf_counter()

    def on_scalars(msg):
        d = dict(zip(msg.name, msg.position))
        if "tick_us" in d:
            ticks.append(d["tick_us"])
    node.create_subscription(Float64MultiArray, "/effort_controller/commands", on_cmd, 10)
    node.create_subscription(JointState, "/clhbvs/scalars", on_scalars, 10)
    ref = load_reference(_config("reference_pose_1.yaml"))
    msg = JointState()
    msg.name = [f"panda_joint{i}" for i in range(1, 8)]
    msg.position = [0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047]
    msg.velocity = [0.0] * 7
    try:
        end = time.monotonic() + 30
        while js_pub.get_subscription_count() == 0 and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(1.0)
        t_sim = 0.0
        start = time.perf_counter()
        n = int(seconds * 1000)
        for k in range(n):
            target = max(start + k * 1e-3, time.perf_counter())   # an overrun shifts on
            while True:                        # wait (not spin hot) until the next period
                left = target - time.perf_counter()
                if left <= 0:
                    break
                rclpy.spin_once(node, timeout_sec=left)
            t_sim += 1e-3
            stamp = seconds_stamp(t_sim)
            if k % 33 == 0:                    # a fresh 30 Hz measurement: it servos
                info, tf, pts = _measurement_messages(stamp, ref)
                info_pub.publish(info)
                tf_pub.publish(tf)
                pts_pub.publish(pts)
            msg.header.stamp = stamp
            # ping-pong: the command for this state (or 5 ms) before the next period
            state["got"] = None
            state["sent"] = time.perf_counter()
            js_pub.publish(msg)
            deadline = state["sent"] + 0.005
            while state["got"] is None and time.perf_counter() < deadline:
                rclpy.spin_once(node, timeout_sec=max(0.0, deadline - time.perf_counter()))
            if state["got"] is None:
                missed[0] += 1
            else:
                lat.append(state["got"] - state["sent"])
            state["sent"] = None
            rclpy.spin_once(node, timeout_sec=0.0)     # late replies, scalars
    finally:
        stop_process(proc)
        node.destroy_node()
        rclpy.shutdown()
    return np.array(lat) * 1e3, missed[0], np.array(ticks)


def node_tick(n=5000):
    """controller_node's joint-state callback in this process, no transport: times [us].

    The node of config/controller_node.yaml (latency compensation on) gets serialized joint
    states 1 ms apart and, every 33rd, a fresh CameraInfo and measurement (it servos); each
    on_joint_state call is timed (parse, runtime tick, law, limits, publish of the
    serialized command, the diagnostics of every 10th tick). Also ``(tick_us)``, the node's
    own callback-to-publish-call figure. Needs rclpy initialised by the caller.
    """
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from clhbvs_ros.nodes.stamps import seconds_stamp
    from clhbvs_ros.nodes.controller_node import ControllerNode
    from clhbvs_ros.vision.reference import load_reference
    node = ControllerNode()
    ref = load_reference(_config("reference_pose_1.yaml"))
    q0 = np.array([0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047])
    msg = JointState()
    msg.name = [f"panda_joint{i}" for i in range(1, 8)]
    raws = []
    for k in range(n):
        msg.header.stamp = seconds_stamp((k + 1) * 1e-3)
        msg.position = (q0 + 0.01 * np.sin(k * 1e-3 + np.arange(7))).tolist()
        msg.velocity = (0.01 * np.cos(k * 1e-3 + np.arange(7))).tolist()
        raws.append(serialize_message(msg))
    times = []
    try:
        for k in range(n):
            if k % 33 == 0:
                stamp = seconds_stamp((k + 1) * 1e-3)
                info, tf, pts = _measurement_messages(stamp, ref)
                node.on_info(info)
                node.on_transform(tf)
                node.on_points(pts)
            t0 = time.perf_counter()
            node.on_joint_state(raws[k])
            times.append((time.perf_counter() - t0) * 1e6)
        if not node.rt.servoing:
            raise RuntimeError(f"the node does not servo: {node.rt.hold_reason}")
        return np.array(times[n // 10:]), np.array(node.tick_us[n // 10:])
    finally:
        node.destroy_node()


def vision_latency(seconds, shm):
    """Image stamp -> homography publish latency [ms] across processes."""
    import rclpy
    from geometry_msgs.msg import TransformStamped
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    env = dict(os.environ)
    if not shm:
        env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    procs = [subprocess.Popen([os.path.join(_LIB, exe), "--ros-args", *args], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for exe, args in (("sim_bridge", ["-p", "mode:=realtime", "-p",
                                               "initial_pose:=pose1"]),
                               ("feature_node", ["--params-file", _config("feature_node.yaml")]),
                               ("homography_node", ["--params-file",
                                                    _config("homography_node.yaml")]))]
    if not shm:
        os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    rclpy.init()
    node = Node("bench_vision")
    img_t, tf_t = {}, {}

    def key(m):
        return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    node.create_subscription(Image, "/camera/color/image_raw",
                             lambda m: img_t.setdefault(key(m), time.perf_counter()), 5)
    node.create_subscription(TransformStamped, "/homography/transform",
                             lambda m: tf_t.setdefault(key(m), time.perf_counter()), 10)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds + 3:
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        for p in procs:
            stop_process(p)
        node.destroy_node()
        rclpy.shutdown()
    common = sorted(set(img_t) & set(tf_t))[30:]          # skip start-up
    return np.array([(tf_t[k] - img_t[k]) * 1e3 for k in common])


def _pct(a, q):
    return float(np.percentile(a, q)) if len(a) else float("nan")


def main(argv=None):
    """Run and print."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.ros")
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the 1 kHz runs")
    ap.add_argument("--vision-seconds", type=float, default=10.0,
                    help="length of the vision runs (0: none)")
    ap.add_argument("--in-process", type=int, default=0, metavar="N",
                    help="only time N joint-state callbacks of controller_node in this "
                         "process (no transport)")
    args = ap.parse_args(argv)
    if args.in_process:
        import rclpy
        # every topic under /bench_in_process: nothing reaches a live graph on this domain
        ns = "/bench_in_process"
        rclpy.init(args=["bench", "--ros-args", "--params-file", _config("controller_node.yaml"),
                         "-p", "switch_period_s:=0.0", "-r", f"__ns:={ns}",
                         "-p", f"commands_topic:={ns}/commands",
                         "-p", f"reference_topic:={ns}/reference",
                         "-p", f"joint_states_topic:={ns}/joint_states",
                         "-p", f"camera_info_topic:={ns}/camera_info",
                         "-p", f"transform_topic:={ns}/transform",
                         "-p", f"points_topic:={ns}/points",
                         *(x for t in ("corners", "plane_normal", "plane_offset")
                           for x in ("-r", f"/clhbvs/scene/{t}:={ns}/scene/{t}"))])
        try:
            t, tick = node_tick(args.in_process)
        finally:
            rclpy.try_shutdown()
        print(f"controller_node joint-state callback in one process, no transport, "
              f"{t.size} calls: p50 {_pct(t, 50):.1f} us, p99 {_pct(t, 99):.1f} us, mean "
              f"{t.mean():.1f} us (tick_us p50 {_pct(tick, 50):.1f} us); load average "
              f"{os.getloadavg()[0]:.1f} (2 cores)")
        return 0
    ctl = [os.path.join(_LIB, "controller_node"), "--ros-args", "--params-file",
           _config("controller_node.yaml"), "-p", "switch_period_s:=0.0"]
    lat, missed, ticks = round_trip(ctl, args.seconds)
    peer, peer_missed, _ = round_trip([sys.executable, "-c", _ECHO], args.seconds)
    ev, ev_missed, _ = round_trip([sys.executable, "-c", _ECHO_EVENTS], args.seconds)
    print(f"load average {os.getloadavg()[0]:.1f} (2 cores)")
    print(f"controller_node joint_state->command at 1 kHz for {args.seconds:.0f} s: p50 "
          f"{_pct(lat, 50):.3f} ms, p99 {_pct(lat, 99):.3f} ms, > 1 ms "
          f"{100 * np.mean(lat > 1):.2f} %, > 2 ms {100 * np.mean(lat > 2):.3f} %, missed "
          f"{missed}   [goals: p50 <= the EventsExecutor echo's, p99 <= 1 ms]")
    print(f"controller_node callback to command publish call: p50 {_pct(ticks, 50):.0f} us, "
          f"p99 {_pct(ticks, 99):.0f} us (every 10th tick, from /clhbvs/scalars)   [goal p50 "
          f"<= 60 us]")
    print(f"peer: bare rclpy echo node (SingleThreadedExecutor), same harness: p50 "
          f"{_pct(peer, 50):.3f} ms, p99 {_pct(peer, 99):.3f} ms, missed {peer_missed}")
    print(f"peer: the same echo with the EventsExecutor (the controller's): p50 "
          f"{_pct(ev, 50):.3f} ms, p99 {_pct(ev, 99):.3f} ms, missed {ev_missed}; "
          f"controller/peer p50 ratio {_pct(lat, 50) / _pct(ev, 50):.2f}")
    for shm in (True, False) if args.vision_seconds > 0 else ():
        v = vision_latency(args.vision_seconds, shm)
        kind = "shared-memory profile" if shm else "default Fast DDS"
        print(f"image -> homography across processes ({kind}): p50 {_pct(v, 50):.1f} ms, "
              f"p99 {_pct(v, 99):.1f} ms over {v.size} frames   [goal p50 <= 5 ms with the "
              f"profile]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
