"""feature_node: AprilTag corners Q1..Q4 from camera images (geometry_msgs/PolygonStamped).

Subscribes sensor_msgs/Image and sensor_msgs/CameraInfo (paired by identical stamps),
publishes the 4 corners in pixels, Q1..Q4 in the AprilTag library's order (lb, rb, rt, lt),
as points (x = u, y = v, z = 0) with the image's header. With ``board_tag_ids`` (a board,
docs/scenarios.md#boards): every visible corner of the board's tags, z = its point id
(``4 i + c``: corner c of the i-th tag), in any number. A frame without a valid tag
(not found, wrong id, several candidates, partially outside, bad encoding or size, K all
zeros) publishes an explicit "invalid" message: the image's header and *no* points, so that
consumers know at once that this frame gives no measurement; a throttled warning names
the reason. An image whose CameraInfo never comes is dropped (warning, no message).
"""

from collections import OrderedDict
import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point32, PolygonStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from clhbvs_ros.lib.cdr import CdrError
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import run
from clhbvs_ros.nodes.stamps import stamp_ns
from clhbvs_ros.nodes.throttle import Throttle
from clhbvs_ros.nodes.type_watch import TypeWatch
from clhbvs_ros.lib.cdr import parse_image
from clhbvs_ros.vision.tag_features import (check_intrinsics, FeatureError, image_to_gray,
                                            TagFeatureExtractor)

PARAMETERS = {
    "tag_family": ("tag36h11", "AprilTag family"),
    "tag_id": (0, "id of the tag whose corners are Q1..Q4"),
    "board_tag_ids": ([-1], "a board's tag ids in its order (docs/scenarios.md#boards): every "
                      "visible corner is published with its point id 4 i + c in z; [-1]: "
                      "one tag (tag_id), its 4 corners in order, z = 0"),
    "border_margin_px": (2.0, "reject tags with a corner closer than this to the border [px]"),
    "max_hamming": (0, "reject detections with more corrected bits (partly hidden tags)"),
    "detection_window": (False, "detect in a window around the previous frame's tag first "
                         "(the whole image when it is not found there, and every "
                         "full_frame_every-th frame): corners within 3e-4 px of the whole "
                         "image's in 0.7x the time (off by default: lockstep reproduces "
                         "Table II to the digit; demo_sim.sh --realtime and config/fr3 turn "
                         "it on)"),
    "full_frame_every": (30, "with detection_window: detect in the whole image at least "
                         "every this many frames (a second tag with the same id is then "
                         "reported) [frames]"),
    "undistort": (True, "undistort corners with the CameraInfo's D (into the image of K)"),
    "info_timeout_s": (0.5, "drop an image whose CameraInfo has not come after this [s]"),
    "image_topic": ("/camera/color/image_raw", "input images"),
    "camera_info_topic": ("/camera/color/camera_info", "input camera info"),
    "features_topic": ("/features/corners", "output corners (PolygonStamped, pixels)"),
    "debug_image": (False, "publish an annotated image (corners, ids, reference corners, "
                    "error vector of Q) on debug_image_topic"),
    "debug_image_topic": ("/features/debug_image", "annotated image (sensor_msgs/Image rgb8)"),
    "debug_image_rate_hz": (5.0, "at most this many debug images per second of image stamps"),
    "reference_files": ([""], "debug image: reference pose files whose corners are drawn "
                        "(relative: in share/clhbvs_ros/config); empty: none"),
    "reference_topic": ("/clhbvs/reference", "debug image: std_msgs/String naming the "
                        "active reference"),
    "feature_index": (0, "debug image: which corner is Q (its error vector is drawn)"),
}


