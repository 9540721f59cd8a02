"""Messages of the learned scene (Remark 4) and its RViz / Foxglove markers.

Everything is published in the base frame {B} (``base_frame``: panda_link0 / fr3_link0):

* corners: geometry_msgs/PolygonStamped, Q1..Q4 reconstructed in {B} [m];
* plane: geometry_msgs/Vector3Stamped, the unit normal b_n in {B} (pointing away from the
  camera), and std_msgs/Float64, b_d [m], with ``b_n^T b_x = b_d`` on the plane;
* markers: visualization_msgs/MarkerArray (namespaces ``estimated_tag``, ``b_x_hat``,
  ``b_x_hat_uncertainty``, ``true_tag``, ``camera``).

The uncertainty ellipsoid of b_x_hat is the 3-sigma ellipsoid of
``Cov ~= sigma^2 z^2 T Psi^-1`` (:func:`estimate_covariance`): with pixel noise sigma per
coordinate the linear residual of eq. (9) has a standard deviation of about z sigma per
row, every image stands for its frame period T in Psi, and the least-squares solution
``Psi^-1 int(Phi y)`` then has that covariance.
"""

import numpy as np
from geometry_msgs.msg import Point, Point32, PolygonStamped, Vector3Stamped
from std_msgs.msg import ColorRGBA, Float64
from visualization_msgs.msg import Marker, MarkerArray

from clhbvs_ros.core.cl_hbvs import CLHBVSLaw

ESTIMATED = (0.1, 0.8, 0.1, 1.0)
TRUE = (0.9, 0.1, 0.1, 0.8)
ESTIMATE = (1.0, 0.6, 0.0, 1.0)
CAMERA = (0.2, 0.4, 1.0, 1.0)


def estimate_covariance(Psi, sigma_px, frame_period_s, z_m):
    """Covariance [m^2] of b_x_hat from Psi (eq. 29 or the information memory), or None.

    ``sigma_px^2 z_m^2 frame_period_s Psi^-1``; None while Psi is not positive definite.
    ``z_m`` is the typical depth of Q in the images of Psi (for the information memory,
    whose samples are weighted by z_bar^2 / z^2, the weights' scale z_bar).
    """
    Psi = np.asarray(Psi, dtype=float)
    lam = np.linalg.eigvalsh(0.5 * (Psi + Psi.T))
    if not lam[0] > 1e-12 * max(lam[-1], 1e-300):
        return None
    return (sigma_px * z_m) ** 2 * frame_period_s * np.linalg.inv(Psi)


def scene_messages(stamp, base_frame, scene):
    """(PolygonStamped corners, Vector3Stamped normal, Float64 b_d) of a Scene in {B}."""
    poly = PolygonStamped()
    poly.header.stamp = stamp
    poly.header.frame_id = base_frame
    poly.polygon.points = [Point32(x=float(x), y=float(y), z=float(z)) for x, y, z in scene.b_x]
    n = Vector3Stamped()
    n.header.stamp = stamp
    n.header.frame_id = base_frame
    n.vector.x, n.vector.y, n.vector.z = (float(v) for v in scene.b_n)
    return poly, n, Float64(data=float(scene.b_d))


def _marker(stamp, base_frame, ns, kind, colour, scale):
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = base_frame
    m.ns, m.id, m.type, m.action = ns, 0, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = scale
    m.color = ColorRGBA(r=colour[0], g=colour[1], b=colour[2], a=colour[3])
    m.frame_locked = False
    return m


def _points(xs):
    return [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in xs]


