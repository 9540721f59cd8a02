"""``calibrate_hand_eye --live``: the views from the live topics while the user guides the arm.

A thin rclpy wrapper around :class:`clhbvs_ros.core.view_collector.ViewCollector`, which
decides (on the messages' stamps) when a view is taken. Subscribes to the joint states and
feature_node's corners, prints one line per view taken or pose refused and a progress line
when what it waits for changes, and returns the views on ``--views`` views, SIGINT or
SIGTERM; :mod:`clhbvs_ros.calibrate_hand_eye` solves them as it does a bag's.
"""

import signal
import sys
import time

import numpy as np

from clhbvs_ros.core.view_collector import skipped_line, taken_line, ViewCollector

#: at most one progress line per this many seconds of wall time while nothing changes
PROGRESS_PERIOD_S = 5.0


def _stamp(header):
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def collect(robot, names, n_views, namespace="", joint_states_topic="joint_states",
            features_topic="features/corners", still_speed=0.01, still_s=0.5,
            min_rotation_deg=5.0, out=None, board=False):
    """Collect views from the live topics; return (views, collector).

    ``out(line)`` prints a line (default: stdout, flushed). Topic names resolve in
    ``namespace`` like the nodes' (a relative name goes under it).
    """
    import rclpy
    from geometry_msgs.msg import PolygonStamped
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    def say(line):
        if out is not None:
            out(line)
        else:
            print(line, flush=True)

    col = ViewCollector(robot.ee_pose, n_views, still_speed, still_s, min_rotation_deg,
                        board=board)
    stop = {"signal": None}

    def on_signal(signum, frame):
        stop["signal"] = signum
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node("calibrate_hand_eye", namespace=namespace or "", context=ctx)
    order = {}

    def qos(depth):
        return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST)

    def report(events):
        for ev in events:
            say(taken_line(ev, n_views) if hasattr(ev, "index")
                else skipped_line(ev, min_rotation_deg))

    def on_js(msg):
        key = tuple(msg.name)
        idx = order.get(key)
        if idx is None:
            idx = order[key] = [key.index(n) for n in names] if set(names) <= set(key) \
                else False
            if idx is False and len(order) == 1:
                say(f"joint states on {sub_js.topic_name} are named {list(key)[:2]}...: "
                    f"expected {names[0]}..{names[-1]} (--joint-prefix)")
        if not idx:
            return
        pos = msg.position
        q = [pos[i] for i in idx]
        dq = [msg.velocity[i] for i in idx] if len(msg.velocity) == len(key) else None
        report(col.joint_state(_stamp(msg.header), q, dq))

    def on_corners(msg):
        pts = msg.polygon.points
        if board:                        # every seen point, its id in z (feature_node)
            pix = [[p.x, p.y, p.z] for p in pts] or None
        else:
            pix = [[p.x, p.y] for p in pts] if len(pts) == 4 else None
        report(col.corners(_stamp(msg.header), pix))

    sub_js = node.create_subscription(JointState, joint_states_topic, on_js, qos(1000))
    sub_f = node.create_subscription(PolygonStamped, features_topic, on_corners, qos(100))
    say(f"calibrate_hand_eye --live: taking {n_views} views from {sub_js.topic_name} and "
        f"{sub_f.topic_name}: guide the arm to a pose with the tag in sight and hold it "
        f"still ({still_s:g} s below {still_speed:g} rad/s); Ctrl-C solves with the views "
        f"taken")
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    said = (None, 0.0)
    try:
        while not col.done and stop["signal"] is None and rclpy.ok(context=ctx):
            ex.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if col.status_kind != said[0] or now - said[1] > PROGRESS_PERIOD_S:
                said = (col.status_kind, now)
                say(f"progress: {len(col.views)}/{n_views} views; {col.status}")
    finally:
        ex.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for s, h in old.items():
            signal.signal(s, h)
    if stop["signal"] is not None:
        say(f"stopped ({signal.Signals(stop['signal']).name}) with {len(col.views)} of "
            f"{n_views} views")
    if col.dropped:
        say(f"{col.dropped} frames had no joint state at their stamp (left out)")
    return list(col.views), col


def check_options(args):
    """Raise CalibrationError naming a live option out of range."""
    import re
    from clhbvs_ros.core.hand_eye import CalibrationError
    for name in ("still_speed", "still_s"):
        v = getattr(args, name)
        if not 0 < v < float("inf"):
            raise CalibrationError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    if not 0 <= args.min_rotation_deg < 180:
        raise CalibrationError(f"--min-rotation-deg must be in [0, 180), got "
                               f"{args.min_rotation_deg}")
    if args.namespace and not re.fullmatch(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*",
                                           args.namespace):
        raise CalibrationError(f"--namespace must be a ROS name, got {args.namespace!r}")
    for name in ("joint_states_topic", "features_topic"):
        v = getattr(args, name)
        if not re.fullmatch(r"[~/]?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*", v):
            raise CalibrationError(f"--{name.replace('_', '-')} must be a ROS topic name, "
                                   f"got {v!r}")


def main_views(args, robot, names, meta, board=False):
    """Return the views of ``calibrate_hand_eye --live`` (``args``: its options); fill ``meta``."""
    views, col = collect(robot, names, args.views, args.namespace, args.joint_states_topic,
                         args.features_topic, args.still_speed, args.still_s,
                         args.min_rotation_deg, board=board)
    meta.update(source="live", views_requested=args.views,
                joint_states_topic=args.joint_states_topic,
                features_topic=args.features_topic, namespace=args.namespace,
                still_speed_rad_s=args.still_speed, still_s=args.still_s,
                min_rotation_deg=args.min_rotation_deg,
                view_stamps=[float(v.stamp) for v in views],
                view_joint_positions=[np.round(v.q, 6).tolist() for v in views])
    sys.stdout.flush()
    return views
