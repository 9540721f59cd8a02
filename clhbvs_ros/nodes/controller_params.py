"""controller_node's parameters: the table, and the core objects built from them.

:data:`PARAMETERS` (with :data:`READ_ONLY` and the ROS :data:`RANGES`) is what
controller_node declares (docs/nodes.md "controller_node"); :func:`build` checks the
values (one line naming the parameter and the value, ConfigError) and makes the control
law, the torque limiter and the :class:`~clhbvs_ros.core.runtime.ControllerRuntime`.
"""

import dataclasses
import math

import numpy as np

from clhbvs_ros.core import validate
from clhbvs_ros.core.cl_hbvs import CLHBVSController, Gains
from clhbvs_ros.core.learning_law import LearningLaw
from clhbvs_ros.core.limits import DTAU_MAX, TAU_MAX, TorqueLimiter
from clhbvs_ros.core.plant import GazFriction
from clhbvs_ros.core.robot_model import CameraMount
from clhbvs_ros.core.runtime import ControllerRuntime
from clhbvs_ros.core.runtime_config import RuntimeConfig, WORKSPACE_BOX
from clhbvs_ros.lib.paths import check_writable, resolve_config
from clhbvs_ros.nodes import scene_views
from clhbvs_ros.nodes.arm_parameters import hand_eye_rotation, ROBOT_PARAMETERS, robot_model
from clhbvs_ros.nodes.params import ConfigError, vector_parameter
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


@dataclasses.dataclass
class ControllerSetup:
    """What :func:`build` makes of controller_node's parameters."""

    robot: object           # core.robot_model.RobotModel
    ctl: CLHBVSController   # the control law (eqs. 25, 30)
    limiter: TorqueLimiter
    rt: ControllerRuntime
    box: np.ndarray         # workspace_box
    robot_comp: bool        # gravity_compensated_by_robot
    executor_kind: str      # executor
    persist: str            # persistence_file ("" : none)


def _gains(p):
    """Return the Gains of K_d, K_p, K_omega, Gamma, kappa, rho, T_e, tau_d, or refuse."""
    K_d = vector_parameter(p, "K_d", 7, 0.0, 1000.0, open_lo=True)
    try:
        return Gains(K_d=K_d, K_p=vector_parameter(p, "K_p", 3, 0.0, 1e4, open_lo=True),
                     K_omega=vector_parameter(p, "K_omega", 3, 0.0, 1e4, open_lo=True),
                     Gamma=vector_parameter(p, "Gamma", 3, 0.0, 1e3, open_lo=True),
                     kappa=float(p["kappa"]), rho=float(p["rho"]), T_e=float(p["T_e"]),
                     tau_d=float(p["tau_d"]))
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"parameter {str(exc).replace('gain ', '')}") from None


def _limiter(p):
    """Return the TorqueLimiter of tau_max (times torque_scale) and dtau_max, or refuse."""
    tau_max = vector_parameter(p, "tau_max", 7, 0.0, math.inf, open_lo=True)
    for i in range(7):
        if tau_max[i] > TAU_MAX[i]:
            raise ConfigError(f"parameter tau_max = {tau_max.tolist()}: tau_max[{i}] = "
                              f"{tau_max[i]} exceeds the robot's limit {TAU_MAX[i]:g} N m")
    scale = float(p["torque_scale"])
    if not 0.0 < scale <= 1.0:
        raise ConfigError(f"parameter torque_scale = {scale}: must be in (0, 1]")
    dtau_max = vector_parameter(p, "dtau_max", 7, 0.0, float(DTAU_MAX.max()), open_lo=True)
    return TorqueLimiter(tau_max * scale, dtau_max)


def _references(p):
    """Return {name: Reference} of reference_files, or refuse.

    Every name of reference_sequence must be one of them, feature_index a point of each.
    """
    refs = {}
    for f in p["reference_files"]:
        try:
            ref = load_reference(resolve_config(f))
        except ReferenceError as exc:
            raise ConfigError(f"parameter reference_files: {exc}") from None
        refs[ref.name] = ref
    for name in p["reference_sequence"]:
        if name not in refs:
            raise ConfigError(f"parameter reference_sequence names {name!r}, which is in "
                              f"none of reference_files ({sorted(refs)})")
    if not p["reference_sequence"]:
        raise ConfigError("parameter reference_sequence is empty")
    fi = int(p["feature_index"])
    if not 0 <= fi < min(r.pixels.shape[0] for r in refs.values()):
        raise ConfigError(f"parameter feature_index = {fi} is not a point index")
    return refs


