"""sim_bridge node: MuJoCo Panda/FR3 with franka_ros2's topics, plus sim time and ground truth.

Profile ``basic`` (default): /joint_states (1 kHz), /camera/color/image_raw and
/camera/color/camera_info (30 Hz, stamped with the sim time of the rendered state); takes
torques on /effort_controller/commands and holds the arm after command_timeout_s without one.
Profile ``franka_ros2`` (franka_ros2 + realsense2_camera on Jazzy): franka/joint_states at
1 kHz (the broadcaster), joint_states at 30 Hz (joint_state_publisher's republish),
camera/camera/color/*, fr3_ names, forward_command_controller semantics on
effort_controller/commands (last command held with no timeout; a wrong-length command
deactivates the controller; NaN dropped) and controller_manager's side: effort_controller
inactive at start (commands ignored, the arm in franka_hardware's position hold),
stand-in activation/deactivation services, the command buffer reset on (de)activation, a
reflex (/sim/reflex: the robot stops, the joint-state stream goes silent) and its recovery
sequence. Both: /clock,
ground truth on /ground_truth/*, diagnostics on /sim/diagnostics, services /sim/reset and
/sim/pause. Every parameter: docs/nodes.md, section sim_bridge.
"""

import collections
import queue
import struct
import threading
import time

import mujoco
import numpy as np

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from clhbvs_ros.core.board import hidden_tags
from clhbvs_ros.core.camera_model import blur_exposure_s
from clhbvs_ros.lib.cdr import CdrError, clock, JointStateSerializer, parse_float64_multiarray
from clhbvs_ros.lib.paths import config_path
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import run
from clhbvs_ros.nodes.rclpy_private import SubscriptionWaiter

COMMAND_TOPIC = "/effort_controller/commands"
COMMAND_TYPE = "std_msgs/msg/Float64MultiArray"
#: Topic names and joint prefix of each profile (a parameter left empty takes these).
#: franka_ros2's are relative, so that a namespace (-r __ns:=/NS) moves them like
#: franka.launch.py's namespace:=NS does.
PROFILES = {
    "basic": {"scenario": "paper.yaml", "base_frame": "panda_link0",
              "joint_prefix": "panda_", "joint_states_topic": "/joint_states",
              "republish_topic": "", "commands_topic": COMMAND_TOPIC,
              "image_topic": "/camera/color/image_raw",
              "camera_info_topic": "/camera/color/camera_info"},
    "franka_ros2": {"scenario": "fr3.yaml", "base_frame": "fr3_link0",
                    "joint_prefix": "fr3_", "joint_states_topic": "franka/joint_states",
                    "republish_topic": "joint_states",
                    "commands_topic": "effort_controller/commands",
                    "image_topic": "camera/camera/color/image_raw",
                    "camera_info_topic": "camera/camera/color/camera_info"},
}

PARAMETERS = {
    # name: (default, description)
    "scenario": ("", "scenario YAML; empty: the profile's, in the package's config/scenarios/ "
                 "(basic paper.yaml, franka_ros2 fr3.yaml)"),
    "mode": ("lockstep", "lockstep (step after each command; deterministic), realtime "
             "(paced to the wall clock) or freerun (as fast as possible; benchmarks)"),
    "camera_rate_hz": (0.0, "image rate [Hz]; 0: the scenario's camera.rate_hz"),
    "image_encoding": ("rgb8", "rgb8 or mono8"),
    "profile": ("basic", "basic (the package's own contract) or franka_ros2 (what franka_ros2 "
                "and realsense2_camera do on Jazzy: topics, rates, stamps, names, "
                "forward_command_controller semantics); sets the defaults of the topic "
                "parameters and joint_prefix"),
    "joint_prefix": ("", "joint name prefix; empty: the profile's (basic panda_, franka_ros2 "
                     "fr3_)"),
    "joint_states_topic": ("", "1 kHz joint states; empty: the profile's (basic /joint_states, "
                           "franka_ros2 franka/joint_states: the joint_state_broadcaster)"),
    "republish_topic": ("", "franka_ros2: joint_state_publisher's republish at "
                        "republish_rate_hz, stamped with its own clock (empty: the profile's, "
                        "joint_states; basic: none)"),
    "republish_rate_hz": (30.0, "franka_ros2: rate of republish_topic (franka.launch.py's "
                          "joint_state_rate)"),
    "commands_topic": ("", "torque commands; empty: the profile's (basic "
                       "/effort_controller/commands, franka_ros2 effort_controller/commands)"),
    "image_topic": ("", "images; empty: the profile's (basic /camera/color/image_raw, "
                    "franka_ros2 camera/camera/color/image_raw: realsense2_camera 4.5x)"),
    "camera_info_topic": ("", "camera info; empty: the profile's (basic "
                          "/camera/color/camera_info, franka_ros2 "
                          "camera/camera/color/camera_info)"),
    "initial_pose": ("", "start (and reset) at this reference of the scenario (e.g. pose1); "
                     "empty: the scenario's q0"),
    "gravity_compensated_by_robot": (True, "add g(q) to commands like libfranka (true) or "
                                     "take total torques (false)"),
    "limit_torques": (True, "clamp to 87/87/87/87/12/12/12 N m and 1000 N m/s"),
    "command_timeout_s": (0.05, "realtime: hold (gravity + damping) after this long "
                          "without a command [s, wall]"),
    "lockstep_timeout_s": (1.0, "lockstep: wait this long for the command of a joint "
                           "state before holding for one step [s, wall]"),
    "lockstep_frame_repeat_s": (0.5, "lockstep: after this long without a command, publish "
                                "the last frame (image and CameraInfo, same stamp) again, "
                                "then every as long: a frame lost while the pipeline's "
                                "links were still matching does not stall the controller "
                                "for its vision_wait_timeout_s (0: never) [s, wall]"),
    "wait_for_subscribers": (1, "lockstep: start once this many subscribers of "
                             "joint_states_topic (controller, recorder, ...) are matched"),
    "wait_for_publishers": ([""], "lockstep: also wait for a publisher on each of these topics "
                            "(e.g. /homography/points: the vision pipeline is up) and, then, "
                            "for a subscriber of the images"),
    "wait_in_realtime": (False, "realtime: also wait as in lockstep (wait_for_subscribers, "
                         "wait_for_publishers) before the clock starts, so that no node is "
                         "still starting up or discovering peers at t = 0"),
    "hold_damping": ([10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0], "hold damping [N m s/rad]"),
    "effort_controller_active": (False, "franka_ros2: effort_controller active at start "
                                 "(false: inactive, as franka.launch.py leaves a controller "
                                 "that is only loaded; the arm holds position until "
                                 "controller_manager/effort_controller/activate)"),
    "applied_log": ("", "write what the arm applied each step (t, effort command, applied "
                    "torque, camera position, effort controller state, a fresh command) and "
                    "the controller-manager events to this .npz at exit (empty: off)"),
    "joint_armature": ([0.0] * 7, "reflected rotor inertia per joint [kg m^2]; all 0: the "
                       "plant's rotor_inertia (a real Panda's motors add about 0.1, the value "
                       "of MuJoCo Menagerie's Panda)"),
    "plant": ("ideal", "plant of the scenario (core.plant): ideal (the paper's), realistic "
              "(rotor inertia, Gaz 2019 friction, joint-state noise and quantisation, "
              "60 +- 10 ms camera latency) or a name of its plant: section"),
    "camera_model": ("", "camera model of the scenario (core.camera_model): ideal (the "
                     "paper's pinhole), realistic (Brown-Conrady distortion published in "
                     "CameraInfo D, sensor noise, 10 ms exposure blur) or a name of its "
                     "camera.models; empty: the scenario's camera.model"),
    "fault_start_s": (-1.0, "fault injection window start [s sim time] (< 0: no faults)"),
    "fault_duration_s": (0.0, "fault injection window length [s]"),
    "fault_occlude": (False, "in the window: black images (tag occluded)"),
    "occlusions": ([""], "tags hidden on a schedule, each ID:T0:DURATION (ID a tag id or "
                   "Q_TAG, the tag that holds Q; sim seconds), on top of the scenario's "
                   "occlusions section (docs/scenarios.md#occlusions)"),
    "fault_drop_fraction": (0.0, "in the window: this fraction of frames is not published"),
    "fault_latency_s": (0.0, "in the window: images are published this long after capture "
                        "[s sim time]"),
    "base_frame": ("", "world frame id {B}; empty: the profile's (panda_link0, fr3_link0)"),
    "camera_frame": ("camera_color_optical_frame", "camera optical frame id"),
}


