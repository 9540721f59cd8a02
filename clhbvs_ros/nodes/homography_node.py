"""homography_node: (R_tilde, t_tilde / d_r, n_r, alpha_i) of every feature message.

Holds the reference pixels p_r of the active reference pose (a file of
``reference_files``; switched at run time by a std_msgs/String naming a reference on
``reference_topic``), computes G, H and its decomposition with the core
(:mod:`clhbvs_ros.core.homography`) and publishes, with the features' stamp:

* ``/homography/transform`` geometry_msgs/TransformStamped: rotation R_tilde = c_R_cr
  (reference camera frame in the current one) and translation t_tilde / d_r (the scaled
  translation of eq. 2, *unitless*); frame_id = current camera, child_frame_id = the name
  of the active reference pose (so that a consumer can tell which reference it is against);
* ``/homography/points`` geometry_msgs/PolygonStamped: per point (u, v, alpha_i);
* ``/homography/normal`` geometry_msgs/Vector3Stamped: n_r in the reference camera frame;
* ``/homography/used_points`` diagnostic_msgs/DiagnosticArray: the count and ids of the
  points the estimate used (and a board's outliers and unseen ids; count 0: no measurement).

A reference of more than 4 points is a board's (docs/scenarios.md#boards): the features'
z is each point's id, any subset of >= 4 points is used with a robust estimate
(:mod:`clhbvs_ros.core.board`), and ``/homography/points`` holds every point of the
reference (pixel through G, seen or not, alpha through H), so that Q's pixel comes also
when Q is hidden. Fewer than 4 consistent points: the invalid message, one log line when
it starts and one when it ends.

Degenerate geometry, a reprojection error above ``max_reprojection_px``, an ambiguous
decomposition, or an "invalid" (empty) feature message: only an explicit "invalid" message
is published for that frame - ``/homography/points`` with the stamp and no points (no
transform, no normal); a throttled warning names the reason (not for empty input, which
feature_node already explained).

Rotation prior (reference files without ``normal``): the first frame against such a
reference (again after a switch or a new CameraInfo) is disambiguated with c_R_cr from
forward kinematics of the latest joint state on ``joint_states_topic`` and the reference's
``joint_positions`` (:mod:`clhbvs_ros.vision.rotation_prior`; the same robot and hand-eye
parameters as controller_node). The topic is subscribed only when a reference lacks a
normal, by a helper node that is never spun (DDS keeps the latest message; it is taken raw
when a frame needs the prior). Without a prior, an ambiguous frame
gives the invalid message and one log line names what is missing; the next frame with a
prior recovers.
"""

import time

import mujoco
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32, PolygonStamped, TransformStamped, Vector3Stamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String

from clhbvs_ros.core import homography as hg
from clhbvs_ros.core.board import BoardTracker, TooFewPoints
from clhbvs_ros.core.geometry import rotation_error
from clhbvs_ros.nodes.arm_parameters import ROBOT_PARAMETERS
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import run
from clhbvs_ros.nodes.throttle import Throttle
from clhbvs_ros.nodes.type_watch import TypeWatch
from clhbvs_ros.nodes.rclpy_private import take_raw, unspun_node
from clhbvs_ros.lib.paths import resolve_config
from clhbvs_ros.vision.reference import check_reference, load_reference, ReferenceError

PARAMETERS = {
    "reference_files": ([""], "reference pose files (config/reference_pose_<k>.yaml); "
                        "relative paths are looked up in share/clhbvs_ros/config"),
    "reference": ("", "name (or file) of the active reference; empty: the first file"),
    "reference_topic": ("/clhbvs/reference", "std_msgs/String naming the reference to use"),
    "max_reprojection_px": (2.0, "reject frames whose RMS reprojection error through G "
                            "exceeds this [px]"),
    "refine_with_known_normal": (True, "with the reference file's plane normal, refine "
                                 "(R_tilde, t/d_r) with the normal held fixed (6 unknowns, "
                                 "not the homography's 8; about 2x smaller R_tilde error)"),
    "features_topic": ("/features/corners", "input corners (PolygonStamped, pixels)"),
    "camera_info_topic": ("/camera/color/camera_info", "input camera info (K)"),
    "transform_topic": ("/homography/transform", "output R_tilde (TransformStamped)"),
    "points_topic": ("/homography/points", "output u, v, alpha per point (PolygonStamped)"),
    "normal_topic": ("/homography/normal", "output plane normal (Vector3Stamped)"),
    "used_points_topic": ("/homography/used_points", "output per frame: how many and which "
                          "point ids the estimate used (diagnostic_msgs/DiagnosticArray)"),
    "inlier_px": (3.0, "a board (reference of > 4 points): a seen point farther than this "
                  "from the best hypothesis' transfer is left out of the estimate [px]"),
    "camera_frame": ("camera_color_optical_frame", "frame id of the current camera"),
    "reference_frame": ("reference_camera_optical_frame", "frame id of n_r's message"),
    # the rotation prior (reference files without normal): controller_node's robot
    "joint_states_topic": ("/joint_states", "joint states for the rotation prior of a "
                           "reference file without normal (subscribed only then); empty: none"),
    "prior_min_translation": (0.05, "with the rotation prior, a frame's normal selects the "
                              "next frames only if |t_tilde / d_r| >= this (near the "
                              "reference it is noise); until then the prior selects each"),
    **{k: ROBOT_PARAMETERS[k] for k in ("joint_prefix", "robot_model", "ee_frame",
                                        "flange_T_camera.R")},
}