def build(p):
    """Check controller_node's parameter values ``p`` and build a :class:`ControllerSetup`.

    A value the controller cannot start with raises ConfigError (one line naming the
    parameter and the value). The persistence file is checked for writing, not loaded.
    """
    gains = _gains(p)
    mount = CameraMount(hand_eye_rotation(p), vector_parameter(p, "flange_T_camera.t", 3,
                                                               -1.0, 1.0))
    robot = robot_model(p)
    if p["executor"] not in ("events", "single_threaded"):
        raise ConfigError(f"parameter executor = {p['executor']!r}: must be 'events' or "
                          f"'single_threaded'")
    period = p["switch_period_s"]
    if 0 < period < 0.1:
        raise ConfigError(f"parameter switch_period_s = {period}: must be 0 (stay on the "
                          f"first reference) or >= 0.1")
    limiter = _limiter(p)
    alpha_range = vector_parameter(p, "alpha_range", 2, 0.0, math.inf, open_lo=True)
    if not alpha_range[0] < 1.0 < alpha_range[1]:
        raise ConfigError(f"parameter alpha_range = {alpha_range.tolist()}: expected "
                          f"[min, max] with min < 1 < max")
    box = vector_parameter(p, "workspace_box", 6, -100.0, 100.0)
    if np.any(box[0::2] >= box[1::2]):
        raise ConfigError(f"parameter workspace_box = {box.tolist()}: each min must be "
                          f"below its max")
    x_hat0 = vector_parameter(p, "x_hat0", 3)
    try:
        validate.in_box(x_hat0, box, "x_hat0")
    except ValueError as exc:
        raise ConfigError(f"parameter {exc}") from None
    refs = _references(p)
    fi = int(p["feature_index"])
    robot_comp = bool(p["gravity_compensated_by_robot"])
    # no control law before a valid CameraInfo: K is set from it (runtime.camera_info)
    try:
        law = LearningLaw(p["learning_law"], p["gradient_weight"], p["information_memory"],
                          p["adaptive_correction"])
    except ValueError as exc:
        raise ConfigError(f"parameter {exc}") from None
    ctl = CLHBVSController(np.eye(3), mount, gains, x_hat0,
                           gravity_in_command=not robot_comp, learning_law=law)
    pixels = {name: ref.pixels for name, ref in refs.items()}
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
        gravity_in_command=not robot_comp, ramp_at_start=True,
        arming="auto" if p["auto_arm"] else "service", torque_scale=float(p["torque_scale"]))
    normals = {name: ref.normal for name, ref in refs.items()}
    # K of the latency compensation comes with the first valid CameraInfo
    rt = ControllerRuntime.build(
        cfg, scene_views.SceneLaw(ctl, pixels, fi, normals), robot, pixels,
        limiter, latency_mount=mount if p["latency_compensation"] else None,
        feedforward=GazFriction().torque if p["friction_compensation"] else None)
    persist = p["persistence_file"]
    for path in (persist, persist + ".tmp") if persist else ():
        try:                                  # saved at shutdown: checked now
            check_writable(path)
        except ValueError as exc:
            raise ConfigError(f"parameter persistence_file = {persist!r}: {exc}; "
                              f"x_hat and the learning memory could not be saved") from None
    return ControllerSetup(robot, ctl, limiter, rt, box, robot_comp, p["executor"], persist)


def memory_of(p):
    """Return what the persisted x_hat and memory are of: Q, the arm, its camera."""
    return {k: p[k] if isinstance(p[k], (str, int)) else [float(v) for v in p[k]]
            for k in ("feature_index", "robot_model", "ee_frame", "flange_T_camera.R",
                      "flange_T_camera.t")}
