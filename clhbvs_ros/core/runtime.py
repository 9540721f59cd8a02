"""The controller's timing logic, ROS-free: one runtime for controller_node and the offline sim.

:class:`ControllerRuntime` is fed, with their stamps, the joint states (one command each),
the camera intrinsics (CameraInfo) and the visual measurements (one per image, stamped with
the image's capture time). It owns everything between the messages and the control law,
composed of parts with their own modules:

* the rules (:class:`~clhbvs_ros.core.runtime_config.RuntimeConfig`);
* which measurements it takes (:class:`~clhbvs_ros.core.measurement_gate.MeasurementGate`:
  CameraInfo, the gates, the queue by capture time, which reference a frame was measured
  against, in ``vision_delay_s`` mode the frames a joint state waits for);
* arming (:class:`~clhbvs_ros.core.arming.Arming`, :attr:`ControllerRuntime.state`:
  ``disarmed``, ``armed``, ``disarming``, ``stopped``);
* the command's last stage (:class:`~clhbvs_ros.core.torque_output.TorqueOutput`: safe and
  hold torques, the torque limits, rate limited per unit of robot time, never NaN).

The runtime itself runs once per joint state (:meth:`ControllerRuntime.tick`) and keeps:

* the time base (the first joint state) and its jumps (:mod:`~clhbvs_ros.core.time_base`:
  a suspect stamp is answered with a hold until confirmed; a simulator reset restarts the
  time base, a clock step is followed), the reference schedule and the gain ramp after a
  switch (:class:`~clhbvs_ros.core.arming.GainRamp`);
* the application of each measurement ``vision_delay_s`` after capture (0: at the next
  tick), with the learning data of each image with the joint state at its capture time
  (interpolated ring buffer, eq. 9), weighted by the time since the previous image;
* the start of servoing, from which T_e counts (eq. 29; the memory freezes only with
  interval excitation, see :mod:`clhbvs_ros.core.learning`);
* the holds (damping, plus g(q) when the command includes gravity) and their reasons; the
  NaN roll-back of the estimate and its workspace box;
* what arming starts: not armed, it commands the safe torque, does not learn, and its
  schedule, T_e clock and start-up ramp do not run; :meth:`ControllerRuntime.arm` starts
  them from the tick after it (the command rises from the one the robot applies, rate
  limited), :meth:`~ControllerRuntime.disarm` / :meth:`~ControllerRuntime.stop` ramp the
  command to the safe torque at the rate limit.

Events to log come out as ``(level, key, text)`` tuples in :attr:`ControllerRuntime.events`
(the caller drains the list): ``key`` None = a transition, logged every time; otherwise a
recurring condition the caller may throttle by key.

Extension points (for latency compensation, learning variants and reconstruction):
``compensator`` (a :class:`~clhbvs_ros.core.latency.LatencyCompensator`) moves the applied
measurement from its capture time to every tick (learning keeps the capture-time data);
``feedforward(dq)`` adds a torque to the servoing command (e.g. friction compensation);
``law`` is any object with the :class:`~clhbvs_ros.core.cl_hbvs.CLHBVSLaw` methods (the
learning law is the controller's); :attr:`measurement_applied`, :attr:`kin_applied`
(kinematics at its capture), :attr:`law` ``.controller.x_hat`` / ``.memory`` and
:attr:`kin` expose the state.
"""

import math
import re

import numpy as np

from .arming import ARMED, Arming, DISARMED, GainRamp
from .joint_bounds import JointBounds
from .joint_buffer import JointStateBuffer
from .latency import LatencyCompensator
from .learning_feed import LearningFeed
from .measurement_gate import MeasurementGate
from .runtime_config import RAMP_AFTER_HOLD_S
from .time_base import ReferenceSchedule, StampCheck
from .torque_output import TorqueOutput

_NUMBER = re.compile(r"[-+]?\d[\d.e+-]*")