class FeatureNode(Node):
    """Thin wrapper of :class:`~clhbvs_ros.vision.tag_features.TagFeatureExtractor`."""

    #: rclpy's EventsExecutor, its C++ loop dispatching (nodes.run._spin): the
    #: SingleThreadedExecutor rebuilt its wait set in Python for every message, about half
    #: of this node's CPU at 30 frames/s (py-spy, bench.cpu)
    executor_kind = "events"
    spin_in_cpp = True

    def __init__(self):
        super().__init__("feature_node")
        p = declare(self, PARAMETERS)
        self.p = p
        board = [int(t) for t in p["board_tag_ids"] if int(t) >= 0]
        if len(set(board)) != len(board):
            raise ConfigError(f"parameter board_tag_ids = {board}: ids must be unique")
        self.board = bool(board)
        try:
            if board:
                from clhbvs_ros.vision.board_features import BoardFeatureExtractor
                self.extractor = BoardFeatureExtractor(p["tag_family"], board,
                                                       p["border_margin_px"], p["max_hamming"])
            else:
                self.extractor = TagFeatureExtractor(p["tag_family"], p["tag_id"],
                                                     p["border_margin_px"], p["max_hamming"],
                                                     p["detection_window"],
                                                     p["full_frame_every"])
        except ValueError:
            raise ConfigError(f"parameter tag_family = {p['tag_family']!r} is not an AprilTag "
                              f"family (e.g. tag36h11, tag25h9, tag16h5)") from None
        if not p["full_frame_every"] >= 1:
            raise ConfigError(f"parameter full_frame_every = {p['full_frame_every']}: must be "
                              f">= 1")
        if not p["info_timeout_s"] > 0:
            raise ConfigError(f"parameter info_timeout_s = {p['info_timeout_s']}: must be > 0")
        self.pub = self.create_publisher(PolygonStamped, p["features_topic"], reliable(10))
        self._setup_debug(p)
        # depth 1: when detection falls behind, the newest frame is processed, not a backlog
        # (a queue of 5 frames at 30 Hz is up to 165 ms of added latency). Raw: the pixels
        # are read in place from the received bytes (lib.cdr), not converted into a
        # message object and back (1.5 ms per 640x480 rgb8 frame)
        self.create_subscription(Image, p["image_topic"], self.on_image, reliable(1), raw=True)
        self.create_subscription(CameraInfo, p["camera_info_topic"], self.on_info, reliable(20))
        self.create_timer(0.1, self.drop_stale)
        self.type_watch = TypeWatch(self, {p["image_topic"]: "sensor_msgs/msg/Image",
                                           p["camera_info_topic"]: "sensor_msgs/msg/CameraInfo"})
        self.infos = OrderedDict()       # stamp -> CameraInfo
        self.pending = OrderedDict()     # stamp -> (Image, wall time of arrival)
        self.warn = Throttle(self.get_logger())
        self.processed = 0
        self.proc_ms = []
        what = f"board ids {board}" if board else f"id {p['tag_id']}"
        self.get_logger().info(f"feature_node: {p['tag_family']} {what} on "
                               f"{p['image_topic']} -> {p['features_topic']}")

    def on_info(self, msg):
        """Store CameraInfo by stamp; process the image waiting for it."""
        key = stamp_ns(msg.header.stamp)
        self.infos[key] = msg
        while len(self.infos) > 30:
            self.infos.popitem(last=False)
        if key in self.pending:
            self.process(self.pending.pop(key)[0], msg)

    def on_image(self, raw):
        """Process the image (serialized) if its CameraInfo is here, else wait for it."""
        try:
            msg = parse_image(raw)
        except CdrError as exc:
            self.warn("warning", "unreadable", f"{self.p['image_topic']}: unreadable image "
                      f"dropped: {exc}")
            return
        key = msg.sec * 1_000_000_000 + msg.nanosec
        info = self.infos.get(key)
        if info is not None:
            self.process(msg, info)
            return
        self.pending[key] = (msg, time.monotonic())
        while len(self.pending) > 10:
            self.pending.popitem(last=False)

    def drop_stale(self):
        """Drop images whose CameraInfo never came (and say so)."""
        now = time.monotonic()
        for key in [k for k, (_, t) in self.pending.items()
                    if now - t > self.p["info_timeout_s"]]:
            self.pending.pop(key)
            self.warn("warning", "no_info",
                      f"frame at t = {key * 1e-9:.3f} s dropped: no CameraInfo with its stamp "
                      f"within {self.p['info_timeout_s']} s")

    def process(self, img, info):
        """Detect, publish or warn; never raises. ``img``: a lib.cdr.ImageView."""
        t0 = time.perf_counter()
        t = img.sec + 1e-9 * img.nanosec
        header = Header(stamp=Time(sec=img.sec, nanosec=img.nanosec), frame_id=img.frame_id)
        gray, reason = None, ""
        try:
            K = check_intrinsics(np.array(info.k, dtype=float))
            gray = image_to_gray(img.encoding, img.height, img.width, img.step, img.data)
            D = np.array(info.d, dtype=float) if self.p["undistort"] and len(info.d) else None
            corners = self.extractor.extract(gray, K, D, (info.width, info.height))
            ids = np.zeros(len(corners))
            if self.board:                  # (corners, point ids): the id in z
                corners, ids = corners
        except FeatureError as exc:
            self.warn("warning", str(exc).split(" (")[0], f"frame at t = {t:.3f} s: {exc}")
            corners, reason = (), str(exc)
        except Exception as exc:            # never die on a frame
            self.warn("error", type(exc).__name__, f"frame at t = {t:.3f} s: unexpected "
                      f"{type(exc).__name__}: {exc}")
            corners, reason = (), f"{type(exc).__name__}: {exc}"
        out = PolygonStamped()              # no points: explicit "no valid tag"
        out.header = header
        out.polygon.points = [Point32(x=float(u), y=float(v), z=float(i))
                              for (u, v), i in zip(corners, ids)] if len(corners) else []
        self.pub.publish(out)
        if self.pub_debug is not None:
            self._publish_debug(header, gray, corners, reason)
        if not out.polygon.points:
            return
        self.processed += 1
        self.proc_ms.append((time.perf_counter() - t0) * 1e3)
        if len(self.proc_ms) > 1000:
            del self.proc_ms[:500]

    def on_shutdown(self):
        """One line: frames with the tag, where they were found, the processing time."""
        c = self.extractor.counts
        ms = f", processing p50 {float(np.median(self.proc_ms)):.2f} ms" if self.proc_ms else ""
        print(f"[feature_node] {self.processed} frames with the tag; found in the detection "
              f"window {c['window']}, searched in the whole image {c['full']}{ms}",
              flush=True)

    # -- debug image (off by default) ------------------------------------------------------
    def _setup_debug(self, p):
        self.pub_debug = None
        if not p["debug_image"]:
            return
        if not p["debug_image_rate_hz"] > 0:
            raise ConfigError(f"parameter debug_image_rate_hz = {p['debug_image_rate_hz']}: "
                              f"must be > 0")
        from std_msgs.msg import String
        from clhbvs_ros.lib.paths import resolve_config
        from clhbvs_ros.vision.reference import load_reference, ReferenceError
        self.debug_refs = {}
        for f in (f for f in p["reference_files"] if f):
            try:
                ref = load_reference(resolve_config(f))
            except ReferenceError as exc:
                raise ConfigError(f"parameter reference_files: {exc}") from None
            self.debug_refs[ref.name] = ref
        self.debug_active = next(iter(self.debug_refs.values()), None)
        self.debug_last_ns = None
        self.pub_debug = self.create_publisher(Image, p["debug_image_topic"], reliable(2))
        self.create_subscription(String, p["reference_topic"], self._on_reference, reliable(10))

    def _on_reference(self, msg):
        ref = self.debug_refs.get(msg.data)
        if ref is None and self.debug_refs:
            self.warn("warning", "debug_ref", f"{self.p['reference_topic']}: reference "
                      f"{msg.data!r} is none of reference_files ({sorted(self.debug_refs)}): "
                      f"the debug image shows no reference corners")
        self.debug_active = ref

    def _publish_debug(self, header, gray, corners, reason):
        """Annotate and publish, at most debug_image_rate_hz, only with a subscriber."""
        now = stamp_ns(header.stamp)
        period = 1e9 / self.p["debug_image_rate_hz"]
        if gray is None or self.pub_debug.get_subscription_count() == 0 or (
                self.debug_last_ns is not None and 0 <= now - self.debug_last_ns < period):
            return
        self.debug_last_ns = now
        from clhbvs_ros.vision.debug_image import annotate
        ref = self.debug_active
        try:
            rgb = annotate(gray, corners, None if ref is None else ref.pixels,
                           "" if ref is None else ref.name, int(self.p["feature_index"]),
                           f"{self.p['tag_family']} id {self.p['tag_id']}", reason)
        except Exception as exc:            # never die on a debug view
            self.warn("error", "debug_image", f"debug image not drawn: {exc}")
            return
        msg = Image()
        msg.header = header
        msg.height, msg.width = rgb.shape[:2]
        msg.encoding = "rgb8"
        msg.step = rgb.shape[1] * 3
        msg.data = rgb.tobytes()
        self.pub_debug.publish(msg)


def main(args=None):
    """Entry point (``ros2 run clhbvs_ros feature_node``)."""
    run("feature_node", FeatureNode, PARAMETERS, args)


if __name__ == "__main__":
    main()
