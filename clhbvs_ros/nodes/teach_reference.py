"""teach_reference: teach by showing - write a reference pose file from the live features.

With the robot held at a pose, averages the detected corners Q1..Q4 over ``frames`` feature
messages (and the joint positions over the same time), estimates the tag plane's normal in
the camera frame from the tag's side length (IPPE), writes ``output`` in the format of
:mod:`clhbvs_ros.vision.reference` and exits 0.

Frames are checked before they are averaged: a frame with non-finite corners, or corners
farther than ``max_outlier_px`` from the median of the frames so far, is left out (and
counted); the average of ``frames`` agreeing frames must pass
:func:`~clhbvs_ros.vision.reference.check_reference` (4 corners inside the image, none
collinear, the normal away from the camera) and the tag-pose check. Otherwise nothing is
written and it exits 1 with the reason: no CameraInfo, an invalid K, messages without a
tag or with the wrong number of corners, frames that do not agree.
"""

import os
import sys

import numpy as np
from geometry_msgs.msg import PolygonStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState

from clhbvs_ros.lib.paths import check_writable
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import request_stop, run
from clhbvs_ros.nodes.stamps import stamp_ns
from clhbvs_ros.nodes.type_watch import TypeWatch
from clhbvs_ros.vision.reference import check_reference, ReferenceError, ReferencePose, \
    tag_normal

PARAMETERS = {
    "output": ("", "reference pose file to write (e.g. config/reference_pose_1.yaml)"),
    "name": ("", "reference name stored in the file (default: the file's stem)"),
    "frames": (30, "feature messages to average"),
    "tag_side_m": (0.116592, "side of the tag's black square [m] (for the plane normal)"),
    "board_points_m": ([0.0], "a board (docs/scenarios.md#boards): its points' (x, y) in the "
                       "board plane, flat, point id order [m]; every frame must show all "
                       "of them (ids in z), the normal comes from the board pose; [0.0]: "
                       "one tag (tag_side_m)"),
    "max_reprojection_px": (1.0, "refuse (write nothing, exit 1) when the tag pose of the "
                            "averaged corners reprojects worse than this (RMS) [px]"),
    "max_outlier_px": (2.0, "leave out a frame with a corner farther than this from the "
                       "median corners of the frames [px]"),
    "timeout_s": (30.0, "give up when the frames have not come within this [s, wall]"),
    "joint_prefix": ("panda_", "joint name prefix"),
    "features_topic": ("/features/corners", "input corners"),
    "camera_info_topic": ("/camera/color/camera_info", "input camera info (K)"),
    "joint_states_topic": ("/joint_states", "input joint states (any rate: the 30 Hz "
                           "joint_states of franka_ros2 will do)"),
}


