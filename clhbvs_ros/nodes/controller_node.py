"""controller_node: the CL-HBVS torque controller (eqs. 25, 30) over ROS topics.

One torque command on /effort_controller/commands (std_msgs/Float64MultiArray, the
franka_ros2 effort forward-command controller's topic) per /joint_states message, computed
from the latest visual measurement (homography_node's /homography/transform and
/homography/points with the same stamp). The node only converts messages: the timing
logic (schedule, measurement queue and gates, pairing by capture time, holds, deferral,
time jumps, T_e from the first servoing tick, limits) is the ROS-free
:class:`~clhbvs_ros.core.runtime.ControllerRuntime`, which the offline simulator runs too.

Arming: the node starts disarmed (the safe torque: zero, or g(q) plus damping when the
robot does not add gravity; no learning; the schedule, T_e and the start-up ramp wait) and
arms on ~/arm (std_srvs/Trigger) or, with auto_arm, at the first measurement; ~/disarm and
SIGINT/SIGTERM ramp the command down to the safe torque. The state is on ~/state.

Safety: no or stale measurement, NaN/inf anywhere, or a bad joint state -> hold (damping,
plus g(q) when the robot does not add it), learning frozen; every command clamped to the
torque limits and rate limited per unit of robot time (joint-state stamps); each
transition logged once. See docs/nodes.md "controller_node".
"""

import dataclasses
import gc
import math
import os
import time

import numpy as np
import yaml
from geometry_msgs.msg import PointStamped, PolygonStamped, TransformStamped, Vector3Stamped
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from clhbvs_ros.core.arming import STOPPED
from clhbvs_ros.core.cl_hbvs import CLHBVSController, Gains
from clhbvs_ros.core.geometry import rotation_from_quaternion
from clhbvs_ros.core.learning_law import LearningLaw
from clhbvs_ros.core.limits import DTAU_MAX, TAU_MAX, TorqueLimiter
from clhbvs_ros.core.plant import GazFriction
from clhbvs_ros.core.robot_model import CameraMount
from clhbvs_ros.core.robot_watchdog import RobotWatchdog
from clhbvs_ros.core.runtime import ControllerRuntime
from clhbvs_ros.core.runtime_config import RuntimeConfig, WORKSPACE_BOX
from clhbvs_ros.lib.cdr import (CdrError, float64_multiarray, JointSelector, JointStateReader,
                                JointStateSerializer, Vector3Serializer)
from clhbvs_ros.nodes import scene_views
from clhbvs_ros.nodes.common import (ConfigError, declare, hand_eye_rotation, reliable,
                                     request_stop, ROBOT_PARAMETERS, robot_model, run,
                                     stamp_ns, Throttle)
from clhbvs_ros.lib.paths import check_writable, resolve_config
from clhbvs_ros.vision.reference import load_reference, ReferenceError

