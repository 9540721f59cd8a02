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

import gc
import math
import os
import time

import numpy as np
from geometry_msgs.msg import PointStamped, PolygonStamped, TransformStamped, Vector3Stamped
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from clhbvs_ros.core import persistence
from clhbvs_ros.core.robot_watchdog import RobotWatchdog
from clhbvs_ros.core.arming import STOPPED
from clhbvs_ros.core.geometry import rotation_from_quaternion
from clhbvs_ros.lib.cdr import (CdrError, float64_multiarray, JointSelector, JointStateReader,
                                JointStateSerializer, Vector3Serializer)
from clhbvs_ros.nodes import controller_params, scene_views
from clhbvs_ros.nodes.controller_params import memory_of, PARAMETERS, RANGES, READ_ONLY
from clhbvs_ros.nodes.params import ConfigError, declare
from clhbvs_ros.nodes.qos import reliable
from clhbvs_ros.nodes.run import request_stop, run
from clhbvs_ros.nodes.stamps import stamp_ns
from clhbvs_ros.nodes.throttle import Throttle


class ControllerNode(Node):
    """Message conversion around :class:`~clhbvs_ros.core.runtime.ControllerRuntime`."""

    spin_in_cpp = True      # nodes.run._spin: the EventsExecutor's C++ loop dispatches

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
        """Build the law, limiter and runtime of the parameters (nodes.controller_params)."""
        c = controller_params.build(p)
        self.robot, self.ctl, self.limiter, self.rt = c.robot, c.ctl, c.limiter, c.rt
        self.box, self.robot_comp, self.persist = c.box, c.robot_comp, c.persist
        self.executor_kind = c.executor_kind
        if self.persist and os.path.isfile(self.persist):
            self._load_persistence()

    def _load_persistence(self):
        try:
            persistence.load(self.persist, self.ctl, self.box, memory_of(self.p))
        except persistence.PersistenceError as exc:
            raise ConfigError(f"parameter persistence_file = {self.persist!r}: cannot load "
                              f"it ({exc})") from None
        mem = self.ctl.memory
        what = f"the frozen learning memory (lambda_min {mem.lambda_min:.4g})" if mem.frozen \
            else "no learning memory"
        self.log.info(f"loaded x_hat = {np.round(self.ctl.x_hat, 4).tolist()} and {what} "
                      f"from {self.persist}")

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
        try:
            persistence.save(self.persist, self.ctl, memory_of(self.p))
        except OSError as exc:
            self.log.error(f"parameter persistence_file = {self.persist!r}: cannot save "
                           f"({exc.strerror}); x_hat and the learning memory are lost")
            return
        mem = self.ctl.memory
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
        """Handle an exception of a callback (also called by nodes.run's spin loop)."""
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