class TeachReference(Node):
    """Collect, average, write, exit."""

    def __init__(self):
        super().__init__("teach_reference")
        p = declare(self, PARAMETERS)
        if not p["output"]:
            raise ConfigError("parameter output is empty: give the file to write")
        try:                                # before the frames, not after them
            check_writable(p["output"])
        except ValueError as exc:
            raise ConfigError(f"parameter output = {p['output']!r}: {exc}") from None
        if p["frames"] < 1 or not p["tag_side_m"] > 0:
            raise ConfigError(f"parameters frames = {p['frames']} and tag_side_m = "
                              f"{p['tag_side_m']} must be positive")
        for name in ("max_outlier_px", "timeout_s", "max_reprojection_px"):
            if not 0 < p[name] < float("inf"):
                raise ConfigError(f"parameter {name} = {p[name]!r}: must be > 0 and finite")
        self.p = p
        bp = [float(v) for v in p["board_points_m"]]
        self.board = np.array(bp).reshape(-1, 2) if len(bp) > 1 else None
        if len(bp) > 1 and (len(bp) % 2 or len(bp) < 10):
            raise ConfigError(f"parameter board_points_m has {len(bp)} values: needs (x, y) "
                              f"of more than 4 points")
        self.n_points = 4 if self.board is None else len(self.board)
        self.corners, self.stamps, self.q = [], [], []
        self.K = None
        self.bad_K = None
        self.image_size = None
        self.seen = {"empty": 0, "non_finite": 0, "wrong_count": {}}
        self.outliers = 0
        self.names = [f"{p['joint_prefix']}joint{i}" for i in range(1, 8)]
        self.create_subscription(PolygonStamped, p["features_topic"], self.on_features,
                                 reliable(10))
        self.create_subscription(CameraInfo, p["camera_info_topic"], self.on_info, reliable(5))
        self.create_subscription(JointState, p["joint_states_topic"], self.on_js,
                                 reliable(10))
        self.type_watch = TypeWatch(self, {p["features_topic"]: "geometry_msgs/msg/PolygonStamped",
                                           p["camera_info_topic"]: "sensor_msgs/msg/CameraInfo",
                                           p["joint_states_topic"]: "sensor_msgs/msg/JointState"})
        self.deadline = self.get_clock().now().nanoseconds + int(p["timeout_s"] * 1e9)
        self.create_timer(0.2, self.check_timeout)
        self.exit_code = None

    def on_info(self, msg):
        """Keep K (and the image size) when usable, else the reason."""
        K = np.array(msg.k, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or \
                np.any(K[2] != [0.0, 0.0, 1.0]):
            self.bad_K = K.ravel().tolist()
            return
        self.K, self.bad_K = K, None
        self.image_size = (msg.width, msg.height) if msg.width and msg.height else None
        self.try_write()

    def on_js(self, msg):
        """Keep the joint positions while collecting."""
        if self.corners and len(self.corners) < self.p["frames"]:
            try:
                idx = [msg.name.index(n) for n in self.names]
            except ValueError:
                return
            self.q.append([msg.position[i] for i in idx])

    def on_features(self, msg):
        """Collect one frame (counting the unusable ones); write when enough agree."""
        if self.exit_code is not None:
            return
        n = len(msg.polygon.points)
        if n == 0:
            self.seen["empty"] += 1            # feature_node's "invalid frame"
            return
        if n != self.n_points or (self.board is not None and sorted(
                int(pt.z) for pt in msg.polygon.points) != list(range(n))):
            self.seen["wrong_count"][n] = self.seen["wrong_count"].get(n, 0) + 1
            return
        pts = msg.polygon.points if self.board is None else \
            sorted(msg.polygon.points, key=lambda pt: int(pt.z))     # point id order
        c = np.array([[pt.x, pt.y] for pt in pts], dtype=float)
        if not np.all(np.isfinite(c)):
            self.seen["non_finite"] += 1
            return
        self.corners.append(c)
        self.stamps.append(stamp_ns(msg.header.stamp))
        self.try_write()

    def inliers(self):
        """Return the indices of the frames within max_outlier_px of the median corners."""
        c = np.array(self.corners)
        dev = np.abs(c - np.median(c, axis=0)).max(axis=(1, 2))
        return np.flatnonzero(dev <= self.p["max_outlier_px"])

    def try_write(self):
        """Write once ``frames`` frames agree and K is known."""
        if self.exit_code is not None or self.K is None or \
                len(self.corners) < self.p["frames"]:
            return
        good = self.inliers()
        if len(good) >= self.p["frames"]:
            self.outliers = len(self.corners) - len(good)
            self.write(np.array(self.corners)[good], [self.stamps[i] for i in good])

    def write(self, corners, stamps):
        """Average, check and write the reference pose file."""
        p = self.p
        px = corners.mean(axis=0)
        spread = float(np.max(np.std(corners, axis=0)))
        name = p["name"] or os.path.splitext(os.path.basename(p["output"]))[0]
        try:
            check_reference(ReferencePose(name, px, path=p["output"]), self.K, self.image_size)
            if self.board is None:
                normal = tag_normal(px, self.K, p["tag_side_m"], p["max_reprojection_px"])
            else:
                from clhbvs_ros.vision.board_features import board_normal
                from clhbvs_ros.vision.tag_features import FeatureError
                try:
                    normal = board_normal(px, self.K, self.board, p["max_reprojection_px"])
                except FeatureError as exc:
                    raise ReferenceError(str(exc)) from None
            check_reference(ReferencePose(name, px, normal, path=p["output"]), self.K)
        except ReferenceError as exc:
            self.get_logger().error(f"{exc}; nothing written to {p['output']}")
            self.exit_code = 1
            self.stop()
            return
        q = np.mean(np.array(self.q), axis=0) if self.q else None
        if q is None:
            self.get_logger().warning(f"no joint states named {self.names[0]}..7 on "
                                      f"{p['joint_states_topic']}: joint_positions not stored")
        ref = ReferencePose(name, px, normal, q, len(corners), stamps[-1] * 1e-9)
        try:
            os.makedirs(os.path.dirname(os.path.abspath(p["output"])), exist_ok=True)
            with open(p["output"], "w", encoding="utf-8") as f:
                f.write(f"# Reference pose '{name}', taught by showing (teach_reference): mean "
                        f"of {len(corners)} frames, corner std <= {spread:.3f} px.\n")
                # where it was taught: run_robot.sh refuses references not taught on the robot
                f.write(f"# taught_on: {taught_on(self)}\n")
                f.write(ref.to_yaml())
        except OSError as exc:
            self.get_logger().error(f"cannot write {p['output']} ({exc.strerror})")
            self.exit_code = 1
            self.stop()
            return
        left_out = self.outliers + self.seen["non_finite"]
        self.get_logger().info(f"wrote {p['output']}: pixels {np.round(px, 2).tolist()}"
                               + (f" ({left_out} frame(s) left out: {self.seen['non_finite']} "
                                  f"not finite, {self.outliers} farther than "
                                  f"{p['max_outlier_px']} px from the median)"
                                  if left_out else ""))
        self.exit_code = 0
        self.stop()

    def check_timeout(self):
        """Exit 1 when the frames did not come in time."""
        if self.exit_code is None and self.get_clock().now().nanoseconds > self.deadline:
            self.get_logger().error(f"{self.failure_reason()}; nothing written to "
                                    f"{self.p['output']}")
            self.exit_code = 1
            self.stop()

    def failure_reason(self):
        """Why ``frames`` agreeing frames with a usable K did not come in time."""
        p, seen = self.p, self.seen
        within = f"within {p['timeout_s']} s"
        if len(self.corners) >= p["frames"]:
            if self.bad_K is not None:
                return f"CameraInfo K is invalid: {self.bad_K}"
            if self.K is None:
                return (f"no CameraInfo on {p['camera_info_topic']} {within} "
                        f"({len(self.corners)} feature frames came)")
            return (f"only {len(self.inliers())} of {len(self.corners)} frames agree within "
                    f"max_outlier_px = {p['max_outlier_px']} px of the median corners "
                    f"(need {p['frames']}): the robot or the tag moved?")
        why = [f"only {len(self.corners)} of {p['frames']} feature frames {within}"]
        if seen["empty"]:
            why.append(f"{seen['empty']} messages without a valid tag (feature_node's log "
                       f"says why)")
        for n, k in sorted(seen["wrong_count"].items()):
            why.append(f"{k} messages with {n} points (expected the {self.n_points} "
                       f"{'corners' if self.board is None else 'board points, all seen'})")
        if seen["non_finite"]:
            why.append(f"{seen['non_finite']} with non-finite corners")
        return "; ".join(why)

    def stop(self):
        """Leave the spin loop (run() then shuts down from the main thread)."""
        request_stop(self)

    def on_shutdown(self):
        """Exit code for run(); stopped (SIGINT) before the file was written: 1, one line."""
        if self.exit_code is None and getattr(self, "stop_requested", False):
            self.get_logger().error(f"interrupted after {len(self.corners)} of "
                                    f"{self.p['frames']} feature frames; nothing written to "
                                    f"{self.p['output']}")
            self.exit_code = 1
        if self.exit_code:
            sys.exit(self.exit_code)


def taught_on(node):
    """Return 'simulation' when sim_bridge is in the graph (its ground truth), else 'robot'."""
    return "simulation" if node.count_publishers("/ground_truth/scenario") > 0 else "robot"


def main(args=None):
    """Entry point (``ros2 run clhbvs_ros teach_reference --ros-args -p output:=...``)."""
    run("teach_reference", TeachReference, PARAMETERS, args)


if __name__ == "__main__":
    main()
