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

This module declares the parameters, creates the publishers and services and wires the
parts, each in its module: profiles (topic names), commands (the command intake),
franka_contract (effort_controller and controller_manager), joint_states, rendering (the
render thread and the camera topics), ground_truth, pacing (the start, the lockstep wait,
the wall-clock pace) and applied_log; :meth:`SimBridge.run` is the physics loop.
"""

import collections
import threading
import time

import numpy as np

import rclpy
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from clhbvs_ros.core.camera_model import blur_exposure_s
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import run
from clhbvs_ros.nodes.stamps import seconds_stamp

from .applied_log import AppliedLog
from .commands import CommandIntake
from .franka_contract import FrankaContract
from .ground_truth import GroundTruth, scenario_info
from .joint_states import JointStatePublisher
from .pacing import LockstepWait, wait_for_partner, WallClockPacer
from .profiles import fill_from_profile, PROFILES
from .rendering import FrameFaults, FrameRenderer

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


def check_parameters(p):
    """Refuse a parameter value the bridge cannot use (:class:`ParameterError`)."""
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


class SimBridge(Node):
    """The bridge node; :meth:`run` is the physics loop (call it from the main thread)."""

    def __init__(self):
        super().__init__("sim_bridge")
        p = declare(self, PARAMETERS)
        self.p = p
        check_parameters(p)
        self.franka = p["profile"] == "franka_ros2"
        fill_from_profile(p)                     # empty: the profile's value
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
        try:
            self.phys = BridgePhysics(self.scenario, p["gravity_compensated_by_robot"],
                                      p["hold_damping"], p["limit_torques"],
                                      q0=self.scenario.references.get(p["initial_pose"]),
                                      armature=p["joint_armature"]
                                      if any(p["joint_armature"]) else None,
                                      plant=self.plant)
        except SceneError as exc:
            raise ConfigError(str(exc)) from None
        tag_geoms, occlusions = self._occlusions(p)
        self.lock = threading.Lock()
        # franka_ros2: the effort controller inactive at start holds the arm's position
        self.contract = FrankaContract(self, self.phys, self.lock,
                                       (not self.franka) or p["effort_controller_active"])
        self.camera_rate_hz = p["camera_rate_hz"] or self.scenario.camera_rate_hz
        self.frame_ticks = max(1, int(round(1.0 / (self.camera_rate_hz * self.phys.dt))))
        # -- interfaces ------------------------------------------------------------------
        self.pub_js = self.create_publisher(JointState, p["joint_states_topic"], reliable(100))
        pub_rejs = self.create_publisher(JointState, p["republish_topic"], reliable(10)) \
            if self.franka and p["republish_topic"] else None
        pub_clock = self.create_publisher(Clock, "/clock", reliable(10))
        self.pub_img = self.create_publisher(Image, p["image_topic"], reliable(5))
        pub_info = self.create_publisher(CameraInfo, p["camera_info_topic"], reliable(5))
        pub_pose = self.create_publisher(PoseStamped, "/ground_truth/camera_pose", reliable(10))
        pub_corners = self.create_publisher(PolygonStamped, "/ground_truth/tag_corners",
                                            reliable(10))
        self.pub_diag = self.create_publisher(DiagnosticArray, "/sim/diagnostics", reliable(5))
        from rclpy.qos import DurabilityPolicy
        latched = reliable(1)
        latched.durability = DurabilityPolicy.TRANSIENT_LOCAL
        pub_scenario = self.create_publisher(String, "/ground_truth/scenario", latched)
        republish_ticks = max(1, int(round(1.0 / (p["republish_rate_hz"] * self.phys.dt))))
        self.joint_states = JointStatePublisher(
            self.phys, [f"{p['joint_prefix']}joint{i}" for i in range(1, 8)], self.pub_js,
            pub_rejs, pub_clock, republish_ticks, self.contract)
        ground_truth = GroundTruth(
            self.phys, self.scenario,
            scenario_info(self.scenario, path, self.camera_rate_hz, p["initial_pose"],
                          p["base_frame"]),
            pub_pose, pub_corners, pub_scenario, p["base_frame"], p["camera_frame"])
        self.commands = CommandIntake(self, p["commands_topic"], self.phys, self.lock,
                                      self.contract, self.franka)
        self.create_service(Trigger, "/sim/reset", self._on_reset)
        if self.franka:
            self.contract.create_services()
        self.create_service(SetBool, "/sim/pause", self._on_pause)
        self.create_timer(1.0, self._publish_diagnostics)
        # 0.1 s: a second command publisher is found within ~0.1 s wall (a graph count;
        # the publishers' names only when the count changes)
        self.create_timer(0.1, self.commands.check_publishers)
        # -- the parts of the physics loop ---------------------------------------------------
        faults = FrameFaults(p["fault_start_s"], p["fault_duration_s"], p["fault_occlude"],
                             p["fault_drop_fraction"], p["fault_latency_s"])
        self.renderer = FrameRenderer(
            self.get_logger(), self.phys, self.scenario, self.camera, self.plant, occlusions,
            tag_geoms, faults, p["image_encoding"], p["camera_frame"], self.pub_img,
            pub_info, ground_truth, self.lock, self._running)
        repeat_s = p["lockstep_frame_repeat_s"]
        self.lockstep_wait = LockstepWait(self.commands, p["lockstep_timeout_s"], repeat_s,
                                          lambda: self.renderer.repeat_last_frame(repeat_s),
                                          self._running)
        self.applied_log = AppliedLog(p["applied_log"], self.phys, self.commands,
                                      self.contract, self.get_logger()) \
            if p["applied_log"] else None
        self._step = self.applied_log.step if self.applied_log else self.phys.step
        self.paused = False
        self.reset_requested = False
        if not self.phys.corners_in_view():
            c = self.phys.corners_in_camera()
            self.get_logger().warning(f"tag is not (fully) in the camera's view at start: "
                                      f"corner depths {np.round(c[:, 2], 3).tolist()} m")
        self.get_logger().info(
            f"sim_bridge: mode={p['mode']}, scenario={path}, camera {self.camera_rate_hz} Hz "
            f"{p['image_encoding']}, gravity_compensated_by_robot="
            f"{p['gravity_compensated_by_robot']}, plant={self.plant.name}, "
            f"camera={self.camera.name}")

    def _occlusions(self, p):
        """Return the tag geoms and the occlusions: the scenario's and the parameter's.

        ({tag id: geom}, [core.board.Occlusion]).
        """
        from clhbvs_ros.core.board import BoardError, parse_occlusion
        from .scene import tag_geoms
        sc = self.scenario
        geoms = tag_geoms(self.phys.model, sc)
        q_tag = sc.board.tag_of(sc.feature_index) if sc.board is not None else sc.tag_id
        out = list(sc.occlusions or [])
        for text in (x for x in p["occlusions"] if x):
            try:
                out.append(parse_occlusion(text, list(geoms), q_tag))
            except BoardError as exc:
                raise ParameterError(f"parameter occlusions: {exc}") from None
        for o in out:
            self.get_logger().info(f"tag {o.tag_id} hidden from t = {o.start_s:g} s for "
                                   f"{o.duration_s:g} s")
        return geoms, out

    # -- services and diagnostics (executor thread) -----------------------------------------
    def _on_reset(self, request, response):
        with self.lock:
            self.reset_requested = True
            self.contract.reset()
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
                "rejected_commands": str(self.commands.rejected),
                "frames": str(self.renderer.frames)}
        if self.franka:
            vals.update(self.contract.diagnostics())
        if self.renderer.render_ms:
            vals["render_ms_p50"] = f"{np.median(self.renderer.render_ms[-100:]):.2f}"
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = seconds_stamp(self.phys.time)
        self.pub_diag.publish(msg)

    # -- the physics loop (main thread) ---------------------------------------------------------
    def run(self):
        """Step physics until shutdown, in lockstep or paced to the wall clock."""
        renderer, commands = self.renderer, self.commands
        if not renderer.start():
            return
        if renderer.camera_fatal:
            raise ConfigError(renderer.camera_error)
        lockstep = self.p["mode"] == "lockstep"
        freerun = self.p["mode"] == "freerun"
        blur_n = int(round(blur_exposure_s(self.plant, self.camera) / self.phys.dt))
        history = collections.deque(maxlen=blur_n + 1)
        log = self.get_logger()
        realtime = WallClockPacer()              # realtime: sim time paced to the wall clock
        realtime.start(self.phys.time)
        unanswered = WallClockPacer()            # lockstep, nobody answering: the same
        if lockstep or (self.p["mode"] == "realtime" and self.p["wait_in_realtime"]):
            wait_for_partner(self, self.pub_js, self.pub_img, commands.topic,
                             self.p["wait_for_subscribers"], self.p["wait_for_publishers"],
                             self._running)
            realtime.start(self.phys.time)
        try:
            while self._running():
                if self.reset_requested:
                    with self.lock:
                        self.phys.reset()
                        self.contract.hold_if_inactive()
                        self.reset_requested = False
                        commands.hold_reported = False
                    renderer.render_done.wait(1.0)
                    realtime.start(0.0)
                    log.info("reset to the initial configuration")
                if self.paused:
                    commands.apply_until(time.monotonic() + 0.005)
                    realtime.start(self.phys.time)
                    continue
                if lockstep:
                    # what came after the last step's answer (a late or an extra command)
                    # is applied before this step's question, as it came
                    commands.apply_until(0.0)
                with self.lock:
                    count = commands.count
                    qpos = self.joint_states.publish()
                    renderer.publish_due(self.phys.time)
                if blur_n:
                    history.append(qpos)
                if self.phys.steps % self.frame_ticks == 0:
                    # the frame integrates the exposure ending now: 3 instants of it (blur)
                    exposure = [history[0], history[len(history) // 2], qpos] if blur_n \
                        else [qpos]
                    renderer.request(exposure, self.phys.time, lockstep)
                if lockstep:
                    if not self._running():
                        break
                    # after a reflex the joint states are silent: nobody answers
                    silent = self.franka and self.contract.silent
                    ok = self.lockstep_wait.wait(
                        lambda: commands.lockstep_lost or silent or commands.count > count)
                    if not self._running():
                        break
                    with self.lock:
                        if not ok and self.franka:
                            # franka_hardware writes the last command every 1 ms, forever:
                            # step on with it, without waiting, until a command comes
                            commands.lockstep_lost = True
                            self._report_hold("no command within lockstep_timeout_s: the last "
                                              "command stays applied (forward_command_"
                                              "controller has no timeout); stepping on "
                                              "in real time without waiting (franka_"
                                              "hardware's 1 kHz)", verb="no command")
                        elif not ok:
                            self.phys.hold()
                            self._report_hold("no command within lockstep_timeout_s")
                        self._step()
                    if self.franka and (commands.lockstep_lost or silent):
                        # nobody answers: the robot's clock runs on, at the wall clock's pace
                        unanswered.pace(self.phys.time)
                    else:
                        unanswered.clear()
                else:
                    commands.apply_until(0.0)
                    with self.lock:
                        stale = not self.franka and (
                            commands.last_wall is None or
                            time.monotonic() - commands.last_wall > self.p["command_timeout_s"])
                        if stale and not self.phys.holding:
                            self.phys.hold()
                        if stale:
                            self._report_hold("no command for command_timeout_s")
                        self._step()
                    if not freerun:
                        realtime.pace(self.phys.time)
        finally:
            renderer.stop()
            if self.applied_log is not None:
                self.applied_log.write()

    def _running(self):
        """Return False once SIGINT/SIGTERM came (nodes.run.run sets stop_requested)."""
        return rclpy.ok() and not self.renderer.stopping and \
            not getattr(self, "stop_requested", False)

    def _report_hold(self, why, verb="holding (gravity compensation + damping)"):
        """Say a hold (or a step without a command) once until a command is applied."""
        if not self.commands.hold_reported:
            self.commands.hold_reported = True
            self.get_logger().warning(f"{verb} at t = {self.phys.time:.3f} s: {why}")


def main(args=None):
    """Entry point: ``ros2 run clhbvs_ros sim_bridge --ros-args --params-file ...``."""
    run("sim_bridge", SimBridge, PARAMETERS, args, run_main=lambda node: node.run())


if __name__ == "__main__":
    main()