#: the runtime's defaults (core.runtime_config.RuntimeConfig): one definition
_RUNTIME = {f.name: f.default for f in dataclasses.fields(RuntimeConfig)}
_GAINS = Gains()                # the paper's gains (Section IV), core.cl_hbvs.Gains
PARAMETERS = {
    **ROBOT_PARAMETERS,         # joint_prefix, robot_model, ee_frame, flange_T_camera.R/.t
    "K_d": (_GAINS.K_d.tolist(), "joint damping gains of (25), each in "
            "(0, 1000] N m s/rad"),
    "K_p": (_GAINS.K_p.tolist(), "gains on e_v = [u~, v~, -ln(alpha)], each in (0, 1e4]"),
    "K_omega": (_GAINS.K_omega.tolist(), "gains on e_omega, each in (0, 1e4]"),
    "Gamma": (_GAINS.Gamma.tolist(), "learning rates of (30), each in (0, 1e3]"),
    "kappa": (_GAINS.kappa, "prediction-error weight of (30); 0 = Ad-HBVS"),
    "rho": (_GAINS.rho,
            "regularisation threshold of (31); also the excitation Psi_e needs to freeze"),
    "T_e": (_GAINS.T_e, "Psi_e freezes this long after the first servoing tick (29), once "
            "lambda_min(Psi_e) >= rho [s]"),
    "tau_d": (_GAINS.tau_d, "window of Psi_o [s]"),
    "x_hat0": ([1.0, 0.5, 0.5], "initial estimate of Q in the base frame [m] (inside "
               "workspace_box)"),
    "workspace_box": (list(WORKSPACE_BOX), "b_x_hat is kept in this box "
                      "[x_min, x_max, y_min, y_max, z_min, z_max] [m]"),
    "feature_index": (_RUNTIME["feature_index"], "which point is Q (0 = Q1)"),
    "gravity_compensated_by_robot": (True, "true: omit g(q) (franka_ros2, sim_bridge default); "
                                     "false: include it as in (25)"),
    "reference_files": (["reference_pose_1.yaml", "reference_pose_2.yaml",
                         "reference_pose_3.yaml"], "reference pose files (relative: in "
                        "share/clhbvs_ros/config)"),
    "reference_sequence": (["pose1", "pose2", "pose3", "pose2"], "references in order"),
    "switch_period_s": (_RUNTIME["switch_period_s"],
                        "time per reference [s]; 0: stay on the first (else >= 0.1)"),
    "switch_ramp_s": (_RUNTIME["switch_ramp_s"],
                      "at the start of servoing, after a reference switch and after "
                      "every hold, ramp K_p and K_omega from 0 to their values over this time "
                      "[s] (0: the paper's step)"),
    "latency_compensation": (True, "propagate each measurement from its capture time to now "
                             "with the robot's kinematics (core.latency; exact once z_hat is "
                             "exact); false: the paper's zero-order hold"),
    "friction_compensation": (False, "add the Gaz 2019 friction model of the Panda at the "
                              "measured velocity to the command (core.plant.GazFriction)"),
    "reference_topic": ("/clhbvs/reference", "where the active reference is announced"),
    "measurement_timeout_s": (_RUNTIME["measurement_timeout_s"],
                              "hold when the latest measurement is older [s]"),
    "time_jump_s": (_RUNTIME["time_jump_s"],
                    "a joint-state stamp this far from the previous one (either way), "
                    "or not newer, is held until stamp_confirm states confirm it; a "
                    "confirmed jump back restarts the time base (simulator reset) [s]"),
    "stamp_confirm": (_RUNTIME["stamp_confirm"],
                      "consecutive joint states that confirm a time jump"),
    "vision_delay_s": (_RUNTIME["vision_delay_s"],
                       "> 0: apply each image's measurement exactly this long after its "
                       "capture, waiting for it if needed (deterministic lockstep runs)"),
    "vision_wait_timeout_s": (_RUNTIME["vision_wait_timeout_s"],
                              "longest wall wait for one frame's measurement "
                              "(vision_delay_s > 0) [s]"),
    "alpha_range": (list(_RUNTIME["alpha_range"]),
                    "accepted depth ratio alpha = z_r / z of Q [min, max]"),
    "max_innovation_px": (_RUNTIME["max_innovation_px"],
                          "largest jump of Q's pixel between consecutive accepted "
                          "measurements [px] (the fourth consecutive jump starts a new track)"),
    "max_innovation_log_alpha": (_RUNTIME["max_innovation_log_alpha"],
                                 "largest jump of ln(alpha) between consecutive accepted "
                                 "measurements"),
    "max_innovation_rot_rad": (_RUNTIME["max_innovation_rot_rad"],
                               "largest turn of R_tilde between consecutive accepted "
                               "measurements [rad]"),
    "tau_max": (TAU_MAX.tolist(), "torque limits [N m], at most the robot's "
                "(87/87/87/87/12/12/12)"),
    "dtau_max": (DTAU_MAX.tolist(), "torque-rate limits [N m/s], at most 1000; applied per "
                 "command as one 1 ms step"),
    "persistence_file": ("", "save x_hat and the frozen Psi_e here on shutdown; load at start"),
    "diagnostics_every": (10, "publish diagnostics every N commands"),
    "commands_topic": ("/effort_controller/commands", "output torques"),
    "joint_states_topic": ("/joint_states", "input joint states (franka/joint_states on "
                           "franka_ros2: the 1 kHz broadcaster, not the 30 Hz republish)"),
    "camera_info_topic": ("/camera/color/camera_info", "input camera info (K, frame times)"),
    "transform_topic": ("/homography/transform", "input R_tilde (homography_node)"),
    "points_topic": ("/homography/points", "input u, v, alpha per point (homography_node)"),
    "base_frame": ("panda_link0", "frame id of x_hat"),
    "robot_silence_s": (0.1, "no joint state for this long (wall) while commanding: the robot "
                        "is silent - publish one zero torque and stop commanding until it is "
                        "back (franka_ros2 holds the last command forever) [s]"),
    "robot_frozen_s": (0.2, "joint states bit-identical for this long (wall) while commanding "
                       "more than 0.05 N m: the robot has stopped (franka_hardware after a "
                       "reflex) - one zero torque, no commands until they change; 0: off [s]"),
    "auto_arm": (False, "false: start disarmed and wait for ~/arm (a real robot); true: arm "
                 "at the first tick a measurement is due (simulation, "
                 "config/controller_node.yaml)"),
    "torque_scale": (1.0, "scale of tau_max and of the law's output (without g(q)), in (0, 1] "
                     "(a first run on a real arm: 0.3)"),
    "executor": ("events", "rclpy executor: events (rclpy.experimental.EventsExecutor, "
                 "lower latency at 1 kHz) or single_threaded"),
    "learning_law": ("paper", "paper (eq. 30) or ie_hold: after IE the estimate drops the "
                     "gradient term and keeps learning from every image (docs/design.md)"),
    "gradient_weight": (0.0, "ie_hold: weight w in [0, 1] of Gamma Y dq in the estimate "
                        "after IE"),
    "information_memory": (True, "ie_hold: add every image after IE to Psi, weighted by "
                           "1 / z^2 (false: the paper's frozen Psi_e)"),
    "adaptive_correction": (True, "ie_hold: the torque uses x_hat + the paper's gradient "
                            "excursion (the paper's closed loop); false: x_hat itself"),
    **scene_views.PARAMETERS,
}
READ_ONLY = {"joint_prefix", "robot_model", "ee_frame", "flange_T_camera.R",
             "flange_T_camera.t", "gravity_compensated_by_robot", "commands_topic",
             "joint_states_topic", "camera_info_topic", "transform_topic", "points_topic",
             "executor", "auto_arm", "torque_scale"}