class ParameterError(ConfigError):
    """A parameter value the bridge cannot use (one line, exit code 2)."""


class SimBridge(Node):
    """The bridge node; :meth:`run` is the physics loop (call it from the main thread)."""

    def __init__(self):
        super().__init__("sim_bridge")
        p = declare(self, PARAMETERS)
        self.p = p
        self._check_parameters(p)
        self.franka = p["profile"] == "franka_ros2"
        for key, value in PROFILES[p["profile"]].items():   # empty: the profile's value
            if not p[key]:
                p[key] = config_path("scenarios", value) if key == "scenario" else value
        from clhbvs_ros.core.scenario import load_scenario
        from .physics import BridgePhysics
        from clhbvs_ros.core.scenario import ScenarioError
        from .scene import SceneError
        path = p["scenario"]
        try:
            self.scenario = load_scenario(path)
        except ScenarioError as exc:
            raise ConfigError(str(exc)) from None
        if p["initial_pose"] and p["initial_pose"] not in self.scenario.references:
            raise ParameterError(f"parameter initial_pose = {p['initial_pose']!r} is not a "
                                 f"reference of the scenario "
                                 f"({', '.join(self.scenario.references)})")
        try:
            self.plant = self.scenario.plant(p["plant"])
        except ScenarioError as exc:
            raise ParameterError(f"parameter plant: {exc}") from None
        try:
            self.camera = self.scenario.camera(p["camera_model"] or None)
        except ScenarioError as exc:
            raise ParameterError(f"parameter camera_model: {exc}") from None
        self.plant_rng = np.random.default_rng([0, 1919])    # frame latency jitter
        try:
            self.phys = BridgePhysics(self.scenario, p["gravity_compensated_by_robot"],
                                      p["hold_damping"], p["limit_torques"],
                                      q0=self.scenario.references.get(p["initial_pose"]),
                                      armature=p["joint_armature"]
                                      if any(p["joint_armature"]) else None,
                                      plant=self.plant)
        except SceneError as exc:
            raise ConfigError(str(exc)) from None
        self.occlusions = self._occlusions(p)
        self.lock = threading.Lock()
        self.names = [f"{p['joint_prefix']}joint{i}" for i in range(1, 8)]
        self.republish_ticks = max(1, int(round(1.0 / (p["republish_rate_hz"] * self.phys.dt))))
        self._prev_state = None                   # franka_ros2: the republisher's latest input
        # franka_ros2: forward_command_controller's state, the hardware component's (active,
        # unconfigured: after a reflex) and the robot's error (a reflex, until recovered)
        self.controller_active = (not self.franka) or p["effort_controller_active"]
        self.hardware = "active"
        self.robot_error = False
        self.events = []                          # (t, what) of the controller manager's side
        self._log_rows = [] if p["applied_log"] else None
        self._log_data = mujoco.MjData(self.phys.model) if p["applied_log"] else None
        self._fresh = False                       # a command applied since the last step
        if not self.controller_active:
            self.phys.hold_position()
        self.lockstep_lost = False                # franka_ros2: stepping on without commands
        self.camera_rate_hz = p["camera_rate_hz"] or self.scenario.camera_rate_hz
        self.frame_ticks = max(1, int(round(1.0 / (self.camera_rate_hz * self.phys.dt))))
        # -- interfaces ------------------------------------------------------------------
        self.pub_js = self.create_publisher(JointState, p["joint_states_topic"], reliable(100))
        self.pub_rejs = self.create_publisher(JointState, p["republish_topic"], reliable(10)) \
            if self.franka and p["republish_topic"] else None
        self.pub_clock = self.create_publisher(Clock, "/clock", reliable(10))
        self.pub_img = self.create_publisher(Image, p["image_topic"], reliable(5))
        self.pub_info = self.create_publisher(CameraInfo, p["camera_info_topic"], reliable(5))
        self.pub_pose = self.create_publisher(PoseStamped, "/ground_truth/camera_pose",
                                              reliable(10))
        self.pub_corners = self.create_publisher(PolygonStamped, "/ground_truth/tag_corners",
                                                 reliable(10))
        self.pub_diag = self.create_publisher(DiagnosticArray, "/sim/diagnostics", reliable(5))
        # what the run's truth is (scenario name, translation feature, b_x of every corner),
        # for bag_plot's Table II; latched, and repeated every second of sim time so that a
        # recorder with a volatile subscription has it too
        from rclpy.qos import DurabilityPolicy
        latched = reliable(1)
        latched.durability = DurabilityPolicy.TRANSIENT_LOCAL
        self.pub_scenario = self.create_publisher(String, "/ground_truth/scenario", latched)
        self._scenario_msg = String(data=self.scenario_info(path))
        self._scenario_sent_t = None
        # no event handlers on the command subscription: the executor would wait on them,
        # and with commands waiting in the subscription (taken by the physics loop, not the
        # executor) that wait returns at once, spinning (measured: 4800 wake-ups for 200
        # messages). Wrong types and incompatible QoS are found by the graph check instead
        # (_check_command_publishers, every 0.1 s).
        events = SubscriptionEventCallbacks(use_default_callbacks=False)
        # raw: commands and joint states go as CDR bytes (clhbvs_ros.lib.cdr), no message
        # objects on the 1 kHz path
        sub = self.create_subscription(Float64MultiArray, p["commands_topic"], self._on_command,
                                       reliable(10), event_callbacks=events, raw=True)
        self.cmd_topic = sub.topic_name            # resolved (namespace, remapping)
        self.commands = SubscriptionWaiter(self, sub)    # taken by the physics loop (run)
        self.create_service(Trigger, "/sim/reset", self._on_reset)
        if self.franka:
            # stand-ins for controller_manager_msgs/srv/SwitchController (not on PyPI), the
            # hardware component's state and franka_msgs' error_recovery action; relative
            # names: a namespace moves them like franka.launch.py's namespace:=NS
            self.create_service(Trigger, "/sim/activate_controller", self._on_activate)
            self.create_service(Trigger, "controller_manager/effort_controller/activate",
                                self._on_activate)
            self.create_service(Trigger, "controller_manager/effort_controller/deactivate",
                                self._on_deactivate)
            self.create_service(Trigger, "controller_manager/hardware/activate",
                                self._on_hardware_activate)
            self.create_service(Trigger, "action_server/error_recovery",
                                self._on_error_recovery)
            self.create_service(Trigger, "/sim/reflex", self._on_reflex)
        self.create_service(SetBool, "/sim/pause", self._on_pause)
        self.create_timer(1.0, self._publish_diagnostics)
        # 0.1 s: a second command publisher is found within ~0.1 s wall (a graph count;
        # the publishers' names only when the count changes)
        self.create_timer(0.1, self._check_command_publishers)
        # -- state -------------------------------------------------------------------------
        self.cmd_count = 0
        self.cmd_event = threading.Condition(self.lock)
        self.last_cmd_wall = None
        self.rejected = 0
        self._last_error = {}
        self._wrong_types = set()
        self._unnamed_since = {}
        self._n_command_publishers = 0
        self._n_right = 0                    # publishers of the command type
        self._names = []
        self._last_seq = None
        self._interleaved_at = -1e9
        self._competing_said = True
        self.competing = False               # > 1 stream of commands: hold, ignore them
        self.camera_ready = threading.Event()
        self.camera_error = None             # why the renderer could not be created
        self.camera_fatal = False
        self.paused = False
        self.reset_requested = False
        self.hold_reported = False
        self.stop = False
        self.render_queue = queue.Queue(maxsize=1)
        self._gt_data = mujoco.MjData(self.phys.model)   # ground truth, render thread only
        self.delayed = []             # (publish time, image, info, capture time): latency
        self.render_done = threading.Event()
        self.last_frame = None        # (image, CameraInfo (serialized), t) last published
        self._info_template = None
        self.frames_repeated = 0
        self.render_done.set()
        self.frames = 0
        self.render_ms = []
        self.steps_wall0 = None
        self._js = JointStateSerializer(self.names)
        if not self.phys.corners_in_view():
            c = self.phys.corners_in_camera()
            self.get_logger().warning(f"tag is not (fully) in the camera's view at start: "
                                      f"corner depths {np.round(c[:, 2], 3).tolist()} m")
        self.get_logger().info(
            f"sim_bridge: mode={p['mode']}, scenario={path}, camera {self.camera_rate_hz} Hz "
            f"{p['image_encoding']}, gravity_compensated_by_robot="
            f"{p['gravity_compensated_by_robot']}, plant={self.plant.name}, "
            f"camera={self.camera.name}")

    @staticmethod
    def _check_parameters(p):
        if p["profile"] not in PROFILES:
            raise ParameterError(f"parameter profile = {p['profile']!r}: expected "
                                 f"{' or '.join(PROFILES)}")
        if not p["republish_rate_hz"] > 0:
            raise ParameterError(f"parameter republish_rate_hz = {p['republish_rate_hz']!r}: "
                                 f"must be > 0")
        if p["mode"] not in ("lockstep", "realtime", "freerun"):
            raise ParameterError(f"parameter mode = {p['mode']!r}: expected lockstep, realtime "
                                 f"or freerun")
        if p["image_encoding"] not in ("rgb8", "mono8"):
            raise ParameterError(f"parameter image_encoding = {p['image_encoding']!r}: "
                                 f"expected rgb8 or mono8")
        for name in ("command_timeout_s", "lockstep_timeout_s"):
            if not p[name] > 0:
                raise ParameterError(f"parameter {name} = {p[name]!r}: must be > 0")
        if not 0.0 <= p["lockstep_frame_repeat_s"] < float("inf"):
            raise ParameterError(f"parameter lockstep_frame_repeat_s = "
                                 f"{p['lockstep_frame_repeat_s']!r}: must be >= 0 (0: never)")
        if not p["camera_rate_hz"] >= 0:
            raise ParameterError(f"parameter camera_rate_hz = {p['camera_rate_hz']!r}: must be "
                                 f"> 0 (or 0: the scenario's camera.rate_hz)")
        if not 0.0 <= p["fault_drop_fraction"] <= 1.0 or p["fault_latency_s"] < 0 or \
                p["fault_duration_s"] < 0:
            raise ParameterError("parameters fault_drop_fraction must be in [0, 1], "
                                 "fault_latency_s and fault_duration_s >= 0")
        arm = list(p["joint_armature"])
        if len(arm) != 7 or min(arm) < 0 or not all(np.isfinite(arm)):
            raise ParameterError(f"parameter joint_armature = {arm}: expected 7 values >= 0")
        if len(p["hold_damping"]) != 7 or min(p["hold_damping"]) < 0:
            raise ParameterError(f"parameter hold_damping = {list(p['hold_damping'])}: "
                                 f"expected 7 values >= 0")

    # -- callbacks (executor thread) ------------------------------------------------------
    def _on_command(self, raw, info):
        from .physics import CommandError
        seq = info.get("publication_sequence_number") if info else None
        if seq is not None:
            if self._last_seq is not None and seq <= self._last_seq and self._n_right > 1:
                self._interleaved_at = time.monotonic()       # two streams interleave
                if not self.competing:
                    self.competing = True
                    self._competing_said = False
            self._last_seq = seq
        try:
            try:
                values = parse_float64_multiarray(raw).copy()   # writable, own memory
            except CdrError as exc:
                raise CommandError(f"unreadable command: {exc}") from None
            if self.franka and self._forward_controller_rejects(values):
                return
            with self.lock:
                if self.competing and not self.franka:   # see _check_command_publishers
                    self.phys.hold()           # (franka_ros2 applies both streams)
                else:
                    self.phys.set_command(values)
                    self._fresh = True
                self.cmd_count += 1
                self.last_cmd_wall = time.monotonic()
                self.hold_reported = False
                self.lockstep_lost = False
                self.cmd_event.notify_all()
        except CommandError as exc:
            self.rejected += 1
            self._error_throttled(f"{self.cmd_topic}: {exc}; keeping the previous command "
                                  f"({self.rejected} rejected so far)", key=str(exc))
            with self.lock:
                self.cmd_count += 1            # answered (badly): lockstep goes on
                self.cmd_event.notify_all()

    def _forward_controller_rejects(self, values):
        """forward_command_controller semantics (ros2_controllers, Jazzy); True: not applied.

        A command of the wrong length makes the controller's update return ERROR and
        controller_manager deactivates it: franka_hardware stops torque control and the
        robot holds itself (here: the hold) until /sim/activate_controller. A command
        with NaN is dropped (the last one stays applied). Every call answers a lockstep
        step.
        """
        why = None
        if not self.controller_active:
            why = "inactive"
        elif values.size != 7:
            with self.lock:
                self.controller_active = False
                self.phys.hold_position()
                self.events.append((self.phys.time, "deactivated (wrong-length command)"))
            self.get_logger().error(
                f"{self.cmd_topic}: command has {values.size} values, expected 7: the "
                f"effort controller is deactivated (as controller_manager does when "
                f"forward_command_controller returns ERROR); the arm holds position; call "
                f"controller_manager/effort_controller/activate (std_srvs/Trigger) to "
                f"activate it again")
            why = "deactivated"
        elif not np.all(np.isfinite(values)):
            self.rejected += 1
            self._error_throttled(f"{self.cmd_topic}: command with NaN/inf dropped; the last "
                                  f"command stays applied ({self.rejected} dropped so far)",
                                  key="nan")
            why = "nan"
        if why is None:
            return False
        with self.lock:
            self.cmd_count += 1                  # answered: lockstep goes on
            self.lockstep_lost = False
            self.cmd_event.notify_all()
        return True

    def _on_activate(self, request, response):
        """Stand-in of switch_controller(activate=[effort_controller]).

        Refused while the hardware is not active (after a reflex). Activation resets the
        command buffer (NaN): no torque until the first command.
        """
        with self.lock:
            if self.hardware != "active":
                response.success = False
                response.message = ("cannot activate effort_controller: the hardware "
                                    "component is UNCONFIGURED (after a reflex: "
                                    "action_server/error_recovery, then "
                                    "controller_manager/hardware/activate first)")
            else:
                was = self.controller_active
                if not was:
                    self.controller_active = True
                    self.phys.release_position()
                    self.events.append((self.phys.time, "activated"))
                response.success = True
                response.message = "effort_controller " + (
                    "was already active" if was else
                    "active: torque control, no torque until the first command")
            t = self.phys.time
        if response.success:        # (rclpy: one severity per call site)
            self.get_logger().info(f"t = {t:.3f} s: {response.message}")
        else:
            self.get_logger().error(f"t = {t:.3f} s: {response.message}")
        return response

    def _on_deactivate(self, request, response):
        """Stand-in of switch_controller(deactivate=[effort_controller]): the arm holds."""
        with self.lock:
            was = self.controller_active
            if was:
                self.controller_active = False
                self.phys.hold_position()
                self.events.append((self.phys.time, "deactivated"))
            t = self.phys.time
        response.success = True
        response.message = ("effort_controller inactive: torque control stopped, the robot "
                            "holds position") if was else "effort_controller was not active"
        self.get_logger().info(f"t = {t:.3f} s: {response.message}")
        return response

    def _on_reflex(self, request, response):
        """Play a reflex (e.g. a collision): what franka_hardware and controller_manager do."""
        with self.lock:
            if self.hardware != "active":
                response.success = False
                response.message = "the hardware component is already UNCONFIGURED"
                return response
            self.hardware = "unconfigured"
            self.robot_error = True
            self.controller_active = False
            self.phys.hold_position()            # the robot stops and holds (brakes)
            self.events.append((self.phys.time, "reflex"))
            t = self.phys.time
        response.success = True
        response.message = (
            f"reflex at t = {t:.3f} s: franka_hardware stopped the robot (it holds), "
            f"controller_manager deactivated effort_controller and the broadcasters, the "
            f"hardware component is UNCONFIGURED and the joint states are silent; recover: "
            f"1. error_recovery (sim: action_server/error_recovery), 2. the hardware "
            f"component active again (ros2 control set_hardware_component_state; sim: "
            f"controller_manager/hardware/activate), 3. activate effort_controller (sim: "
            f"controller_manager/effort_controller/activate), or relaunch franka.launch.py")
        self.get_logger().error(response.message)
        return response

    def _on_error_recovery(self, request, response):
        """Stand-in of franka_msgs' error_recovery action: clears the reflex."""
        with self.lock:
            was = self.robot_error
            self.robot_error = False
            if was:
                self.events.append((self.phys.time, "error recovered"))
        response.success = True
        response.message = ("error recovered; the hardware component is UNCONFIGURED: set it "
                            "active next (controller_manager/hardware/activate)" if was else
                            "no error to recover")
        self.get_logger().info(f"action_server/error_recovery: {response.message}")
        return response

    def _on_hardware_activate(self, request, response):
        """Stand-in of set_hardware_component_state(active): joint states again."""
        with self.lock:
            was = "error" if self.robot_error else self.hardware
            if was == "unconfigured":
                self.hardware = "active"
                self.phys.hold_position()        # the robot holds where it stopped
                self.events.append((self.phys.time, "hardware active"))
        response.success = was in ("unconfigured", "active")
        response.message = {
            "unconfigured": "hardware component active: joint states again; effort_controller "
                            "inactive (activate it: controller_manager/effort_controller/"
                            "activate)",
            "active": "hardware component was already active",
            "error": "the robot is in a reflex: action_server/error_recovery first"}[was]
        if response.success:
            self.get_logger().info(f"controller_manager/hardware/activate: {response.message}")
        else:
            self.get_logger().error(f"controller_manager/hardware/activate: {response.message}")
        return response

    def _error_throttled(self, text, key, period=1.0):
        """Log an error at most once per period for each distinct reason ``key``."""
        now = time.monotonic()
        if now - self._last_error.get(key, -1e9) >= period:
            self._last_error[key] = now
            self.get_logger().error(text)

    def _check_command_publishers(self):
        """Name publishers of a wrong type; end the hold of competing command streams.

        Two streams of commands applied interleaved drive the arm with neither (measured:
        the wrist at 14.7 rad/s). When more than one publisher of the right type is matched
        and their messages interleave (a publication sequence number not above the last
        one: :meth:`_on_command`), the arm holds (gravity compensation + damping) and every
        command is ignored - answered in lockstep, so the pacing goes on - until one
        publisher is left or 1 s passes with one stream. An idle extra publisher changes
        nothing. Both are said once, with the publishers' node names.
        """
        n = self.count_publishers(self.cmd_topic)
        now = time.monotonic()
        if n != self._n_command_publishers or self._unnamed_since:
            self._name_command_publishers(n, now)
        if self.competing and (self._n_right <= 1 or now - self._interleaved_at > 1.0):
            with self.lock:
                self.competing = False
            self.get_logger().info(f"one stream of commands on {self.cmd_topic} again "
                                   f"({', '.join(self._names) or 'no publisher'}): applying "
                                   f"its commands")
        if self.competing and not self._competing_said:
            self._competing_said = True
            self.get_logger().error(
                f"{self._n_right} publishers on {self.cmd_topic} "
                f"({', '.join(sorted(self._names))}) send commands: " + (
                    "applying them interleaved, as franka_ros2's forward_command_controller "
                    "does" if self.franka else "holding the arm (gravity compensation + "
                    "damping) and ignoring every command until one is left"))

    def _name_command_publishers(self, n, now):
        unknown = "_NODE_NAME_UNKNOWN_"
        names, right, pending = [], 0, False
        for info in self.get_publishers_info_by_topic(self.cmd_topic):
            named = info.node_name != unknown
            gid = bytes(info.endpoint_gid)
            right += info.topic_type == COMMAND_TYPE
            if not named:
                # discovery gives the endpoint before its node's name: wait up to 3 s
                first = self._unnamed_since.setdefault(gid, now)
                if now - first < 3.0:
                    pending = True
                    continue
            else:
                self._unnamed_since.pop(gid, None)
            who = (f"{info.node_namespace.rstrip('/')}/{info.node_name}" if named else
                   "a publisher whose node has no name (not a ROS node?)")
            if info.topic_type != COMMAND_TYPE:
                key = (who, info.topic_type, gid if not named else b"")
                if key not in self._wrong_types:
                    self._wrong_types.add(key)
                    self.get_logger().error(
                        f"publisher {who} on {self.cmd_topic} has type {info.topic_type}, "
                        f"expected {COMMAND_TYPE}; its messages are ignored")
            elif info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT:
                key = (who, "best_effort", gid if not named else b"")
                if key not in self._wrong_types:
                    self._wrong_types.add(key)
                    self.get_logger().error(
                        f"publisher {who} on {self.cmd_topic} offers best-effort reliability; "
                        f"the bridge's subscription is reliable (QoS incompatible): its "
                        f"commands are never received")
            else:
                names.append(who)
        self._n_right = right
        self._names = names
        if not pending:
            self._n_command_publishers = n      # else: look again once the names are known

    def _on_reset(self, request, response):
        with self.lock:
            self.reset_requested = True
            self.controller_active = (not self.franka) or self.p["effort_controller_active"]
            self.hardware = "active"
            self.robot_error = False
        response.success = True
        response.message = "reset to the initial configuration"
        return response

    def _on_pause(self, request, response):
        self.paused = bool(request.data)
        response.success = True
        response.message = "paused" if self.paused else "running"
        self.get_logger().info(f"simulation {response.message} at t = {self.phys.time:.3f} s")
        return response

    def _publish_diagnostics(self):
        c = self.phys.limiter.counts
        st = DiagnosticStatus(name="sim_bridge", hardware_id="mujoco")
        st.level = DiagnosticStatus.OK
        st.message = "holding" if self.phys.holding else "commanded"
        vals = {"sim_time_s": f"{self.phys.time:.3f}", "steps": str(self.phys.steps),
                "torque_clamps": str(c.torque.tolist()), "rate_clamps": str(c.rate.tolist()),
                "rejected_commands": str(self.rejected), "frames": str(self.frames)}
        if self.franka:
            vals["effort_controller_active"] = str(self.controller_active)
            vals["hardware"] = self.hardware
        if self.render_ms:
            vals["render_ms_p50"] = f"{np.median(self.render_ms[-100:]):.2f}"
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self._stamp(self.phys.time)
        self.pub_diag.publish(msg)

    # -- publishing ---------------------------------------------------------------------------
    @staticmethod
    def _stamp(t):
        from builtin_interfaces.msg import Time
        ns = int(round(t * 1e9))
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _publish_state(self):
        q, dq, eff = self.phys.joint_state()
        ns = int(round(self.phys.time * 1e9))
        sec, nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        if self.franka and self.hardware != "active":    # after a reflex: silent
            self.pub_clock.publish(clock(sec, nanosec))
            return self.phys.data.qpos.copy()
        self.pub_js.publish(self._js.serialize(sec, nanosec, q, dq, eff))
        if self.pub_rejs is not None:
            # joint_state_publisher: its own timer republishes the latest broadcaster message
            # it has (here: the previous tick's), stamped with its own clock
            if self._prev_state is not None and self.phys.steps % self.republish_ticks == 0:
                self.pub_rejs.publish(self._js.serialize(sec, nanosec, *self._prev_state))
            self._prev_state = (q, dq, eff)
        self.pub_clock.publish(clock(sec, nanosec))
        return self.phys.data.qpos.copy()        # the true pose (the camera's), not q

    def _info_bytes(self, stamp):
        """Return a frame's serialized CameraInfo: the template with the stamp written in."""
        if self._info_template is None:
            from rclpy.serialization import serialize_message
            template = bytearray(serialize_message(self._camera_info(self._stamp(0.0))))
            assert template[:2] == b"\x00\x01"   # little-endian; the stamp at bytes 4..11
            self._info_template = bytes(template)
        out = bytearray(self._info_template)
        struct.pack_into("<iI", out, 4, stamp.sec, stamp.nanosec)
        return bytes(out)

    def _camera_info(self, stamp):
        K = self.scenario.K
        W, H = self.scenario.image_size
        info = CameraInfo()
        info.header.stamp = stamp
        info.header.frame_id = self.p["camera_frame"]
        info.width, info.height = W, H
        info.distortion_model = "plumb_bob"
        info.d = self.camera.distortion.tolist()       # k1 k2 p1 p2 k3 of the lens
        info.k = K.ravel().tolist()
        info.r = np.eye(3).ravel().tolist()
        info.p = np.hstack([K, np.zeros((3, 1))]).ravel().tolist()
        return info

    def _occlusions(self, p):
        """Return the scenario's occlusions and the parameter's (core.board.Occlusion)."""
        from clhbvs_ros.core.board import BoardError, parse_occlusion
        from .scene import tag_geoms
        sc = self.scenario
        self.tag_geoms = tag_geoms(self.phys.model, sc)
        q_tag = sc.board.tag_of(sc.feature_index) if sc.board is not None else sc.tag_id
        out = list(sc.occlusions or [])
        for text in (x for x in p["occlusions"] if x):
            try:
                out.append(parse_occlusion(text, list(self.tag_geoms), q_tag))
            except BoardError as exc:
                raise ParameterError(f"parameter occlusions: {exc}") from None
        for o in out:
            self.get_logger().info(f"tag {o.tag_id} hidden from t = {o.start_s:g} s for "
                                   f"{o.duration_s:g} s")
        return out

    def _render_loop(self):
        """Render thread: owns the GL context and a copy of the state."""
        from .physics import CameraRenderer
        W, H = self.scenario.image_size
        cam = None
        try:
            # a small image first: when it works and the scenario's size does not, the
            # size is the problem (a failed context can leave GL unusable for a retry)
            CameraRenderer(self.phys.model, 64, 48).close()
            try:
                cam = CameraRenderer(self.phys.model, W, H)
            except Exception as exc:
                self.camera_fatal = True
                self.camera_error = (f"scenario camera.image_size = [{W}, {H}]: the renderer "
                                     f"cannot allocate an image this large "
                                     f"({type(exc).__name__}: {exc})").splitlines()[0]
        except Exception as exc:               # no EGL: say so once, keep physics running
            self.camera_error = f"{type(exc).__name__}: {exc}".splitlines()[0]
            self.get_logger().error(f"camera disabled: cannot create the renderer "
                                    f"({self.camera_error}); set MUJOCO_GL=egl and "
                                    f"install libegl1")
        self.camera_ready.set()
        if cam is None:
            return
        f_start = self.p["fault_start_s"]
        f_end = f_start + self.p["fault_duration_s"]
        drop = float(self.p["fault_drop_fraction"])
        mono = self.p["image_encoding"] == "mono8"
        # each frame goes out as serialized bytes built from the pixels (one copy; rclpy's
        # message object costs 8.6 ms per 640x480 rgb8 frame), its CameraInfo as a
        # serialized template with the stamp written in
        from clhbvs_ros.lib.cdr import ImageSerializer
        from .physics import grey
        lens_and_sensor = self.camera.image_pipeline(self.scenario.K, (W, H))
        image_cdr = ImageSerializer(self.p["camera_frame"], H, W, self.p["image_encoding"],
                                    W * (1 if mono else 3))
        n_frame = 0
        while not self.stop:
            try:
                exposure, t = self.render_queue.get(timeout=0.1)
            except queue.Empty:
                continue
            t0 = time.perf_counter()
            fault = f_start >= 0 and f_start <= t < f_end
            qpos = exposure[-1]
            hidden = [self.tag_geoms[g] for g in hidden_tags(self.occlusions, t)]
            img = cam.render(qpos, occlude=fault and self.p["fault_occlude"], hidden=hidden)
            if len(exposure) > 1:                 # motion blur: mean over the exposure
                acc = img.astype(np.float32)
                for q_sub in exposure[:-1]:
                    acc += cam.render(q_sub, occlude=fault and self.p["fault_occlude"],
                                      hidden=hidden)
                img = (acc / len(exposure)).round().astype(np.uint8)
            n_frame += 1
            dropped = fault and int(n_frame * drop) > int((n_frame - 1) * drop)
            if mono:
                img = grey(img)
            img = lens_and_sensor(img)            # distortion (remap), sensor noise
            stamp = self._stamp(t)
            latency = self.plant.frame_latency(self.plant_rng)   # capture to delivery
            msg = image_cdr.serialize(stamp.sec, stamp.nanosec, np.ascontiguousarray(img))
            info = self._info_bytes(stamp)
            try:
                self._publish_ground_truth(qpos, stamp)
                if dropped:
                    pass                          # fault: this frame never leaves the camera
                elif (fault and self.p["fault_latency_s"] > 0) or latency > 0:
                    late = latency + (self.p["fault_latency_s"] if fault else 0.0)
                    with self.lock:               # published by the physics loop, later
                        j = len(self.delayed)
                        while j and self.delayed[j - 1][0] > t + late:
                            j -= 1                # delivery order (jitter)
                        self.delayed.insert(j, (t + late, msg, info, t))
                else:
                    self.pub_img.publish(msg)
                    self.pub_info.publish(info)
                    self.last_frame = (msg, info, t)
            except Exception:
                if rclpy.ok():
                    raise
                break                             # shutting down
            self.render_ms.append((time.perf_counter() - t0) * 1e3)
            self.frames += 1
            self.render_done.set()
        cam.close()

    def scenario_info(self, path):
        """JSON of /ground_truth/scenario: the scenario's name, file, tag and truth."""
        import json
        import os
        sc = self.scenario
        return json.dumps({
            "name": sc.name, "file": os.path.abspath(path), "tag_family": sc.tag_family,
            "tag_id": sc.tag_id, "tag_side_m": sc.tag_side_m,
            "feature_index": sc.feature_index, "x_true": sc.x_true.tolist(),
            "corners_world": sc.corners_world.tolist(), "camera_rate_hz": self.camera_rate_hz,
            "sequence": sc.sequence, "switch_period_s": sc.switch_period_s,
            "initial_pose": self.p["initial_pose"], "base_frame": self.p["base_frame"]})

    def _publish_ground_truth(self, qpos, stamp):
        t = stamp.sec + 1e-9 * stamp.nanosec
        if self._scenario_sent_t is None or not 0.0 <= t - self._scenario_sent_t < 1.0:
            self.pub_scenario.publish(self._scenario_msg)
            self._scenario_sent_t = t
        d = self._gt_data
        d.qpos[:] = qpos
        b_R_c, b_t_c = self.phys.camera_pose(d)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, b_R_c.ravel())
        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = self.p["base_frame"]
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = b_t_c.tolist()
        (pose.pose.orientation.w, pose.pose.orientation.x, pose.pose.orientation.y,
         pose.pose.orientation.z) = q.tolist()
        self.pub_pose.publish(pose)
        poly = PolygonStamped()
        poly.header.stamp = stamp
        poly.header.frame_id = self.p["camera_frame"]
        c_x = (self.scenario.corners_world - b_t_c) @ b_R_c
        poly.polygon.points = [Point32(x=float(x), y=float(y), z=float(z)) for x, y, z in c_x]
        self.pub_corners.publish(poly)

    # -- the physics loop (main thread) ---------------------------------------------------------
    def run(self):
        """Step physics until shutdown, in lockstep or paced to the wall clock."""
        render_thread = threading.Thread(target=self._render_loop, name="render", daemon=True)
        render_thread.start()
        while not self.camera_ready.wait(0.1):
            if not self._running():
                self.stop = True
                render_thread.join(timeout=2.0)
                return
        if self.camera_fatal:
            raise ConfigError(self.camera_error)
        lockstep = self.p["mode"] == "lockstep"
        freerun = self.p["mode"] == "freerun"
        blur_n = int(round(blur_exposure_s(self.plant, self.camera) / self.phys.dt))
        history = collections.deque(maxlen=blur_n + 1)
        log = self.get_logger()
        wall0 = time.monotonic()
        sim0 = self.phys.time
        paced = None                  # lockstep, nobody answering: (wall, sim) anchor
        if lockstep or (self.p["mode"] == "realtime" and self.p["wait_in_realtime"]):
            self._wait_for_partner()
            wall0 = time.monotonic()
        try:
            while self._running():
                if self.reset_requested:
                    with self.lock:
                        self.phys.reset()
                        if not self.controller_active:
                            self.phys.hold_position()
                        self.reset_requested = False
                        self.hold_reported = False
                    self.render_done.wait(1.0)
                    wall0, sim0 = time.monotonic(), 0.0
                    log.info("reset to the initial configuration")
                if self.paused:
                    self._take_commands(time.monotonic() + 0.005)
                    wall0, sim0 = time.monotonic(), self.phys.time
                    continue
                if lockstep:
                    # what came after the last step's answer (a late or an extra command)
                    # is applied before this step's question, as it came
                    self._take_commands(0.0)
                with self.lock:
                    count = self.cmd_count
                    qpos = self._publish_state()
                    while self.delayed and self.delayed[0][0] <= self.phys.time + 1e-9:
                        _, img_msg, info_msg, t_capture = self.delayed.pop(0)
                        self.pub_img.publish(img_msg)
                        self.pub_info.publish(info_msg)
                        self.last_frame = (img_msg, info_msg, t_capture)
                if blur_n:
                    history.append(qpos)
                if self.phys.steps % self.frame_ticks == 0:
                    # the frame integrates the exposure ending now: 3 instants of it (blur)
                    exposure = [history[0], history[len(history) // 2], qpos] if blur_n \
                        else [qpos]
                    self._request_frame(exposure, lockstep)
                if lockstep:
                    if not self._running():
                        break
                    # in 0.1 s slices: SIGINT must not wait out lockstep_timeout_s
                    # after a reflex the joint states are silent: nobody answers
                    silent = self.franka and self.hardware != "active"
                    ok = self.lockstep_lost or silent or self.cmd_count > count
                    start = time.monotonic()
                    deadline = start + self.p["lockstep_timeout_s"]
                    repeat_s = self.p["lockstep_frame_repeat_s"]
                    repeat_at = start + repeat_s
                    while not ok and self._running():
                        now = time.monotonic()
                        left = deadline - now
                        if left <= 0.0:
                            break
                        if repeat_s > 0 and now >= repeat_at:
                            repeat_at = now + repeat_s
                            self._repeat_last_frame()
                        got = self.commands.take(min(0.1, left))
                        if got is not None:
                            self._on_command(*got)
                        ok = self.lockstep_lost or silent or self.cmd_count > count
                    if not self._running():
                        break
                    with self.lock:
                        if not ok and self.franka:
                            # franka_hardware writes the last command every 1 ms, forever:
                            # step on with it, without waiting, until a command comes
                            self.lockstep_lost = True
                            self._report_hold("no command within lockstep_timeout_s: the last "
                                              "command stays applied (forward_command_"
                                              "controller has no timeout); stepping on "
                                              "in real time without waiting (franka_"
                                              "hardware's 1 kHz)", verb="no command")
                        elif not ok:
                            self.phys.hold()
                            self._report_hold("no command within lockstep_timeout_s")
                        self._step()
                    if self.franka and (self.lockstep_lost or silent):
                        # nobody answers: the robot's clock runs on, at the wall clock's pace
                        if paced is None:
                            paced = (time.monotonic(), self.phys.time)
                        delay = paced[0] + (self.phys.time - paced[1]) - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                    else:
                        paced = None
                else:
                    self._take_commands(0.0)
                    with self.lock:
                        stale = not self.franka and (
                            self.last_cmd_wall is None or
                            time.monotonic() - self.last_cmd_wall > self.p["command_timeout_s"])
                        if stale and not self.phys.holding:
                            self.phys.hold()
                        if stale:
                            self._report_hold("no command for command_timeout_s")
                        self._step()
                    if freerun:
                        continue
                    # pacing: a sleep (cheaper than waiting on the commands, which only
                    # apply at the next step: taken then, all that came)
                    delay = wall0 + (self.phys.time - sim0) - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
        finally:
            self.stop = True
            render_thread.join(timeout=2.0)
            self._write_applied_log()

    def _step(self):
        """One physics step (lock held); with applied_log, what the arm applied in it."""
        if self._log_rows is None:
            self.phys.step()
            return
        t = self.phys.time
        d = self._log_data
        d.qpos[:] = self.phys.data.qpos
        _, b_t_c = self.phys.camera_pose(d)
        active = self.franka and self.controller_active or not self.franka
        ph = self.phys
        effort = ph.command if active and ph.command is not None and not ph.holding \
            else np.zeros(7)
        self.phys.step()
        self._log_rows.append(np.concatenate(
            ([t, float(active), float(self._fresh)], effort, ph.applied, b_t_c)))
        self._fresh = False

    def _write_applied_log(self):
        if self._log_rows is None:
            return
        import json
        rows = np.array(self._log_rows).reshape(-1, 20)
        np.savez(self.p["applied_log"], t=rows[:, 0], active=rows[:, 1] > 0.5,
                 fresh=rows[:, 2] > 0.5, effort=rows[:, 3:10], applied=rows[:, 10:17],
                 camera=rows[:, 17:20], events=json.dumps(self.events))
        self.get_logger().info(f"applied_log: {len(rows)} steps written to "
                               f"{self.p['applied_log']}")

    def _repeat_last_frame(self):
        """Lockstep, no command for lockstep_frame_repeat_s: publish the last frame again.

        A frame published while a link of the vision pipeline (image -> feature_node ->
        homography_node -> controller) was still being matched in discovery never arrives
        (reliable, volatile): the controller, which waits for the measurement of every
        announced frame, would give it up only after its vision_wait_timeout_s and the run
        would differ from the others. The same image with the same stamp changes nothing
        downstream: the vision nodes are stateless per frame and the controller drops a
        measurement of a frame it has.
        """
        frame = self.last_frame
        if frame is None:
            return
        img, info, t = frame
        self.pub_img.publish(img)
        self.pub_info.publish(info)
        self.frames_repeated += 1
        if self.frames_repeated <= 3:
            self.get_logger().info(f"lockstep: no command for lockstep_frame_repeat_s = "
                                   f"{self.p['lockstep_frame_repeat_s']} s: the frame of "
                                   f"t = {t:.3f} s published again")

    def _take_commands(self, until):
        """Apply every command that has come, and those that come until ``until`` [monotonic]."""
        while True:
            left = until - time.monotonic()
            got = self.commands.take(max(0.0, left))
            if got is not None:
                self._on_command(*got)
            elif left <= 0.0:
                return

    def _running(self):
        """Return False once SIGINT/SIGTERM came (nodes.common.run sets stop_requested)."""
        return rclpy.ok() and not self.stop and not getattr(self, "stop_requested", False)

    def _wait_for_partner(self):
        """Start once a controller listens to joint states and commands.

        Used in lockstep, and in realtime with wait_in_realtime.
        """
        said = False
        while self._running():
            topics = [t for t in self.p["wait_for_publishers"] if t]
            if self.pub_js.get_subscription_count() >= self.p["wait_for_subscribers"] and \
                    self.count_publishers(self.cmd_topic) > 0 and \
                    all(self.count_publishers(t) > 0 for t in topics) and \
                    (not topics or self.pub_img.get_subscription_count() > 0):
                # let the pipeline's own links match (features -> homography -> controller):
                # a first frame lost in discovery makes the controller give it up after
                # vision_wait_timeout_s and start later, and the run differs (0.2 s lost it
                # under load)
                time.sleep(1.0 if topics else 0.0)
                return
            if not said:
                self.get_logger().info(f"lockstep: waiting for {self.p['wait_for_subscribers']} "
                                       f"subscriber(s) of {self.pub_js.topic_name} and "
                                       f"publishers on {', '.join([self.cmd_topic] + topics)}")
                said = True
            time.sleep(0.01)

    def _wait_render(self):
        while not self.render_done.wait(timeout=0.1):
            if not self._running():
                return False
        return True

    def _request_frame(self, exposure, wait):
        if self.camera_error is not None:        # no camera: never wait for a frame
            return
        if wait:
            if not self._wait_render():
                return
            self.render_done.clear()
            self.render_queue.put((exposure, self.phys.time))
            self._wait_render()                  # lockstep: the image is out before we step
        else:
            try:                                 # realtime: never stall physics
                self.render_done.clear()
                self.render_queue.put_nowait((exposure, self.phys.time))
            except queue.Full:
                pass

    def _report_hold(self, why, verb="holding (gravity compensation + damping)"):
        if not self.hold_reported:
            self.hold_reported = True
            self.get_logger().warning(f"{verb} at t = {self.phys.time:.3f} s: {why}")


def main(args=None):
    """Entry point: ``ros2 run clhbvs_ros sim_bridge --ros-args --params-file ...``."""
    run("sim_bridge", SimBridge, PARAMETERS, args, run_main=lambda node: node.run())


if __name__ == "__main__":
    main()