def _quaternion(R):
    """(w, x, y, z) of a rotation matrix (Shepperd)."""
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = np.copysign(np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    return w, x, y, z


def scene_markers(stamp, base_frame, scene=None, x_hat=None, covariance=None,
                  camera=None, true_corners=None):
    """Build the MarkerArray of the learned scene; every marker's frame is ``base_frame``.

    Parameters
    ----------
    scene : reconstructed :class:`~clhbvs_ros.core.reconstruction.Scene` or None.
    x_hat : (3,) b_x_hat [m] or None.
    covariance : (3, 3) covariance of b_x_hat [m^2] or None (no ellipsoid).
    camera : (b_R_c, b_t_c) pose of the camera in {B} or None.
    true_corners : (N, 3) true corners in {B} (simulation) or None.

    """
    out = MarkerArray()
    if scene is not None:
        quad = _marker(stamp, base_frame, "estimated_tag", Marker.LINE_STRIP, ESTIMATED,
                       (0.003, 0.0, 0.0))
        quad.points = _points(np.vstack([scene.b_x, scene.b_x[:1]]))
        out.markers.append(quad)
        pts = _marker(stamp, base_frame, "estimated_tag", Marker.SPHERE_LIST, ESTIMATED,
                      (0.01, 0.01, 0.01))
        pts.id = 1
        pts.points = _points(scene.b_x)
        out.markers.append(pts)
    if x_hat is not None:
        m = _marker(stamp, base_frame, "b_x_hat", Marker.SPHERE, ESTIMATE, (0.012,) * 3)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in x_hat)
        out.markers.append(m)
        if covariance is not None:
            lam, U = np.linalg.eigh(0.5 * (covariance + covariance.T))
            if np.linalg.det(U) < 0:
                U[:, 0] = -U[:, 0]
            e = _marker(stamp, base_frame, "b_x_hat_uncertainty", Marker.SPHERE,
                        ESTIMATE[:3] + (0.35,),
                        tuple(float(v) for v in 6.0 * np.sqrt(np.maximum(lam, 0.0))))
            e.pose.position = m.pose.position
            q = e.pose.orientation
            q.w, q.x, q.y, q.z = (float(v) for v in _quaternion(U))
            out.markers.append(e)
    if true_corners is not None:
        tc = np.asarray(true_corners, dtype=float)
        t = _marker(stamp, base_frame, "true_tag", Marker.LINE_STRIP, TRUE, (0.002, 0.0, 0.0))
        t.points = _points(np.vstack([tc, tc[:1]]))
        out.markers.append(t)
    if camera is not None:
        b_R_c, b_t_c = camera
        a = _marker(stamp, base_frame, "camera", Marker.ARROW, CAMERA, (0.008, 0.016, 0.02))
        a.points = _points([b_t_c, b_t_c + 0.1 * b_R_c[:, 2]])       # optical axis, 10 cm
        out.markers.append(a)
        f = _marker(stamp, base_frame, "camera", Marker.LINE_LIST, CAMERA, (0.002, 0.0, 0.0))
        f.id = 1
        c = [b_t_c + b_R_c @ np.array([sx * 0.04, sy * 0.03, 0.06])
             for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        f.points = _points([p for k in range(4) for p in (b_t_c, c[k], c[k], c[(k + 1) % 4])])
        out.markers.append(f)
    return out


PARAMETERS = {
    "publish_scene": (True, "publish the Remark 4 reconstruction of every applied measurement "
                      "on /clhbvs/scene/{corners,plane_normal,plane_offset} (base_frame)"),
    "publish_markers": (False, "publish /clhbvs/markers (visualization_msgs/MarkerArray in "
                        "base_frame: estimated tag, b_x_hat and its uncertainty, true tag "
                        "in simulation, camera)"),
    "markers_rate_hz": (5.0, "at most this many marker arrays per second of image stamps"),
    "marker_pixel_noise_px": (0.1, "pixel noise sigma [px] that scales the b_x_hat "
                              "uncertainty ellipsoid"),
    "tag_side_m": (0.0, "the tag's known side [m] for the calibration health check "
                   "(/clhbvs/calibration_health); 0: unknown, only the learned point's drift"),
    "health_scale_tolerance": (0.01, "calibration health: flag a reconstructed tag side "
                               "this far from tag_side_m (relative)"),
    "health_drift_tolerance_m": (0.002, "calibration health: flag the learned point moving "
                                 "this far between reference segments [m]"),
    "health_rate_hz": (1.0, "at most this many /clhbvs/calibration_health messages per "
                       "second of image stamps"),
}


class ScenePublisher:
    """The controller's Remark 4 outputs: one reconstruction per applied measurement.

    ``node`` is the controller node, ``p`` its parameters (PARAMETERS above plus
    ``base_frame``), ``qos`` a QoS profile.
    """

    def __init__(self, node, p, qos, warn):
        self.p = p
        self.warn = warn
        self.base = p["base_frame"]
        if not p["markers_rate_hz"] > 0 or not p["marker_pixel_noise_px"] > 0:
            from clhbvs_ros.nodes.params import ConfigError
            raise ConfigError(f"parameters markers_rate_hz = {p['markers_rate_hz']} and "
                              f"marker_pixel_noise_px = {p['marker_pixel_noise_px']} must "
                              f"be > 0")
        self.pub_corners = self.pub_normal = self.pub_offset = self.pub_markers = None
        if p["publish_scene"]:
            self.pub_corners = node.create_publisher(PolygonStamped, "/clhbvs/scene/corners",
                                                     qos)
            self.pub_normal = node.create_publisher(Vector3Stamped,
                                                    "/clhbvs/scene/plane_normal", qos)
            self.pub_offset = node.create_publisher(Float64, "/clhbvs/scene/plane_offset", qos)
        self.true_corners = None
        self.last_marker_t = None
        self.last_t = None
        self.period_s = None
        if p["publish_markers"]:
            from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
            from std_msgs.msg import String
            self.pub_markers = node.create_publisher(MarkerArray, "/clhbvs/markers", qos)
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            node.create_subscription(String, "/ground_truth/scenario", self._on_truth, latched)
        self.scene = None
        from diagnostic_msgs.msg import DiagnosticArray
        from clhbvs_ros.core.health import CalibrationHealth
        self.health = CalibrationHealth(p["tag_side_m"], p["health_scale_tolerance"],
                                        drift_tolerance_m=p["health_drift_tolerance_m"])
        self.pub_health = node.create_publisher(DiagnosticArray, "/clhbvs/calibration_health",
                                                qos)
        self.last_health_t = None

    def _publish_health(self, stamp, t_img):
        """/clhbvs/calibration_health: WARN naming the failed checks, or OK."""
        if self.last_health_t is not None and \
                0 <= t_img - self.last_health_t < 1.0 / max(self.p["health_rate_hz"], 1e-9):
            return
        self.last_health_t = t_img
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        problems = self.health.problems()
        st = DiagnosticStatus(name="clhbvs/calibration_health", hardware_id="camera_mount")
        st.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        st.message = "; ".join(problems) if problems else \
            "learned tag has the known side and shape; learned point steady"
        st.values = [KeyValue(key=k, value=v) for k, v in self.health.values()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = stamp
        arr.header.frame_id = self.base
        self.pub_health.publish(arr)

    def _on_truth(self, msg):
        """Keep the true tag of a simulated run (sim_bridge's /ground_truth/scenario JSON)."""
        import json
        try:
            info = json.loads(msg.data)
            c = np.asarray(info["corners_world"], dtype=float).reshape(-1, 3)
            if np.all(np.isfinite(c)):
                self.true_corners = c
        except (ValueError, KeyError, TypeError):
            self.warn("warning", "gt_json", "/ground_truth/scenario is not the bridge's JSON: "
                      "no true tag marker")

    def on_measurement(self, stamp, t_img, K, pixels, feature_index, x_hat, R_tilde, n_r,
                       mount, kin_img, memory, reference=None):
        """Reconstruct from one applied image and publish; never raises."""
        from clhbvs_ros.core.learning_law import ie_reached
        from clhbvs_ros.core.reconstruction import reconstruct, ReconstructionError
        if self.last_t is not None and t_img > self.last_t:
            self.period_s = t_img - self.last_t
        self.last_t = t_img
        try:
            c_R_b, c_t_b = mount.world_in_camera(kin_img.b_R_e, kin_img.b_t_e)
            if n_r is None:
                raise ReconstructionError("the reference file has no plane normal")
            scene = reconstruct(K, pixels, feature_index, x_hat, R_tilde, n_r, c_R_b, c_t_b)
        except (ReconstructionError, ValueError, np.linalg.LinAlgError) as exc:
            if ie_reached(memory):           # before IE b_x_hat may be anywhere: no warning
                self.warn("warning", "reconstruction", f"no Remark 4 reconstruction at "
                          f"t = {t_img:.3f} s: {exc}")
            return
        self.scene = scene
        if ie_reached(memory):               # b_x_hat learned: the scene must be the tag
            self.health.add(reference, scene.b_x, x_hat)
            self._publish_health(stamp, t_img)
        if self.pub_corners is not None:
            for pub, msg in zip((self.pub_corners, self.pub_normal, self.pub_offset),
                                scene_messages(stamp, self.base, scene)):
                pub.publish(msg)
        if self.pub_markers is None or (
                self.last_marker_t is not None
                and 0 <= t_img - self.last_marker_t < 1.0 / self.p["markers_rate_hz"]):
            return
        self.last_marker_t = t_img
        z_m = float(np.sqrt(memory.scale)) if getattr(memory, "ie", False) else \
            float(K[2] @ (c_R_b @ x_hat + c_t_b))
        cov = estimate_covariance(memory.Psi_e, self.p["marker_pixel_noise_px"],
                                  self.period_s or 1.0 / 30.0, z_m)
        b_R_c, b_t_c = mount.camera_in_world(kin_img.b_R_e, kin_img.b_t_e)
        self.pub_markers.publish(scene_markers(stamp, self.base, scene, x_hat, cov,
                                               (b_R_c, b_t_c), self.true_corners))


class SceneLaw(CLHBVSLaw):
    """The runtime's CL-HBVS law that also reconstructs the scene of every learned image.

    ``normals``: reference name -> n_r of its file; ``scene``: a :class:`ScenePublisher`
    (set by the node after its publishers exist).
    """

    def __init__(self, controller, references, feature_index, normals):
        super().__init__(controller, references, feature_index)
        self.normals = normals
        self.scene = None
        self.pending = []               # (measurement, b_x_hat, kinematics) learned this tick

    def learn(self, t, meas, kin_img, weight):
        """Add the learning sample (runtime); its Remark 4 scene waits for publish_scene."""
        super().learn(t, meas, kin_img, weight)
        if self.scene is not None:
            # as of now: b_x_hat (the tick's step (30) replaces the array, never changes
            # it) and what the scene reads of the memory (the step may drop window samples
            # from Psi_e in place, or freeze it)
            self.pending.append((meas, self.controller.x_hat, kin_img,
                                 _MemoryAt(self.controller.memory)))

    def publish_scene(self):
        """Reconstruct and publish the scene of each image learned this tick (Remark 4).

        An output only: the node calls it after the tick's command went out (on the ticks
        that learn it took 0.1-0.5 ms, which would delay their command), with the values
        of the learning moment (b_x_hat and the memory as then).
        """
        if not self.pending:
            return
        from builtin_interfaces.msg import Time
        pending, self.pending = self.pending, []
        c = self.controller
        for meas, x_hat, kin_img, memory in pending:
            sec, nsec = divmod(int(round(meas.t * 1e9)), 10**9)
            self.scene.on_measurement(Time(sec=sec, nanosec=nsec), meas.t, c.K,
                                      np.asarray(meas.points)[:, :2], self.fi, x_hat, meas.R,
                                      self.normals.get(meas.reference), c.mount, kin_img,
                                      memory, meas.reference)


class _MemoryAt:
    """What ScenePublisher.on_measurement reads of a learning memory, copied now.

    ``ie`` (None for the paper's memory: learning_law.ie_reached then looks at ``frozen``,
    ``lambda_min`` and ``rho``), ``scale`` and ``Psi_e``.
    """

    __slots__ = ("ie", "frozen", "lambda_min", "rho", "scale", "Psi_e")

    def __init__(self, memory):
        self.ie = getattr(memory, "ie", None)
        self.frozen = memory.frozen
        self.lambda_min = memory.lambda_min
        self.rho = memory.rho
        self.scale = getattr(memory, "scale", None)
        self.Psi_e = np.array(memory.Psi_e, dtype=float)