#: ROS ranges of the scalar parameters (ParameterDescriptor, enforced at start)
RANGES = {"kappa": (0.0, 1e6), "rho": (1e-12, 1e12), "T_e": (1e-3, 1e6), "tau_d": (1e-3, 1e6),
          "feature_index": (0, 99), "switch_period_s": (0.0, 1e6), "switch_ramp_s": (0.0, 60.0),
          "measurement_timeout_s": (1e-3, 10.0), "time_jump_s": (1e-2, 1e6),
          "stamp_confirm": (1, 1000), "vision_delay_s": (0.0, 1.0),
          "vision_wait_timeout_s": (1e-3, 60.0), "max_innovation_px": (1.0, 1e5),
          "max_innovation_log_alpha": (1e-3, 10.0), "max_innovation_rot_rad": (1e-3, 3.1416),
          "diagnostics_every": (1, 100000),
          "gradient_weight": (0.0, 1.0), "torque_scale": (0.0, 1.0),
          "markers_rate_hz": (1e-3, 1000.0),
          "marker_pixel_noise_px": (1e-6, 100.0)}


def _vector(p, name, n, lo=-math.inf, hi=math.inf, open_lo=False):
    """Parameter ``name`` as n finite numbers in [lo, hi] ((lo, hi] if open_lo), or refuse."""
    v = np.asarray(p[name], dtype=float).ravel()
    if v.size != n:
        raise ConfigError(f"parameter {name} = {list(p[name])}: expected {n} numbers")
    for i, x in enumerate(v):
        if not (math.isfinite(x) and (x > lo if open_lo else x >= lo) and x <= hi):
            raise ConfigError(f"parameter {name} = {v.tolist()}: {name}[{i}] = {x} is outside "
                              f"{'(' if open_lo else '['}{lo:g}, {hi:g}]")
    return v