class ControllerRuntime:
    """Timing, gating and safety around a control law; see the module doc.

    Parameters
    ----------
    config : :class:`~clhbvs_ros.core.runtime_config.RuntimeConfig`.
    law : :class:`~clhbvs_ros.core.cl_hbvs.CLHBVSLaw` (or an object with its methods).
    robot : :class:`~clhbvs_ros.core.robot_model.RobotModel`.
    references : name -> (N, 2) reference pixels (for the point count).
    limiter : :class:`~clhbvs_ros.core.limits.TorqueLimiter` or None (no limits).

    """

    def __init__(self, config, law, robot, references, limiter=None, buffer_capacity=4000):
        config.check()
        self.cfg = config
        self.law = law
        self.robot = robot
        self.references = references
        self.K_d = np.asarray(config.K_d, dtype=float)
        self.n = self.K_d.size
        self.buffer = JointStateBuffer(buffer_capacity, self.n)
        ws = np.asarray(config.workspace_box, dtype=float)
        self.ws_lo, self.ws_hi = ws[0::2].copy(), ws[1::2].copy()
        self._box = ws.tolist()
        self.events = []
        self.compensator = None
        self.feedforward = None
        self.counts = {"hold": 0, "nan": 0, "bad_js": 0, "rejected": 0, "clipped": 0,
                       "duplicate": 0, "stale_reference": 0}
        self.gate = MeasurementGate(config, references, self.counts, self._event)
        self.arming = Arming(config.arming, self._event)
        self.output = TorqueOutput(robot, self.K_d, limiter, config.gravity_in_command,
                                   self._event)
        self.learning = LearningFeed(config.frame_period_s, config.max_learning_gap_s,
                                     self._event)
        self.ramp = GainRamp(config.switch_ramp_s, config.ramp_at_start)
        self.stamps = StampCheck(config.time_jump_s, config.stamp_confirm)
        self.schedule = ReferenceSchedule(config.reference_sequence, config.switch_period_s)
        self.last_q = None
        self.last_dq = None
        self.out = None                   # ControlOutput of the last servoing tick
        self.kin = None
        self.servoing = False
        self.hold_reason = "no measurement yet"
        self._held_key = None
        if self.arming.state != ARMED:
            self._held_key = DISARMED     # the first servoing tick is logged
        self._reset_time_base()
        self.t_servo = None               # start of servoing (time-base seconds)

    @classmethod
    def build(cls, config, law, robot, references, limiter, *, latency_mount=None, K=None,
              feedforward=None):
        """Build the runtime as controller_node and the offline simulator run it (one recipe).

        Joint states beyond the model's bounds (:class:`~.joint_bounds.JointBounds`) are
        held and never learned. ``latency_mount`` (the camera mount, a
        :class:`~.robot_model.CameraMount`) switches latency compensation on, with
        intrinsics ``K`` (3, 3) [px] (identity until the first CameraInfo when None);
        ``feedforward(dq)`` [N m] is added to every servoing command (a friction model).
        """
        rt = cls(config, law, robot, references, limiter)
        rt.joint_bounds = JointBounds.of_model(robot)
        if latency_mount is not None:
            rt.compensator = LatencyCompensator(np.eye(3) if K is None else K, latency_mount)
        rt.feedforward = feedforward
        return rt

    # -- the parts' state, read by the callers ------------------------------------------
    @property
    def limiter(self):
        """The torque limiter the commands pass through (core.torque_output), or None."""
        return self.output.limiter

    @limiter.setter
    def limiter(self, limiter):
        self.output.limiter = limiter

    @property
    def state(self):
        """The arming state: DISARMED, ARMED, DISARMING or STOPPED (core.arming)."""
        return self.arming.state

    @property
    def state_changed(self):
        """Set at every arming transition; the caller clears it."""
        return self.arming.changed

    @state_changed.setter
    def state_changed(self, value):
        self.arming.changed = value

    @property
    def seq_index(self):
        """Index of the reference in force in ``reference_sequence`` (-1: none yet)."""
        return self.schedule.index

    @property
    def queue(self):
        """The accepted measurements not applied yet, by capture time."""
        return self.gate.queue

    @property
    def tau(self):
        """The last published command [N m]."""
        return self.output.tau

    # -- time base ----------------------------------------------------------------------
    def _reset_time_base(self):
        self.t0 = None
        self.last_t = None
        self.output.t_cmd = None
        self.schedule.reset()
        self.ramp.t_start = None
        self.gate.reset()
        self.measurement_applied = None
        self.kin_applied = None
        self.measurement_t = None
        self.learning.last_t = None
        self.stamps.suspect = None
        self.buffer.clear()

    def _event(self, level, key, text):
        self.events.append((level, key, text))

    def active_reference(self):
        """Name of the reference in force."""
        return self.schedule.active()

    def update_schedule(self, t):
        """Apply the reference schedule at stamp t [s]; return the active reference.

        Called by :meth:`tick`; a caller that produces the measurement of the same instant
        (the offline simulator) calls it first so that the image is against this tick's
        reference.
        """
        if self.t0 is None:
            self.t0 = t
        schedule = self.schedule
        seq = schedule.sequence
        k = schedule.index_at(t, self.arming.state == ARMED)
        if k != schedule.index:
            old = schedule.index
            schedule.index = k
            if old >= 0:                              # wait for the new reference's images
                self.ramp.t_start = t
                self.gate.switched(t, seq[old])
                self.measurement_t = None
                self.measurement_applied = None
                self.kin_applied = None
            self.law.select_reference(seq[k])
            self._event("info", None, f"reference {'set to' if old < 0 else 'switched to'} "
                        f"{seq[k]!r} at t = {t - self.t0:.3f} s")
            self.reference_changed = seq[k]
        return seq[k]

    reference_changed = None              # set to the new name at a switch (caller clears)

    def _check_stamp(self, t):
        """None if t goes on from the last accepted stamp, else the hold reason."""
        last = self.last_t
        why, jump = self.stamps.check(t, last)
        if jump is None:
            return why
        d, first = jump                    # confirmed: the clock really jumped
        if d < -self.cfg.time_jump_s:
            self._event("warning", None, f"joint-state time jumped back from {last:.3f} s to "
                        f"{first:.3f} s: restarting the time base and the reference schedule "
                        f"(b_x_hat kept)")
            self._restart_time_base()
        elif d <= 0:
            self._event("warning", None, f"joint-state clock stepped back by {-d:.3f} s "
                        f"(from {last:.3f} s to {first:.3f} s): going on from the new stamps")
            self.t0 += d                   # the schedule goes on where it was
            if self.schedule.origin is not None:
                self.schedule.origin += d
            self._clear_history()
        else:
            self._event("warning", None, f"joint-state time jumped ahead by {d:.3f} s (from "
                        f"{last:.3f} s to {first:.3f} s): going on from the new stamps")
            self._clear_history()
        return None

    def _clear_history(self):
        self.buffer.clear()
        self.gate.clear()
        self.last_t = None
        self.output.t_cmd = None
        self.learning.last_t = None
        self.measurement_t = None
        self.measurement_applied = None
        self.kin_applied = None

    def _restart_time_base(self):
        """Start the time base over (simulator reset, robot time restart)."""
        self._reset_time_base()
        self.law.set_gain_scale(1.0)
        self.ramp.scale = None
        mem = getattr(self.law, "memory", None)
        if mem is not None and not mem.frozen:     # never mix two time bases in Psi
            mem.reset()
            self._event("warning", None, "learning memory was not frozen yet: its samples "
                        "are dropped and T_e counts again from the next servoing tick")
        self.t_servo = None

    # -- inputs -------------------------------------------------------------------------
    def camera_info(self, k, width, height):
        """Take K and the image size; returns False (and logs) when invalid."""
        ok, K = self.gate.camera_info(k, width, height)
        if K is not None:                 # new intrinsics
            self.law.set_intrinsics(K)
            if self.compensator is not None:
                self.compensator.K = K
        return ok

    def announce_frame(self, t_img):
        """Announce that the frame captured at t_img will be measured (vision_delay_s mode)."""
        self.gate.announce_frame(t_img, self.measurement_t)

    def frame_lost(self, t_img):
        """Forget the frame captured at t_img: the vision nodes found nothing in it."""
        self.gate.resolve_frame(t_img)

    def measurement(self, t_img, reference, points, R):
        """Queue the measurement of the image captured at t_img [s]; False if rejected.

        ``points``: (N, 3) [u, v, alpha] per point; ``R``: (3, 3) R_tilde; ``reference``:
        the name of the reference it is against (see
        :meth:`~clhbvs_ros.core.measurement_gate.MeasurementGate.accept`).
        """
        return self.gate.accept(t_img, reference, points, R, self.active_reference(),
                                self.last_t, self.measurement_t)

    def must_wait(self, t, wall):
        """Whether the joint state stamped t must wait for an announced frame's measurement.

        ``wall``: wall-clock time [s] (see
        :meth:`~clhbvs_ros.core.measurement_gate.MeasurementGate.must_wait`).
        """
        return self.gate.must_wait(t, wall, self.t0, self.last_t)

    # -- arming ---------------------------------------------------------------------------
    def why_not_ready(self):
        """Return why servoing cannot start now (None: it can).

        It needs a joint state, a valid CameraInfo and a recent measurement of the tag
        against the active reference.
        """
        if self.last_t is None:
            return "no joint state yet"
        if self.stamps.suspect is not None:
            return "the joint-state time jumped and is not confirmed yet"
        return self.gate.why_not_measured(self.active_reference(), self.last_t)

    def arm(self, reason="arm requested"):
        """Arm: servoing, the schedule, T_e and the start-up ramp start at the next tick.

        Returns (ok, one-line message); refused when servoing cannot start (why_not_ready),
        while disarming and once stopped.
        """
        return self.arming.arm(reason, self.why_not_ready, self.active_reference)

    def disarm(self, reason="disarm requested"):
        """Ramp the command to the safe torque at the rate limit, then stay disarmed."""
        return self.arming.disarm(reason)

    def stop(self, reason):
        """Like :meth:`disarm`, but final (``stopped``): the node is about to exit."""
        self.arming.stop(reason)

    def _start_armed(self):
        """At the first tick after arming: the schedule, T_e and the ramp start here."""
        self.arming.pending = False
        self.schedule.origin = None             # update_schedule: from this tick
        self.ramp.t_start = None                # the start-up ramp (ramp_at_start)
        self.measurement_t = None               # the newest queued measurement applies now
        self.measurement_applied = None
        self.kin_applied = None
        self.learning.last_t = None
        self._hold_since = None
        mem = getattr(self.law, "memory", None)
        if self.t_servo is not None:            # a re-arm
            self.t_servo = None
            if mem is not None and not mem.frozen:
                mem.reset()
                self._event("info", None, "re-armed: the learning memory was not frozen, its "
                            "samples are dropped and T_e counts again")

    def safe_step(self, dt=None):
        """Return one rate-limited step toward the safe command and whether it is reached.

        At the last joint state, without damping (no velocity known): for a caller with no
        joint state to answer (shutdown, errors).
        """
        out = self._safe_command(self.last_q, None, dt, damping=False)
        return out, self.output.reached

    def _not_armed(self, q, dq, dt):
        """Return the command while not armed: the safe torque, ramped."""
        self.out = None
        if self.arming.auto_arms() and self.last_t is not None:
            why = self._stale_reason(self.last_t)      # why auto_arm waits, once per reason
            key = "auto:" + _NUMBER.sub("#", why)
            if key != self._held_key:
                self._held_key = key
                self._event("warning", None, f"disarmed (safe torque), auto_arm waits: {why}")
        return self._safe_command(q, dq, dt)

    def _safe_command(self, q, dq, dt, damping=True):
        """Publish the safe torque, rate limited; a disarm ends once it is reached."""
        output = self.output
        tau, g = output.safe_torque(q, dq, damping)
        out = output.publish(tau, None, g, dt)
        self.arming.disarmed_if_safe(output.reached, g is None)
        return out

    # -- the tick -------------------------------------------------------------------------
    joint_bounds = None       # a core.joint_bounds.JointBounds: hold beyond them

    def tick(self, t, q, dq):
        """Return the command for the joint state (t, q, dq); its values must be finite."""
        if self.joint_bounds is not None:
            why = self.joint_bounds.check(q, dq)
            if why is not None:                   # never learned, never in the buffer
                return self.bad_joint_state(why)
        why = self._check_stamp(t)
        output = self.output
        arming = self.arming
        dt_cmd = output.command_dt(t)
        if why is not None:
            self.counts["bad_js"] += 1
            self._event("warning", "stamp", why + ": holding")
            if arming.state != ARMED:
                return self._not_armed(q, dq, dt_cmd)
            return self._hold(q, dq, None, why, log=False, dt=dt_cmd)
        output.t_cmd = t
        last = self.last_t
        dt = 1e-3 if last is None else min(t - last, 0.01)
        self.last_t = t
        self.last_q = q
        self.last_dq = dq
        self.buffer.push(t, q, dq)
        cfg = self.cfg
        gate = self.gate
        if arming.auto_arms():
            meas = gate.newest_due(t)
            if meas is not None and gate.K is not None and \
                    t - meas.t <= cfg.measurement_timeout_s:
                arming.set(ARMED, f"auto_arm: the measurement of t = "
                           f"{meas.t - (t if self.t0 is None else self.t0):.3f} s is due")
                arming.pending = True
                self.schedule.armed_at = min(meas.t, t)
        if arming.pending:
            self._start_armed()
        self.update_schedule(t)
        if arming.state != ARMED:
            gate.newest_due(t)                      # the queue keeps only the newest
            return self._not_armed(q, dq, dt_cmd)
        self.ramp.update(t, self.law, self.measurement_applied, self.compensator is not None)
        kin = self.robot.kinematics(q)
        self.kin = kin
        queue = gate.queue
        if queue and queue[0].t <= t - cfg.vision_delay_s + 1e-9:
            self._apply_due(t)
        mt = self.measurement_t
        if mt is None or t - mt > cfg.measurement_timeout_s:
            return self._hold(q, dq, kin, self._stale_reason(t), dt=dt_cmd)
        law = self.law
        learns = law.learns
        x_prev = law.x_hat if learns else None
        c_prev = getattr(law, "x_correction", None) if learns else None
        if not self.servoing and cfg.ramp_at_start and cfg.switch_ramp_s > 0 and \
                self._hold_since is not None and t - self._hold_since >= RAMP_AFTER_HOLD_S \
                and self.measurement_applied is not None:
            self.ramp.restart(t, law, self.measurement_applied)   # again after a hold
        self._hold_since = None
        comp = self.compensator
        if comp is not None and self.kin_applied is not None:   # the measurement, moved to now
            law.set_measurement_values(*comp.at(kin, x_prev))
        out = law.step(t - self.t0, q, dq, kin, dt)            # (25), (30)
        tau = out.tau
        s = cfg.torque_scale
        if s != 1.0:                                # a first run: the law's output scaled
            tau = kin.g + s * (tau - kin.g) if cfg.gravity_in_command else s * tau
        if self.feedforward is not None:
            tau = tau + self.feedforward(dq)
        x = law.x_hat if learns else x_prev
        size = float(tau @ tau + x @ x) if learns else float(tau @ tau)
        if c_prev is not None:
            c = law.x_correction
            size += float(c @ c)
        if not math.isfinite(size):
            self.counts["nan"] += 1
            if learns:
                law.x_hat = x_prev                     # roll the estimate back
                if c_prev is not None:
                    law.x_correction = c_prev          # and the correction delta (25)
            return self._hold(q, dq, kin, "non-finite torque or estimate (estimate rolled "
                              "back)", dt=dt_cmd)
        if learns and not self._in_box(x):
            law.x_hat = np.minimum(np.maximum(x, self.ws_lo), self.ws_hi)
            self.counts["clipped"] += 1
            self._event("warning", "clipped", f"b_x_hat = {np.round(x, 4).tolist()} left the "
                        f"workspace box: clipped to it")
        self.out = out
        self._set_hold(None)
        mem = getattr(law, "memory", None)
        if mem is not None and mem.frozen and not self.learning.freeze_logged:
            self.learning.log_freeze(mem)
        return output.publish(tau, kin, None, dt_cmd)

    def _in_box(self, x):
        x0, x1, x2 = x.tolist()                   # scalar compares: no arrays per tick
        b = self._box
        return b[0] <= x0 <= b[1] and b[2] <= x1 <= b[3] and b[4] <= x2 <= b[5]

    def _stale_reason(self, t):
        gate = self.gate
        if gate.K is None:
            return gate.no_camera_info()
        if self.measurement_t is None:
            if gate.other_reference is not None and \
                    gate.other_reference != self.active_reference():
                return (f"waiting for a measurement against {self.active_reference()!r} "
                        f"(measurements are against {gate.other_reference!r})")
            return "no measurement yet"
        return f"measurement is {t - self.measurement_t:.3f} s old"

    def _apply_due(self, t):
        """Apply the queued measurements captured at or before t - vision_delay_s."""
        due = t - self.cfg.vision_delay_s + 1e-9
        queue = self.gate.queue
        law = self.law
        while queue and queue[0].t <= due:
            meas = queue.pop(0)
            if self.measurement_t is not None and meas.t <= self.measurement_t:
                continue
            if self.t_servo is None:                  # T_e counts from here (eq. 29)
                self.t_servo = t - self.t0
                mem = getattr(law, "memory", None)
                if mem is not None:
                    mem.start(self.t_servo)
            kin_img = None
            if law.learns or self.compensator is not None:
                if meas.t == t:
                    kin_img = self.kin
                else:
                    state = self.buffer.at(meas.t)
                    if state is not None:             # kinematics at capture time (9)
                        kin_img = self.robot.kinematics(state[0])
            if law.learns and kin_img is not None:
                self.learning.add(law, meas, kin_img, self.t0)
            law.set_measurement(meas)
            if self.compensator is not None and kin_img is not None:
                self.compensator.set_capture(meas.p, meas.R, meas.alpha, kin_img)
            if self.ramp.t_start is None and self.cfg.ramp_at_start and \
                    self.cfg.switch_ramp_s > 0:
                self.ramp.restart(t, law, meas)       # start-up ramp from here
            self.kin_applied = kin_img
            self.measurement_applied = meas
            self.measurement_t = meas.t
            self.gate.other_reference = None

    def bad_joint_state(self, reason, dt=None):
        """Return the hold for an unusable joint state: damping on the last good one; logged.

        ``dt``: the time since the last command for the rate limit (the state's stamp is
        not known; None: one nominal step).
        """
        self.counts["bad_js"] += 1
        self._event("warning", "bad_js:" + reason[:24], f"{reason}: holding (damping on the "
                    f"last good velocity)")
        if self.arming.state != ARMED:
            return self._not_armed(self.last_q, self.last_dq, dt)
        return self._hold(self.last_q, self.last_dq, None, reason, log=False, dt=dt)

    _hold_since = None

    def _hold(self, q, dq, kin, reason, log=True, dt=None):
        self.counts["hold"] += 1
        if self._hold_since is None and self.last_t is not None:
            self._hold_since = self.last_t
        self.out = None
        if log:
            self._set_hold(reason)
        tau, g = self.output.hold_torque(q, dq, kin)
        return self.output.publish(tau, kin, g, dt)

    def _set_hold(self, reason):
        """Log a hold (or its end) once per transition; numbers do not make a new state."""
        self.servoing = reason is None
        if reason is not None:
            self.hold_reason = reason
        key = None if reason is None else _NUMBER.sub("#", reason)
        if key != self._held_key:
            if reason is None:
                t = self.last_t - self.t0 if self.last_t is not None else 0.0
                self._event("info", None, f"measurements fresh: servoing (t = {t:.3f} s, "
                            f"measurement captured at {self.measurement_t - self.t0:.3f} s)")
            else:
                self._event("warning", None, f"holding (damping"
                            f"{' + g(q)' if self.cfg.gravity_in_command else ''}, learning "
                            f"frozen): {reason}")
            self._held_key = key