class HomographyNode(Node):
    """Thin wrapper of :class:`~clhbvs_ros.core.homography.HomographyTracker`."""

    #: rclpy's EventsExecutor, its C++ loop dispatching (nodes.run._spin): the
    #: SingleThreadedExecutor rebuilt its wait set in Python for every message, about half
    #: of this node's CPU at 30 frames/s (py-spy, bench.cpu)
    executor_kind = "events"
    spin_in_cpp = True

    def __init__(self):
        super().__init__("homography_node")
        p = declare(self, PARAMETERS)
        self.p = p
        files = [f for f in p["reference_files"] if f]
        if not files:
            raise ConfigError("parameter reference_files is empty: give at least one "
                              "reference pose file")
        self.references = {}
        by_name = {}
        for f in files:
            try:
                ref = load_reference(resolve_config(f))
                check_reference(ref)
            except ReferenceError as exc:
                raise ConfigError(f"parameter reference_files: {exc}") from None
            if ref.name in by_name:
                raise ConfigError(f"parameter reference_files: {by_name[ref.name]!r} and "
                                  f"{f!r} both name their reference {ref.name!r}")
            by_name[ref.name] = f
            self.references[ref.name] = ref
            self.references[f] = ref
        first = next(iter(by_name))
        name = p["reference"] or first
        if name not in self.references:
            raise ConfigError(f"parameter reference = {name!r} is none of "
                              f"{sorted({r.name for r in self.references.values()})}")
        if not p["prior_min_translation"] >= 0:
            raise ConfigError(f"parameter prior_min_translation = "
                              f"{p['prior_min_translation']}: must be >= 0")
        if not p["max_reprojection_px"] > 0:
            raise ConfigError(f"parameter max_reprojection_px = {p['max_reprojection_px']}: "
                              f"must be > 0")
        self.active = self.references[name]
        self.pending_switch = None
        self.K = None
        self.bad_K = None
        self.tracker = None
        self.warn = Throttle(self.get_logger())
        self.pub_tf = self.create_publisher(TransformStamped, p["transform_topic"],
                                            reliable(10))
        self.pub_pts = self.create_publisher(PolygonStamped, p["points_topic"], reliable(10))
        self.pub_n = self.create_publisher(Vector3Stamped, p["normal_topic"], reliable(10))
        self.pub_used = self.create_publisher(DiagnosticArray, p["used_points_topic"],
                                              reliable(10))
        self.too_few = None                     # the last "fewer than 4 points" reason
        self.create_subscription(PolygonStamped, p["features_topic"], self.on_features,
                                 reliable(10))
        self.create_subscription(CameraInfo, p["camera_info_topic"], self.on_info, reliable(5))
        self.create_subscription(String, p["reference_topic"], self.on_reference, reliable(10))
        self.type_watch = TypeWatch(self, {p["features_topic"]: "geometry_msgs/msg/PolygonStamped",
                                           p["camera_info_topic"]: "sensor_msgs/msg/CameraInfo",
                                           p["reference_topic"]: "std_msgs/msg/String"})
        self.proc_ms = []
        self.joint_state_reader = None
        self.prior = self._make_prior(p)
        self.prior_logged = set()               # (reference, reason) already logged
        self.prior_noted = None                 # the tracker whose prior use was logged
        self.get_logger().info(f"homography_node: reference {self.active.name!r} "
                               f"({len(set(map(id, self.references.values())))} loaded)")

    def _make_prior(self, p):
        """Return the rotation prior when a reference has no normal (None otherwise)."""
        no_normal = sorted({r.name for r in self.references.values() if r.normal is None})
        if not no_normal:
            return None
        if not p["joint_states_topic"]:
            self.get_logger().warning(
                f"references {no_normal} have no normal and joint_states_topic is empty: "
                f"their ambiguous frames give no measurement until one is unambiguous")
            return None
        from clhbvs_ros.core.robot_model import CameraMount
        from clhbvs_ros.nodes.arm_parameters import hand_eye_rotation, robot_model
        from clhbvs_ros.vision.rotation_prior import RotationPrior
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        robot = robot_model(p)
        names = [f"{p['joint_prefix']}joint{i}" for i in range(1, robot.nq + 1)]
        # A node that is never spun: DDS keeps the latest joint state (best effort, depth 1:
        # any publisher) with no Python callback per message; it is taken, raw, only when a
        # frame needs the prior (a spun subscription cost 0.36 CPU s per s at 1 kHz).
        self.joint_state_reader = unspun_node(self, "joint_states")
        sub = self.joint_state_reader.create_subscription(
            JointState, p["joint_states_topic"], lambda _: None,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)

        def take():
            got = take_raw(sub)
            return None if got is None else got[0]
        prior = RotationPrior(robot, CameraMount(hand_eye_rotation(p), np.zeros(3)), names,
                              p["joint_states_topic"], take)   # (the translation is unused)
        self.get_logger().info(f"references {no_normal} have no normal: rotation prior from "
                               f"{p['joint_states_topic']} ({names[0]}..)")
        return prior

    def destroy_node(self):
        """Destroy the joint state reader too."""
        if self.joint_state_reader is not None:
            self.joint_state_reader.destroy_node()
        super().destroy_node()

    def _rotation_prior(self):
        """(R_prior or None, reason) for a frame of the active reference without a normal."""
        if self.prior is None:
            return None, "joint_states_topic is empty"
        return self.prior.rotation(self.active.joint_positions)

    def on_info(self, msg):
        """Keep K (features are in the ideal image of K)."""
        K = np.array(msg.k, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or \
                np.any(K[2] != [0.0, 0.0, 1.0]) or K[1, 0] != 0:
            self.bad_K = K.ravel().tolist()
            self.warn("warning", "bad_K", f"CameraInfo K is invalid: {self.bad_K}")
            return
        self.bad_K = None
        if self.K is None or not np.array_equal(K, self.K):
            self.K = K
            self.tracker = None

    def on_reference(self, msg):
        """Switch to another reference on the next frame (logged)."""
        name = msg.data
        if name not in self.references:
            self.warn("error", "unknown_ref", f"{self.p['reference_topic']}: unknown reference "
                      f"{name!r} (known: {sorted({r.name for r in self.references.values()})})")
            return
        self.pending_switch = self.references[name]

    def on_features(self, msg):
        """Decompose and publish, or warn; never raises."""
        t0 = time.perf_counter()
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if self.pending_switch is not None:
            if self.pending_switch is not self.active:
                self.get_logger().info(f"reference switched from {self.active.name!r} to "
                                       f"{self.pending_switch.name!r} at t = {t:.3f} s")
                self.active = self.pending_switch
                self.tracker = None
            self.pending_switch = None
        if not msg.polygon.points:
            self.publish_invalid(msg.header)
            return
        if self.K is None or self.bad_K is not None:
            if self.bad_K is not None:          # the last CameraInfo came but was unusable
                self.warn("warning", "bad_K_frame", f"frame at t = {t:.3f} s: the last "
                          f"CameraInfo's K is invalid ({self.bad_K}); no measurement")
            else:
                self.warn("warning", "no_K", f"frame at t = {t:.3f} s: no CameraInfo yet")
            self.publish_invalid(msg.header)
            return
        p = np.array([[pt.x, pt.y] for pt in msg.polygon.points], dtype=float)
        board = len(self.active.pixels) > 4        # a board: ids in z, any subset
        try:
            if self.tracker is None:
                kw = dict(n_r=self.active.normal,
                          max_reprojection_px=self.p["max_reprojection_px"],
                          refine_with_known_normal=self.p["refine_with_known_normal"],
                          prior_min_translation=self.p["prior_min_translation"])
                self.tracker = BoardTracker(self.K, self.active.pixels,
                                            inlier_px=self.p["inlier_px"], **kw) if board \
                    else hg.HomographyTracker(self.K, self.active.pixels, **kw)
            R_prior, why = self._rotation_prior() if self.tracker.n_r is None else (None, None)
            if board:
                ids = np.array([pt.z for pt in msg.polygon.points], dtype=float)
                meas = self.tracker.update(p, ids, R_prior)
                res, p, alpha, used = meas.result, meas.points[:, :2], meas.points[:, 2], meas
            else:
                res = self.tracker.update(p, R_prior)
                alpha, used = res.alpha, None
        except TooFewPoints as exc:
            if self.too_few is None:            # one line when it starts, one when it ends
                self.get_logger().warning(f"frame at t = {t:.3f} s: {exc}: no measurement "
                                          f"(the controller holds) until 4 points are seen")
            self.too_few = str(exc)
            self.publish_invalid(msg.header)
            return
        except hg.AmbiguousDecomposition:
            key = (self.active.name, why)
            if key not in self.prior_logged:   # one line, not one per frame
                self.prior_logged.add(key)
                self.get_logger().warning(
                    f"frame at t = {t:.3f} s: ambiguous decomposition against reference "
                    f"{self.active.name!r} (no normal in its file) and no rotation prior: "
                    f"{why}; its frames give no measurement until a prior or an "
                    f"unambiguous frame")
            self.publish_invalid(msg.header)
            return
        except hg.HomographyError as exc:
            self.warn("warning", str(exc)[:40], f"frame at t = {t:.3f} s: {exc}")
            self.publish_invalid(msg.header)
            return
        except Exception as exc:
            self.warn("error", type(exc).__name__, f"frame at t = {t:.3f} s: unexpected "
                      f"{type(exc).__name__}: {exc}")
            self.publish_invalid(msg.header)
            return
        if R_prior is not None and self.prior_noted is not self.tracker:   # once a tracker
            self.prior_noted = self.tracker
            then = (f"its n_r = {np.round(res.n_r, 4).tolist()} selects the next frames"
                    if self.tracker.n_r is not None else "the prior selects the next frames "
                    f"until |t_tilde / d_r| >= {self.p['prior_min_translation']:g}")
            self.get_logger().info(
                f"frame at t = {t:.3f} s: reference {self.active.name!r} (no normal): "
                f"decomposition chosen by the joint-state rotation prior, "
                f"{np.linalg.norm(rotation_error(res.R @ R_prior.T)):.2g} rad from it; {then}")
        if self.too_few is not None:
            self.get_logger().info(f"frame at t = {t:.3f} s: {len(used.used)} points used "
                                   f"again: measuring")
            self.too_few = None
        self.publish(msg.header, p, alpha, res)
        self.publish_used(msg.header, used, len(p))
        self.proc_ms.append((time.perf_counter() - t0) * 1e3)
        if len(self.proc_ms) > 1000:
            del self.proc_ms[:500]

    def publish_invalid(self, header):
        """Say that this frame gives no measurement: points with the stamp, none inside."""
        pts = PolygonStamped()
        pts.header.stamp = header.stamp
        pts.header.frame_id = self.p["camera_frame"]
        self.pub_pts.publish(pts)
        self.publish_used(header, None, 0)

    def publish_used(self, header, meas, n):
        """Which points this frame's estimate used (a BoardMeasurement, or all n of a tag)."""
        used = list(range(n)) if meas is None else meas.used.tolist()
        st = DiagnosticStatus(name="homography_node: points used", hardware_id="")
        st.level = DiagnosticStatus.OK if used else DiagnosticStatus.WARN
        st.message = f"{len(used)} points" if used else "no measurement"
        values = [("count", str(len(used))), ("ids", " ".join(map(str, used)))]
        if meas is not None:
            values += [("outliers", " ".join(map(str, meas.outliers.tolist()))),
                       ("unseen", " ".join(map(str, meas.unseen.tolist())))]
        st.values = [KeyValue(key=k, value=v) for k, v in values]
        out = DiagnosticArray(status=[st])
        out.header.stamp = header.stamp
        out.header.frame_id = self.p["camera_frame"]
        self.pub_used.publish(out)

    def publish(self, header, p, alpha, res):
        """Publish transform, points with depth ratios and normal (same stamp)."""
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(res.R).ravel())
        tf = TransformStamped()
        tf.header.stamp = header.stamp
        tf.header.frame_id = self.p["camera_frame"]
        tf.child_frame_id = self.active.name      # the reference camera, named by its pose
        tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = \
            (float(v) for v in res.t_d)
        r = tf.transform.rotation
        r.w, r.x, r.y, r.z = (float(v) for v in q)
        self.pub_tf.publish(tf)
        pts = PolygonStamped()
        pts.header.stamp = header.stamp
        pts.header.frame_id = self.p["camera_frame"]
        pts.polygon.points = [Point32(x=float(u), y=float(v), z=float(a))
                              for (u, v), a in zip(p, alpha)]
        self.pub_pts.publish(pts)
        n = Vector3Stamped()
        n.header.stamp = header.stamp
        n.header.frame_id = self.p["reference_frame"]
        n.vector.x, n.vector.y, n.vector.z = (float(v) for v in res.n_r)
        self.pub_n.publish(n)


def main(args=None):
    """Entry point (``ros2 run clhbvs_ros homography_node``)."""
    run("homography_node", HomographyNode, PARAMETERS, args)


if __name__ == "__main__":
    main()