class ControllerNode(Node):
    """Message conversion around :class:`~clhbvs_ros.core.runtime.ControllerRuntime`."""

    spin_in_cpp = True      # nodes.common._spin: the EventsExecutor's C++ loop dispatches

    def __init__(self):
        super().__init__("controller_node")
        p = declare(self, PARAMETERS, read_only=READ_ONLY, ranges=RANGES)
        self.p = p
        self.log = self.get_logger()
        self.warn = Throttle(self.log)
        self._configure(p)
        n = 7
        self.names = [f"{p['joint_prefix']}joint{i}" for i in range(1, n + 1)]
        self.joints = JointSelector(self.names)   # where our joints are in the message
        self.deferred = None                      # (t, q, dq, stamp) waiting for vision
        self.pending = {}                         # stamp -> [transform, points] halves
        self.ticks = 0
        self.tick_us = []
        self.delay_mode = p["vision_delay_s"] > 0
        self._diagnostics_every = p["diagnostics_every"]
        self.pub_cmd = self.create_publisher(Float64MultiArray, p["commands_topic"], reliable(10))
        self.pub_ref = self.create_publisher(String, p["reference_topic"], reliable(10))
        # relative names: /clhbvs/* without a namespace, /NS/clhbvs/* in one
        self.pub_ev = self.create_publisher(Vector3Stamped, "clhbvs/e_v", reliable(10))
        self.pub_ew = self.create_publisher(Vector3Stamped, "clhbvs/e_omega", reliable(10))
        self.pub_x = self.create_publisher(PointStamped, "clhbvs/x_hat", reliable(10))
        self.pub_s = self.create_publisher(JointState, "clhbvs/scalars", reliable(10))
        # the arming state, latched: a late subscriber (the recorder, run_robot.sh) gets it
        self.pub_state = self.create_publisher(String, "~/state", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.create_service(Trigger, "~/arm", self.on_arm)
        self.create_service(Trigger, "~/disarm", self.on_disarm)
        self._stopping = False                    # SIGINT/SIGTERM seen: ramping down
        self._t_wall_cmd = None                   # wall time of the last command
        # run(): on SIGINT/SIGTERM the executor goes on this long (the ramp down on the
        # robot's joint states; ended as soon as the command is safe)
        self.drain_s = 1.0
        self.rt.law.scene = scene_views.ScenePublisher(self, p, reliable(10), self.warn)
        # raw: the 1 kHz path parses the CDR bytes itself (clhbvs_ros.lib.cdr)
        self.create_subscription(JointState, p["joint_states_topic"], self.on_joint_state,
                                 reliable(20), raw=True)
        self.create_subscription(TransformStamped, p["transform_topic"], self.on_transform,
                                 reliable(10))
        self.create_subscription(PolygonStamped, p["points_topic"], self.on_points,
                                 reliable(10))
        self.create_subscription(CameraInfo, p["camera_info_topic"], self.on_info,
                                 reliable(10))
        self._reader = JointStateReader()
        # diagnostics, serialized here (cdr.py): the same bytes as rclpy's, a tenth the time
        self._ser_vec = Vector3Serializer("")
        self._ser_x = Vector3Serializer(p["base_frame"])
        self._ser_scalars = JointStateSerializer(SCALARS, "", (len(SCALARS), 0, 0))
        self._stamp = (0, 0)                      # (sec, nanosec) of the joint state in work
        self._publishers_seen = 1
        self._unnamed_since = {}                  # publisher count -> first seen unnamed
        # franka_ros2 applies the last command forever: a silent or stopped robot gets one
        # zero torque and no more commands (core.robot_watchdog)
        self.watchdog = RobotWatchdog(p["robot_silence_s"], p["robot_frozen_s"])
        # one 100 Hz timer for both checks: each timer is a wake-up of the executor
        self.create_timer(0.01, self._every_10_ms)
        # 0.1 s: a second command publisher that lives 0.1 s in the graph is seen
        self.create_timer(0.1, self._check_command_publishers)
        # every object of the start-up out of the garbage collector's way: its full
        # collections then do not walk rclpy, numpy and Pinocchio at 1 kHz (p99)
        gc.collect()
        gc.freeze()
        self.log.info(f"controller_node: kappa = {self.ctl.gains.kappa}, references "
                      f"{p['reference_sequence']} every {p['switch_period_s']} s, gravity "
                      f"{'by the robot' if self.robot_comp else 'in the command'}, "
                      f"torque_scale = {p['torque_scale']:g} (tau_max "
                      f"{np.round(self.limiter.tau_max, 3).tolist()} N m), "
                      + ("auto_arm: arms at the first measurement" if p["auto_arm"] else
                         f"disarmed: arm with {self.get_fully_qualified_name()}/arm"))
        self._publish_state()
        self._drain()

    # -- configuration -----------------------------------------------------------------
    def _configure(self, p):
        K_d = _vector(p, "K_d", 7, 0.0, 1000.0, open_lo=True)
        try:
            gains = Gains(K_d=K_d, K_p=_vector(p, "K_p", 3, 0.0, 1e4, open_lo=True),
                          K_omega=_vector(p, "K_omega", 3, 0.0, 1e4, open_lo=True),
                          Gamma=_vector(p, "Gamma", 3, 0.0, 1e3, open_lo=True),
                          kappa=float(p["kappa"]), rho=float(p["rho"]), T_e=float(p["T_e"]),
                          tau_d=float(p["tau_d"]))
        except ValueError as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"parameter {str(exc).replace('gain ', '')}") from None
        mount = CameraMount(hand_eye_rotation(p), _vector(p, "flange_T_camera.t", 3, -1.0, 1.0))
        self.robot = robot_model(p)
        if p["executor"] not in ("events", "single_threaded"):
            raise ConfigError(f"parameter executor = {p['executor']!r}: must be 'events' or "
                              f"'single_threaded'")
        self.executor_kind = p["executor"]
        period = p["switch_period_s"]
        if 0 < period < 0.1:
            raise ConfigError(f"parameter switch_period_s = {period}: must be 0 (stay on the "
                              f"first reference) or >= 0.1")
        tau_max = _vector(p, "tau_max", 7, 0.0, math.inf, open_lo=True)
        for i in range(7):
            if tau_max[i] > TAU_MAX[i]:
                raise ConfigError(f"parameter tau_max = {tau_max.tolist()}: tau_max[{i}] = "
                                  f"{tau_max[i]} exceeds the robot's limit {TAU_MAX[i]:g} N m")
        scale = float(p["torque_scale"])
        if not 0.0 < scale <= 1.0:
            raise ConfigError(f"parameter torque_scale = {scale}: must be in (0, 1]")
        dtau_max = _vector(p, "dtau_max", 7, 0.0, float(DTAU_MAX.max()), open_lo=True)
        alpha_range = _vector(p, "alpha_range", 2, 0.0, math.inf, open_lo=True)
        if not alpha_range[0] < 1.0 < alpha_range[1]:
            raise ConfigError(f"parameter alpha_range = {alpha_range.tolist()}: expected "
                              f"[min, max] with min < 1 < max")
        box = _vector(p, "workspace_box", 6, -100.0, 100.0)
        if np.any(box[0::2] >= box[1::2]):
            raise ConfigError(f"parameter workspace_box = {box.tolist()}: each min must be "
                              f"below its max")
        x_hat0 = _vector(p, "x_hat0", 3)
        try:
            self._check_in_box("x_hat0", x_hat0, box)
        except ValueError as exc:
            raise ConfigError(f"parameter {exc}") from None
        self.box = box
        self.refs = {}
        for f in p["reference_files"]:
            try:
                ref = load_reference(resolve_config(f))
            except ReferenceError as exc:
                raise ConfigError(f"parameter reference_files: {exc}") from None
            self.refs[ref.name] = ref
        for name in p["reference_sequence"]:
            if name not in self.refs:
                raise ConfigError(f"parameter reference_sequence names {name!r}, which is in "
                                  f"none of reference_files ({sorted(self.refs)})")
        if not p["reference_sequence"]:
            raise ConfigError("parameter reference_sequence is empty")
        fi = int(p["feature_index"])
        if not 0 <= fi < min(r.pixels.shape[0] for r in self.refs.values()):
            raise ConfigError(f"parameter feature_index = {fi} is not a point index")
        self.robot_comp = bool(p["gravity_compensated_by_robot"])
        # no control law before a valid CameraInfo: K is set from it (runtime.camera_info)
        try:
            law = LearningLaw(p["learning_law"], p["gradient_weight"], p["information_memory"],
                              p["adaptive_correction"])
        except ValueError as exc:
            raise ConfigError(f"parameter {exc}") from None
        self.ctl = CLHBVSController(np.eye(3), mount, gains, x_hat0,
                                    gravity_in_command=not self.robot_comp, learning_law=law)
        pixels = {name: ref.pixels for name, ref in self.refs.items()}
        cfg = RuntimeConfig(
            reference_sequence=tuple(p["reference_sequence"]), K_d=gains.K_d,
            switch_period_s=float(period), switch_ramp_s=float(p["switch_ramp_s"]),
            measurement_timeout_s=float(p["measurement_timeout_s"]),
            time_jump_s=float(p["time_jump_s"]), stamp_confirm=int(p["stamp_confirm"]),
            vision_delay_s=float(p["vision_delay_s"]),
            vision_wait_timeout_s=float(p["vision_wait_timeout_s"]), feature_index=fi,
            alpha_range=(float(alpha_range[0]), float(alpha_range[1])),
            max_innovation_px=float(p["max_innovation_px"]),
            max_innovation_log_alpha=float(p["max_innovation_log_alpha"]),
            max_innovation_rot_rad=float(p["max_innovation_rot_rad"]), workspace_box=box,
            gravity_in_command=not self.robot_comp, ramp_at_start=True,
            arming="auto" if p["auto_arm"] else "service", torque_scale=scale)
        self.limiter = TorqueLimiter(tau_max * scale, dtau_max)
        normals = {name: ref.normal for name, ref in self.refs.items()}
        # K of the latency compensation comes with the first valid CameraInfo
        self.rt = ControllerRuntime.build(
            cfg, scene_views.SceneLaw(self.ctl, pixels, fi, normals), self.robot, pixels,
            self.limiter, latency_mount=mount if p["latency_compensation"] else None,
            feedforward=GazFriction().torque if p["friction_compensation"] else None)
        self.persist = p["persistence_file"]
        for path in (self.persist, self.persist + ".tmp") if self.persist else ():
            try:                                  # saved at shutdown: checked now
                check_writable(path)
            except ValueError as exc:
                raise ConfigError(f"parameter persistence_file = {self.persist!r}: {exc}; "
                                  f"x_hat and the learning memory could not be saved") \
                    from None
        if self.persist and os.path.isfile(self.persist):
            self._load_persistence()

    def _memory_of(self):
        """Return what the persisted x_hat and memory are of: Q, the arm, its camera."""
        p = self.p
        return {k: p[k] if isinstance(p[k], (str, int)) else [float(v) for v in p[k]]
                for k in ("feature_index", "robot_model", "ee_frame", "flange_T_camera.R",
                          "flange_T_camera.t")}

    @staticmethod
    def _check_in_box(what, x, box):
        for i in range(3):
            if not (math.isfinite(x[i]) and box[2 * i] <= x[i] <= box[2 * i + 1]):
                raise ValueError(f"{what} = {np.asarray(x).tolist()}: {what}[{i}] = {x[i]} is "
                                 f"outside workspace_box [{box[2 * i]:g}, {box[2 * i + 1]:g}]")

    def _load_persistence(self):
        try:
            with open(self.persist, encoding="utf-8") as f:
                state = yaml.safe_load(f)
            if not isinstance(state, dict):
                raise ValueError("not a mapping")
            x = np.asarray(state["x_hat"], dtype=float).reshape(3)
            self._check_in_box("x_hat", x, self.box)
            saved_of = state.get("memory_of", self._memory_of())
            for k, v in self._memory_of().items():
                if saved_of.get(k) != v:
                    raise ValueError(f"saved for {k} = {saved_of.get(k)!r}, this controller "
                                     f"has {v!r}; not loaded")
            if state.get("memory") is not None:
                self.ctl.memory.load_state(state["memory"])
            self.ctl.x_hat = x
            self.ctl.x_hat0 = x.copy()
        except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
            raise ConfigError(f"parameter persistence_file = {self.persist!r}: cannot load "
                              f"it ({exc})") from None
        mem = self.ctl.memory
        what = f"the frozen learning memory (lambda_min {mem.lambda_min:.4g})" if mem.frozen \
            else "no learning memory"
        self.log.info(f"loaded x_hat = {np.round(x, 4).tolist()} and {what} from {self.persist}")

    def on_shutdown(self):
        """Ramp to the safe torque; save x_hat and the frozen memory when persistence is on.

        franka_ros2's forward controller applies the last command forever: the last one of
        a stopping controller is the safe torque (zero: the robot holds itself against
        gravity; g(q) where the robot does not add it), reached at the rate limit - on the
        robot's joint states while they come (run() spins drain_s more after the signal),
        else paced by the wall clock here.
        """
        if self.rt.state != STOPPED:
            self.rt.stop("shutting down")
            self._ramp_on_wall_clock()
        self._publish_state()
        self._drain()
        try:
            self.pub_cmd.wait_for_all_acked(Duration(seconds=0.5))
            self.pub_state.wait_for_all_acked(Duration(seconds=0.2))
        except Exception:                          # best effort: the node is going anyway
            pass
        if not self.persist:
            return
        mem = self.ctl.memory
        state = {"x_hat": self.ctl.x_hat.tolist(),
                 "memory": mem.state() if mem.frozen else None, "memory_of": self._memory_of()}
        tmp = self.persist + ".tmp"
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                yaml.safe_dump(state, f)
            os.replace(tmp, self.persist)
        except OSError as exc:
            self.log.error(f"parameter persistence_file = {self.persist!r}: cannot save "
                           f"({exc.strerror}); x_hat and the learning memory are lost")
            return
        what = " and the frozen learning memory" if mem.frozen else \
            " (the learning memory was not frozen: not saved)"
        self.log.info(f"saved x_hat to {self.persist}{what}")

    # -- arming ----------------------------------------------------------------------------
    def on_arm(self, request, response):
        """~/arm (std_srvs/Trigger): arm, or refuse with the reason in one line."""
        ok, msg = self.rt.arm(f"{self.get_fully_qualified_name()}/arm called")
        response.success, response.message = ok, msg
        if not ok:
            self.log.warning(f"arm refused: {msg}")
        self._publish_state()
        self._drain()
        return response

    def on_disarm(self, request, response):
        """~/disarm (std_srvs/Trigger): ramp the command down to the safe torque."""
        ok, msg = self.rt.disarm(f"{self.get_fully_qualified_name()}/disarm called")
        response.success, response.message = ok, msg
        self._publish_state()
        self._drain()
        return response

    def _publish_state(self):
        rt = self.rt
        if rt.state_changed:
            rt.state_changed = False
            self.pub_state.publish(String(data=rt.state))

    def _check_stop(self):
        """After SIGINT/SIGTERM: start the ramp down; end the spin once it is done."""
        if not self._stopping and getattr(self, "stop_requested", False):
            self._stopping = True
            self.rt.stop("shutting down (SIGINT/SIGTERM)")
        if self._stopping:
            if self.watchdog.stopped is not None and self.rt.state != STOPPED:
                self._ramp_on_wall_clock()         # no joint states to ramp on
            if self.rt.state == STOPPED:
                self._publish_state()
                self._drain()
                request_stop(self)

    def _ramp_on_wall_clock(self):
        """Publish the ramp to the safe torque paced by the wall clock (1 ms per step).

        For when the robot's joint states do not come (shutdown, a silent or stopped robot).
        """
        rt = self.rt
        for _ in range(5000):                     # 87 N m at 1000 N m/s: 87 steps
            tau, reached = rt.safe_step(self._wall_dt())
            self.pub_cmd.publish(float64_multiarray(tau))
            self._t_wall_cmd = time.monotonic()
            if reached:
                break
            time.sleep(1e-3)
        self._publish_state()

    # -- logging -------------------------------------------------------------------------
    def _drain(self):
        """Log the runtime's events (transitions always, recurring ones throttled)."""
        events = self.rt.events
        for level, key, text in events:
            if key is not None:
                self.warn(level, key, text)
            elif level == "warning":
                self.log.warning(text)
            else:
                self.log.info(text)
        events.clear()

    def _check_command_publishers(self):
        """Say so when another node also publishes on the command topic."""
        topic = self.p["commands_topic"]
        n = self.count_publishers(topic)
        if n > 1 and n != self._publishers_seen:
            infos = self.get_publishers_info_by_topic(topic)
            unnamed = [i for i in infos if i.node_name in ("", "_NODE_NAME_UNKNOWN_")]
            now = time.monotonic()
            if (unnamed or len(infos) < n) and \
                    now - self._unnamed_since.setdefault(n, now) < 3.0:
                return      # discovery gives an endpoint before its node's name: look again
            self._unnamed_since.clear()
            others = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                      if i.node_name != self.get_name()]
            self.log.warning(f"{n} publishers on {topic}: another node also sends torques "
                             f"({', '.join(others) or 'unknown'}); the robot applies both "
                             f"streams interleaved")
        elif n <= 1 < self._publishers_seen:
            self.log.info(f"{topic}: this node is again the only publisher")
        self._publishers_seen = n

    # -- inputs ----------------------------------------------------------------------------
    def on_info(self, msg):
        """Take K and the image size; in vision_delay_s mode, note the frame's capture time."""
        rt = self.rt
        ok = rt.camera_info(msg.k, msg.width, msg.height)
        if ok and self.delay_mode:
            rt.announce_frame(stamp_ns(msg.header.stamp) * 1e-9)
        self._drain()

    def on_transform(self, msg):
        """First half of a measurement (R_tilde)."""
        self._pair(stamp_ns(msg.header.stamp), 0, msg)

    def on_points(self, msg):
        """Second half of a measurement (u, v, alpha per point); empty = invalid frame."""
        key = stamp_ns(msg.header.stamp)
        if not msg.polygon.points:             # the vision nodes found nothing in this frame
            self.pending.pop(key, None)
            self.rt.frame_lost(key * 1e-9)
            self._resume()
            return
        self._pair(key, 1, msg)

    def _pair(self, key, half, msg):
        entry = self.pending.setdefault(key, [None, None])
        entry[half] = msg
        if entry[0] is None or entry[1] is None:
            if len(self.pending) > 20:
                self.pending.pop(next(iter(self.pending)))
            return
        del self.pending[key]
        tf, pts = entry
        t_img = key * 1e-9
        q = tf.transform.rotation
        quat = (q.w, q.x, q.y, q.z)
        R = rotation_from_quaternion(quat)
        if R is None:
            self.warn("warning", "bad_quat", f"measurement at t = {t_img:.3f} s rejected: "
                      f"quaternion (w, x, y, z) = {list(quat)} is not a unit quaternion")
            self.rt.frame_lost(t_img)
        else:
            points = np.array([(p.x, p.y, p.z) for p in pts.polygon.points], dtype=float)
            self.rt.measurement(t_img, tf.child_frame_id, points, R)
        self._drain()
        self._resume()

    def _parse(self, raw):
        """(t, q, dq) of our joints from a serialized JointState, or raise ValueError."""
        try:
            sec, nanosec, blob, pos, vel = self._reader.read(raw)
            take = self.joints.update(raw, blob)    # JointNamesError: a ValueError
        except CdrError as exc:
            raise ValueError(f"unreadable joint state: {exc}") from None
        m = self.joints.n_names
        if len(pos) != m or len(vel) != m:
            raise ValueError(f"joint state has {m} names, {len(pos)} positions and "
                             f"{len(vel)} velocities")
        q = pos[take].copy()                        # writable copies (Pinocchio wants them)
        dq = vel[take].copy()
        if not math.isfinite(float(q @ q + dq @ dq)):
            raise ValueError(f"joint state has NaN/inf: q = {q.tolist()}, dq = {dq.tolist()}")
        return sec + 1e-9 * nanosec, q, dq, (sec, nanosec)

    # -- the tick --------------------------------------------------------------------------
    def on_joint_state(self, msg):
        """Compute and publish one command (see :meth:`_on_joint_state`).

        Any exception is caught here: one zero torque is published and the error logged.
        """
        try:
            self._on_joint_state(msg)
        except Exception as exc:                   # a bug must not leave a torque applied
            self.on_callback_error(exc)

    def on_callback_error(self, exc):
        """Handle an exception of a callback (also called by nodes.common's spin loop)."""
        self.warn("error", "callback_error", f"callback failed: {type(exc).__name__}: "
                  f"{exc}; one step toward the safe torque published")
        self._safe_step()

    def _wall_dt(self):
        """Return the wall time since the last command for the rate limit (<= 1 ms)."""
        last = self._t_wall_cmd
        return None if last is None else min(max(time.monotonic() - last, 0.0), 1e-3)

    def _safe_step(self):
        """Publish one step toward the safe torque, rate limited on the wall clock."""
        try:
            tau, _ = self.rt.safe_step(self._wall_dt())
        except Exception:                          # g(q) failed too: hold the last command
            tau = self.rt.tau
        self.pub_cmd.publish(float64_multiarray(tau))
        self._t_wall_cmd = time.monotonic()

    def _every_10_ms(self):
        """Timer: a deferred tick whose measurement came or timed out, then the watchdog."""
        try:
            self._check_deferred()
        finally:
            self._check_robot()             # also when the deferred tick failed
            self._check_stop()

    def _check_robot(self):
        """Timer: a silent robot (no joint state for robot_silence_s) stops commanding.

        Counted from the last joint state or its answer; while a joint state waits for a
        frame's measurement (vision_delay_s) the robot may wait for us as long as
        vision_wait_timeout_s more.
        """
        grace = 0.0 if self.deferred is None else self.rt.cfg.vision_wait_timeout_s
        why = self.watchdog.check(time.monotonic(), grace)
        if why:
            self.deferred = None                   # the zero torque answers it
            self._stop_commanding(why)

    def _stop_commanding(self, why):
        safe = "zero torque" if self.robot_comp else "g(q)"
        self.log.error(f"{why}: ramped to the safe torque ({safe}), no commands until the "
                       f"robot is back")
        self._ramp_on_wall_clock()

    def _on_joint_state(self, msg):
        """Compute and publish one command; never raises, never publishes NaN.

        With vision_delay_s > 0, a joint state whose due frame has not been measured yet is
        kept until the measurement arrives (or the frame's vision_wait_timeout_s passes): in
        lockstep the simulation waits for this command, so the run stays deterministic. A
        newer joint state answers a kept one first (the robot is not waiting).
        """
        t_start = time.perf_counter()
        try:
            state = self._parse(msg)
        except ValueError as exc:
            if self.watchdog.stopped is None:       # (its stamp unknown: one nominal step)
                self._send(self.rt.bad_joint_state(str(exc)))
            self._drain()
            return
        dog = self.watchdog
        now = time.monotonic()
        if dog.joint_state(now, state[1], state[2]):
            self.log.info("the robot is back (its joint states change again): commanding")
        why = dog.check(now)
        if why:
            self._stop_commanding(why)
        if dog.stopped is not None:
            return
        if self.delay_mode:
            old = self.deferred
            if old is not None:            # a newer state: the robot does not wait for us
                self.deferred = None
                self._tick(old, t_start)
            if self.rt.must_wait(state[0], time.monotonic()):
                self.deferred = state
                return
        self._tick(state, t_start)

    def _resume(self):
        """Process a deferred joint state (its measurement came, or it waited too long)."""
        state = self.deferred
        if state is None or self.rt.must_wait(state[0], time.monotonic()):
            self._drain()
            return
        self.deferred = None
        self._tick(state, time.perf_counter())

    def _check_deferred(self):
        if self.deferred is not None:
            self._resume()

    def _tick(self, state, t_start):
        t, q, dq, stamp = state
        rt = self.rt
        tau = rt.tick(t, q, dq)
        t_sent = self._send(tau)
        rt.law.publish_scene()                     # Remark 4 of a learned image: after it
        # time from the joint state's callback to the command's publish call [us] (the
        # call itself may return late: on a busy machine the receiver, woken by it, runs
        # first; see docs/benchmarks.md)
        tick_us = self.tick_us
        tick_us.append(((t_sent or time.perf_counter()) - t_start) * 1e6)
        if rt.reference_changed is not None:
            self.pub_ref.publish(String(data=rt.reference_changed))
            rt.reference_changed = None
        if rt.state_changed:
            self._publish_state()
        if rt.events:
            self._drain()
        if self._stopping and rt.state == STOPPED:
            request_stop(self)                     # the ramp down is done: exit now
        if rt.out is not None and self.ticks % self._diagnostics_every == 0:
            self._diagnostics(stamp, rt.out, rt.kin)
        if len(tick_us) > 20000:
            del tick_us[:10000]

    def _send(self, tau):
        """Publish the command (unless the robot is silent or stopped); its perf_counter."""
        if self.watchdog.stopped is not None:                 # a silent or stopped robot
            return None
        data = float64_multiarray(tau)                        # serialized (cdr.py)
        t_sent = time.perf_counter()
        self.pub_cmd.publish(data)
        self._t_wall_cmd = now = time.monotonic()
        self.watchdog.commanded(now, tau)
        self.ticks += 1
        return t_sent

    def _diagnostics(self, stamp, out, kin):
        """/clhbvs/e_v, e_omega, x_hat and scalars of this tick (stamp: (sec, nanosec))."""
        sec, nanosec = stamp
        e_v, e_omega = out.e_v.tolist(), out.e_omega.tolist()
        self.pub_ev.publish(self._ser_vec.serialize(sec, nanosec, *e_v))
        self.pub_ew.publish(self._ser_vec.serialize(sec, nanosec, *e_omega))
        self.pub_x.publish(self._ser_x.serialize(sec, nanosec, *self.ctl.x_hat.tolist()))
        c = self.limiter.counts
        mem = self.ctl.memory
        rt = self.rt
        values = (self.ctl.alpha, self.ctl.depth_estimate(kin), mem.lambda_min,
                  float(mem.lambda_min >= mem.rho), float(mem.frozen), self.tick_us[-1],
                  float(c.torque.sum()), float(c.rate.sum()), float(rt.counts["hold"]),
                  math.sqrt(out.e_omega @ out.e_omega), float(rt.last_t - rt.measurement_t),
                  float(rt.counts["rejected"]))
        self.pub_s.publish(self._ser_scalars.serialize(sec, nanosec, values))


#: names of /clhbvs/scalars (sensor_msgs/JointState: name[i] = position[i]), in this order
SCALARS = ("alpha", "z_hat", "lambda_min", "ie_reached", "psi_frozen", "tick_us",
           "torque_clamps", "rate_clamps", "holds", "rot_err", "measurement_age_s",
           "rejected_measurements")


def main(args=None):
    """Entry point (``ros2 run clhbvs_ros controller_node``)."""
    run("controller_node", ControllerNode, PARAMETERS, args)


if __name__ == "__main__":
    main()
