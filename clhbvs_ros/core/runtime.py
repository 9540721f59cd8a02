"""The controller's timing logic, ROS-free: one runtime for controller_node and the offline sim.

:class:`ControllerRuntime` is fed, with their stamps, the joint states (one command each),
the camera intrinsics (CameraInfo) and the visual measurements (one per image, stamped with
the image's capture time). It owns everything between the messages and the control law:

* the time base (the first joint state) and its jumps: a stamp that jumps by more than
  ``time_jump_s`` either way (or does not increase) is held as suspect and answered with a
  hold; only ``stamp_confirm`` consecutive states that go on from it confirm it (a
  simulator reset restarts the time base; a clock step is followed). A single outlier
  stamp never moves the schedule or the learning memory;
* the reference schedule (``switch_period_s`` per reference, counted from the time base)
  and the gain ramp after a switch;
* the measurement queue, ordered by capture time, gated (image bounds from CameraInfo,
  plausible alpha, innovation against the last accepted measurement, point count, active
  reference) and applied ``vision_delay_s`` after capture (0: at the next tick);
* the learning data of each image with the joint state at its capture time (interpolated
  ring buffer, eq. 9), weighted by the time since the previous image;
* the start of servoing, from which T_e counts (eq. 29; the memory freezes only with
  interval excitation, see :mod:`clhbvs_ros.core.learning`);
* the holds (damping, plus g(q) when the command includes gravity) and their reasons; the
  NaN roll-back of the estimate and its workspace box; the torque limits, rate limited per
  published command (one message = one 1 ms step, whatever the stamps say);
* in ``vision_delay_s`` mode, which joint states must wait for a frame's measurement
  (:meth:`ControllerRuntime.must_wait`), with the wall-clock wait bounded per frame;
* arming (:attr:`ControllerRuntime.state`: ``disarmed``, ``armed``, ``disarming``,
  ``stopped``): a runtime that is not armed commands the safe torque (zero, or g(q) plus
  damping when the command includes gravity), does not learn, and its schedule, T_e clock
  and start-up ramp do not run; :meth:`ControllerRuntime.arm` starts them from the tick
  after it (the command then rises from the one the robot applies, rate limited), and
  :meth:`~ControllerRuntime.disarm` / :meth:`~ControllerRuntime.stop` ramp the command to
  the safe torque at the rate limit;
* the rate limit per unit of robot time: each command changes by at most
  ``dtau_max`` times the joint-state time since the previous command (at most one
  nominal step), so a 10 kHz stream gets a tenth of the 1 kHz step per message.

Events to log come out as ``(level, key, text)`` tuples in :attr:`ControllerRuntime.events`
(the caller drains the list): ``key`` None = a transition, logged every time; otherwise a
recurring condition the caller may throttle by key.

Extension points (for latency compensation, learning variants and reconstruction):
``compensator`` (a :class:`~clhbvs_ros.core.latency.LatencyCompensator`) moves the applied
measurement from its capture time to every tick (learning keeps the capture-time data);
``feedforward(dq)`` adds a torque to the servoing command (e.g. friction compensation);
``law`` is any object with the :class:`CLHBVSLaw` methods (the learning law is the
controller's); :attr:`measurement_applied`, :attr:`kin_applied` (kinematics at its capture),
:attr:`law` ``.controller.x_hat`` / ``.memory`` and :attr:`kin` expose the state.
"""

from bisect import insort
from collections import deque
from dataclasses import dataclass, field
import math
import re

import numpy as np

from .joint_bounds import JointBounds
from .joint_buffer import JointStateBuffer
from .latency import LatencyCompensator

#: Where b_x_hat may be [m] (x_min, x_max, y_min, y_max, z_min, z_max in the base frame): an
#: estimate outside is clipped to it. One default for the node and the offline simulator.
WORKSPACE_BOX = (-2.0, 2.0, -2.0, 2.0, -1.0, 2.0)

#: A hold at least this long restarts the gain ramp when servoing resumes [s]
#: (ramp_at_start); a single held tick does not.
RAMP_AFTER_HOLD_S = 0.05
#: states of :attr:`ControllerRuntime.state`
DISARMED, ARMED, DISARMING, STOPPED = "disarmed", "armed", "disarming", "stopped"
#: values of :attr:`RuntimeConfig.arming`
ARMING_MODES = ("start", "auto", "service")
_NUMBER = re.compile(r"[-+]?\d[\d.e+-]*")


@dataclass
class RuntimeConfig:
    """Timing and gating rules of :class:`ControllerRuntime` (SI units).

    Attributes
    ----------
    reference_sequence : reference names in schedule order.
    switch_period_s : time per reference [s]; <= 0 stays on the first.
    switch_ramp_s : ramp K_p, K_omega from 0 over this time after a switch [s] (0: step).
    measurement_timeout_s : hold when the applied measurement is older [s].
    time_jump_s : a stamp this far from the previous one (either way) is a jump [s].
    stamp_confirm : consecutive joint states that confirm a jump or a non-increasing stamp.
    vision_delay_s : apply each measurement this long after capture; > 0 also makes joint
        states wait for announced frames (deterministic lockstep) [s].
    vision_wait_timeout_s : longest wall-clock wait for one frame's measurement [s].
    feature_index : which point is Q.
    alpha_range : accepted depth ratio alpha = z_r / z of Q.
    max_innovation_px : largest |du|, |dv| of Q between consecutive accepted measurements
        (within measurement_timeout_s) [px]; three consecutive rejections start a new track.
    max_innovation_log_alpha : the same for |ln alpha|.
    max_innovation_rot_rad : the same for the angle of R_tilde's change [rad].
    image_margin_px : points may lie this far outside the CameraInfo's image [px].
    workspace_box : (6,) box [x_min, x_max, y_min, y_max, z_min, z_max] of b_x_hat [m]
        (default :data:`WORKSPACE_BOX`, also controller_node's ``workspace_box``).
    max_learning_gap_s : largest weight of one image in the learning sums [s].
    frame_period_s : nominal image period, the weight of the first image [s] (0: the first
        image only starts the clock).
    K_d : (n,) hold damping [N m s/rad].
    gravity_in_command : commands include g(q) (limits then apply to the rest, as on a
        robot that adds gravity itself).
    ramp_at_start : also ramp the gains from the first servoing tick and whenever
        servoing resumes after a hold of at least ``RAMP_AFTER_HOLD_S`` (switch_ramp_s).
    arming : ``start`` armed from the first joint state (the offline simulator);
        ``auto`` disarmed until the first tick a measurement is due (then armed at that
        tick: deterministic in lockstep); ``service`` disarmed until :meth:`arm`.
    torque_scale : the servoing torque (the law's output without g(q)) times this, in
        (0, 1] (a first run on a real arm; the caller scales the limiter's tau_max).

    """

    reference_sequence: tuple
    K_d: np.ndarray
    switch_period_s: float = 25.0
    switch_ramp_s: float = 0.0
    measurement_timeout_s: float = 0.2
    time_jump_s: float = 1.0
    stamp_confirm: int = 3
    vision_delay_s: float = 0.0
    vision_wait_timeout_s: float = 1.0
    feature_index: int = 0
    alpha_range: tuple = (0.1, 10.0)
    max_innovation_px: float = 150.0
    max_innovation_log_alpha: float = 0.5
    max_innovation_rot_rad: float = 0.5
    image_margin_px: float = 1.0
    workspace_box: np.ndarray = field(default_factory=lambda: np.array(WORKSPACE_BOX))
    max_learning_gap_s: float = 0.1
    frame_period_s: float = 0.0
    gravity_in_command: bool = False
    ramp_at_start: bool = False
    arming: str = "start"
    torque_scale: float = 1.0


class Measurement:
    """One image's measurement, gated and queued by the runtime.

    Attributes: capture time ``t`` [s]; ``points`` (N, 3) = [u, v, alpha] [px, px, 1];
    ``R`` = R_tilde = c_R_cr (3, 3); the ``reference`` it is against; ``p`` = [u, v, 1] and
    ``alpha`` of Q.
    """

    __slots__ = ("t", "points", "R", "reference", "p", "alpha")

    def __init__(self, t, points, R, reference, fi):
        self.t = t
        self.points = points
        self.R = R
        self.reference = reference
        self.p = np.array([points[fi, 0], points[fi, 1], 1.0])
        self.alpha = float(points[fi, 2])

    def __lt__(self, other):
        return self.t < other.t


def check_camera_info(k, width, height):
    """Return (K (3, 3), None) for a usable CameraInfo, or (None, "field=value").

    One rule for every node: K finite, fx, fy > 0, the last row [0, 0, 1] (ROS's
    convention), the image size positive.
    """
    k = np.asarray(k, dtype=float).ravel()
    if k.size != 9:
        return None, f"k has {k.size} values"
    for i in range(9):
        if not math.isfinite(k[i]):
            return None, f"k[{i}]={k[i]}"
    for i, ok in ((0, k[0] > 0), (4, k[4] > 0), (6, k[6] == 0), (7, k[7] == 0),
                  (8, k[8] == 1.0), (3, k[3] == 0)):
        if not ok:
            return None, f"k[{i}]={k[i]}"
    if not int(width) > 0:
        return None, f"width={width}"
    if not int(height) > 0:
        return None, f"height={height}"
    return k.reshape(3, 3).copy(), None


class CLHBVSLaw:
    """The CL-HBVS law (25, 30) as the runtime's control law (Ad-HBVS with kappa = 0)."""

    def __init__(self, controller, references, feature_index):
        self.controller = controller
        self.references = references          # name -> (N, 2) pixels
        self.fi = int(feature_index)
        self.learns = True

    def set_intrinsics(self, K):
        """Set the camera intrinsics (from a valid CameraInfo)."""
        self.controller.set_intrinsics(K)

    def select_reference(self, name):
        """Servo to the reference called ``name``."""
        self.controller.set_reference(self.references[name][self.fi])

    def set_measurement(self, meas):
        """Use :class:`Measurement` ``meas`` from this tick on."""
        self.controller.set_measurement(meas.p, meas.R, meas.alpha)

    def set_measurement_values(self, p, R, alpha):
        """Use (p, R_tilde, alpha), e.g. a measurement propagated to now."""
        self.controller.set_measurement(p, R, alpha)

    def learn(self, t, meas, kin_img, weight):
        """Add the learning sample of ``meas`` with the kinematics at its capture time."""
        self.controller.add_learning_sample(t, meas.p, kin_img, weight)

    def step(self, t, q, dq, kin, dt):
        """Torque (25) and one step of (30)."""
        return self.controller.step(t, dq, kin, dt)

    def set_gain_scale(self, s):
        """Scale K_p and K_omega by s in [0, 1] (switch ramp)."""
        self.controller.gain_scale = s

    @property
    def memory(self):
        """The composite learning memory."""
        return self.controller.memory

    @property
    def x_hat(self):
        """The estimate b_x_hat [m]."""
        return self.controller.x_hat

    @x_hat.setter
    def x_hat(self, value):
        self.controller.x_hat = value

    @property
    def x_correction(self):
        """The correction delta that (25) adds to x_hat ("ie_hold", learning_law.py)."""
        return self.controller.x_correction

    @x_correction.setter
    def x_correction(self, value):
        self.controller.x_correction = value


class ControllerRuntime:
    """Timing, gating and safety around a control law; see the module doc.

    Parameters
    ----------
    config : :class:`RuntimeConfig`.
    law : :class:`CLHBVSLaw` (or an object with its methods).
    robot : :class:`~clhbvs_ros.core.robot_model.RobotModel`.
    references : name -> (N, 2) reference pixels (for the point count).
    limiter : :class:`~clhbvs_ros.core.limits.TorqueLimiter` or None (no limits).

    """

    def __init__(self, config, law, robot, references, limiter=None, buffer_capacity=4000):
        self.cfg = config
        self.law = law
        self.robot = robot
        self.references = references
        self.limiter = limiter
        self.K_d = np.asarray(config.K_d, dtype=float)
        self.n = self.K_d.size
        self.buffer = JointStateBuffer(buffer_capacity, self.n)
        ws = np.asarray(config.workspace_box, dtype=float)
        self.ws_lo, self.ws_hi = ws[0::2].copy(), ws[1::2].copy()
        self._box = ws.tolist()
        self.events = []
        self.compensator = None
        self.feedforward = None
        self.kin_applied = None
        self.K = None
        self.image_size = None
        self.info_error = None            # "field=value" of the last invalid CameraInfo
        self.counts = {"hold": 0, "nan": 0, "bad_js": 0, "rejected": 0, "clipped": 0,
                       "duplicate": 0, "stale_reference": 0}
        self.last_q = None
        self.last_dq = None
        self.tau = np.zeros(self.n)       # last published command
        self.out = None                   # ControlOutput of the last servoing tick
        self.kin = None
        self.servoing = False
        self.hold_reason = "no measurement yet"
        self._held_key = None
        self._wait_since = {}
        self._vision_down = False
        if config.arming not in ARMING_MODES:
            raise ValueError(f"arming = {config.arming!r}: must be one of {ARMING_MODES}")
        if not 0.0 < config.torque_scale <= 1.0:
            raise ValueError(f"torque_scale = {config.torque_scale}: must be in (0, 1]")
        self.state = ARMED if config.arming == "start" else DISARMED
        self.state_reason = "armed from the start" if self.state == ARMED else \
            ("arms itself at the first measurement" if config.arming == "auto" else
             "waiting for arm")
        self.state_changed = True         # set at every transition (the caller clears it)
        self._arm_pending = False         # armed: the schedule etc. start at the next tick
        self._disarm_to = None            # DISARMED or STOPPED once the ramp is done
        self._rejected_seen = 0
        if self.state != ARMED:
            self._held_key = DISARMED     # the first servoing tick is logged
        self._reset_time_base()
        self.t_servo = None               # start of servoing (time-base seconds)

    # -- time base ----------------------------------------------------------------------
    def _reset_time_base(self):
        self.t0 = None
        self.t_schedule = None            # origin of the reference schedule (set armed)
        self.last_t = None
        self._t_cmd = None                # stamp of the last command (rate limit)
        self.seq_index = -1
        self.t_switch = None
        self.t_reference = None           # stamp of the last reference switch [s]
        self._first_frame_assumed = False
        self.previous_reference = None    # the reference active before it
        self.queue = []                   # accepted measurements, by capture time
        self.expected = []                # announced, unmeasured capture times (sorted)
        # capture times whose measurement (or its loss) came already: a CameraInfo that
        # arrives after its frame's measurement must not announce the frame again (the
        # bridge publishes image then CameraInfo; preempted between the two, the vision
        # nodes and the controller had the measurement first and the controller then
        # waited vision_wait_timeout_s for a frame it had - lockstep runs differed)
        self._resolved = {}               # capture time -> its measurement was accepted
        self._resolved_order = deque()
        self.measurement_applied = None
        self.kin_applied = None
        self.measurement_t = None
        self.last_accepted = None
        self.last_learn_t = None
        self._innovation_rejects = 0
        self._suspect = None              # (first stamp, last stamp, count)
        self.buffer.clear()
        self._wait_since.clear()

    def _event(self, level, key, text):
        self.events.append((level, key, text))

    def active_reference(self):
        """Name of the reference in force."""
        return self.cfg.reference_sequence[max(self.seq_index, 0)]

    def update_schedule(self, t):
        """Apply the reference schedule at stamp t [s]; return the active reference.

        Called by :meth:`tick`; a caller that produces the measurement of the same instant
        (the offline simulator) calls it first so that the image is against this tick's
        reference.
        """
        if self.t0 is None:
            self.t0 = t
        period = self.cfg.switch_period_s
        seq = self.cfg.reference_sequence
        origin = self.t_schedule
        if origin is None and self.state == ARMED:
            # from arming (auto_arm: from the capture of the measurement that armed it);
            # a re-arm goes on with the reference in force, for a full period
            start = t if self._armed_at is None else self._armed_at
            self._armed_at = None
            origin = self.t_schedule = start - max(self.seq_index, 0) * max(period, 0.0)
        if origin is None:                        # not armed: the schedule does not run
            k = max(self.seq_index, 0)
        else:
            k = 0 if period <= 0 else min(int((t - origin) / period + 1e-9), len(seq) - 1)
        if k != self.seq_index:
            old = self.seq_index
            self.seq_index = k
            if old >= 0:                              # wait for the new reference's images
                self.t_switch = t
                self.t_reference = t
                self.previous_reference = seq[old]
                self.queue.clear()
                # a frame captured at the switch instant or later (in lockstep: the frame
                # of this very step) is measured against the new reference, whichever of
                # the frame and the switch homography_node sees first: it stays expected,
                # and a measurement of it against the old reference does not count
                later = [x for x in self.expected if x >= t - 1e-9]
                later += [x for x, ok in self._resolved.items() if x >= t - 1e-9 and ok]
                for x in later:
                    self._resolved.pop(x, None)
                self.expected = sorted(set(later))
                self._wait_since.clear()
                self.measurement_t = None
                self.measurement_applied = None
                self.kin_applied = None
                self.last_accepted = None
            self.law.select_reference(seq[k])
            self._event("info", None, f"reference {'set to' if old < 0 else 'switched to'} "
                        f"{seq[k]!r} at t = {t - self.t0:.3f} s")
            self.reference_changed = seq[k]
        return seq[k]

    reference_changed = None              # set to the new name at a switch (caller clears)
    _armed_at = None                      # auto_arm: the schedule's origin

    def _check_stamp(self, t):
        """None if t goes on from the last accepted stamp, else the hold reason."""
        last = self.last_t
        if last is None:
            return None
        d = t - last
        if 0.0 < d <= self.cfg.time_jump_s:
            self._suspect = None
            return None
        s = self._suspect
        if s is not None and 0.0 < t - s[1] <= self.cfg.time_jump_s:
            s = (s[0], t, s[2] + 1)
        else:
            s = (t, t, 1)
        self._suspect = s
        if s[2] < self.cfg.stamp_confirm:
            what = "is not newer than" if d <= 0 else "jumps ahead of"
            return (f"joint state at t = {t:.4f} s {what} the previous one ({last:.4f} s): "
                    f"held until {self.cfg.stamp_confirm} consecutive states confirm it")
        # confirmed: the clock really jumped
        self._suspect = None
        if d < -self.cfg.time_jump_s:
            self._event("warning", None, f"joint-state time jumped back from {last:.3f} s to "
                        f"{s[0]:.3f} s: restarting the time base and the reference schedule "
                        f"(b_x_hat kept)")
            self._restart_time_base()
        elif d <= 0:
            self._event("warning", None, f"joint-state clock stepped back by {-d:.3f} s "
                        f"(from {last:.3f} s to {s[0]:.3f} s): going on from the new stamps")
            self.t0 += d                   # the schedule goes on where it was
            if self.t_schedule is not None:
                self.t_schedule += d
            self._clear_history()
        else:
            self._event("warning", None, f"joint-state time jumped ahead by {d:.3f} s (from "
                        f"{last:.3f} s to {s[0]:.3f} s): going on from the new stamps")
            self._clear_history()
        return None

    def _clear_history(self):
        self.buffer.clear()
        self.queue.clear()
        self.expected.clear()
        self._wait_since.clear()
        self._resolved.clear()
        self._resolved_order.clear()
        self.t_reference = None
        self.previous_reference = None
        self.last_t = None
        self._t_cmd = None
        self.last_learn_t = None
        self.measurement_t = None
        self.measurement_applied = None
        self.kin_applied = None
        self.last_accepted = None

    def _restart_time_base(self):
        """Start the time base over (simulator reset, robot time restart)."""
        self._reset_time_base()
        self.law.set_gain_scale(1.0)
        self._ramp_scale = None
        mem = getattr(self.law, "memory", None)
        if mem is not None and not mem.frozen:     # never mix two time bases in Psi
            mem.reset()
            self._event("warning", None, "learning memory was not frozen yet: its samples "
                        "are dropped and T_e counts again from the next servoing tick")
        self.t_servo = None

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

    # -- inputs -------------------------------------------------------------------------
    def camera_info(self, k, width, height):
        """Take K and the image size; returns False (and logs) when invalid."""
        K, err = check_camera_info(k, width, height)
        if err is not None:
            self.info_error = err
            self._event("warning", "bad_info", f"invalid CameraInfo: {err}")
            return False
        self.info_error = None
        if self.K is None or not np.array_equal(K, self.K):
            self.K = K
            self.law.set_intrinsics(K)
            if self.compensator is not None:
                self.compensator.K = K
        self.image_size = (int(width), int(height))
        return True

    def announce_frame(self, t_img):
        """Announce that the frame captured at t_img will be measured (vision_delay_s mode)."""
        if self.cfg.vision_delay_s <= 0:
            return
        if self.measurement_t is not None and t_img <= self.measurement_t:
            return
        if t_img in self._resolved:
            return
        if self.t_reference is not None and t_img < self.t_reference - 1e-9:
            return                        # captured before the last switch: not used
        if t_img not in self.expected:
            insort(self.expected, t_img)
            if len(self.expected) > 100:
                self._forget_frame(self.expected[0])

    def _forget_frame(self, t_img):
        try:
            self.expected.remove(t_img)
        except ValueError:
            pass
        self._wait_since.pop(t_img, None)

    def _resolve_frame(self, t_img, accepted=False):
        """Record that the frame at t_img has its measurement (or is lost): not waited for."""
        self._forget_frame(t_img)
        if t_img not in self._resolved:
            order = self._resolved_order
            order.append(t_img)
            if len(order) > 256:
                self._resolved.pop(order.popleft(), None)
        self._resolved[t_img] = accepted

    def frame_lost(self, t_img):
        """Forget the frame captured at t_img: the vision nodes found nothing in it."""
        self._resolve_frame(t_img)

    def measurement(self, t_img, reference, points, R):
        """Queue the measurement of the image captured at t_img [s]; False if rejected.

        ``points``: (N, 3) [u, v, alpha] per point; ``R``: (3, 3) R_tilde; ``reference``:
        the name of the reference it is against. A second measurement of a frame whose
        measurement was accepted (the same capture time: sim_bridge repeats a frame in
        lockstep when no command comes) is dropped without a word.
        """
        if self._resolved.get(t_img):
            self.counts["duplicate"] += 1
            return False
        cfg = self.cfg
        last = self.last_t
        if last is not None and t_img > last + cfg.measurement_timeout_s:
            # captured after the newest joint state: an image of the run before a clock reset
            # still in flight; not resolved, so the real frame with this stamp is taken later
            self.counts["rejected"] += 1
            self._event("warning", "future_meas", f"measurement at t = {t_img:.3f} s rejected: "
                        f"captured more than measurement_timeout_s after the newest joint "
                        f"state ({last:.3f} s)")
            return False
        active = self.active_reference()
        if self.t_reference is not None and t_img < self.t_reference - 1e-9:
            # captured before the last switch: against the old reference it is of no use,
            # against the new one it would depend on whether homography_node saw the
            # switch before this frame (a race): never used
            self._resolve_frame(t_img)
            self.counts["stale_reference"] += 1
            return False
        if reference != active and reference == self.previous_reference and \
                self.t_reference is not None:
            # captured after the switch, measured before homography_node saw it: not this
            # frame's measurement; in lockstep the bridge publishes the frame again
            if cfg.vision_delay_s > 0 and t_img not in self.expected:
                insort(self.expected, t_img)
            self.counts["stale_reference"] += 1
            return False
        self._resolve_frame(t_img)
        if reference != active:
            self.other_reference = reference
            self._event("warning", "other_ref", f"measurement at t = {t_img:.3f} s is against "
                        f"reference {reference!r} while {active!r} is active: ignored")
            return False
        pts = np.asarray(points, dtype=float)
        why = None
        n_ref = len(self.references[active])
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] != n_ref:
            why = f"{pts.shape[0] if pts.ndim == 2 else pts.size} points, the reference has " \
                  f"{n_ref}"
        elif not np.all(np.isfinite(pts)) or not np.all(np.isfinite(R)):
            why = f"non-finite values u, v, alpha = {pts.ravel().tolist()}"
        elif self.K is None:
            why = f"invalid CameraInfo: {self.info_error}" if self.info_error else \
                "no CameraInfo yet"
        else:
            W, H = self.image_size
            m = cfg.image_margin_px
            # a board's points come through its homography, seen or not: only Q must be in
            # the image (core.board); a tag's 4 corners are all seen
            q_only = pts[cfg.feature_index:cfg.feature_index + 1] if n_ref > 4 else pts
            u, v = q_only[:, 0], q_only[:, 1]
            a = pts[cfg.feature_index, 2]
            if u.min() < -m or u.max() > W + m or v.min() < -m or v.max() > H + m:
                why = f"a point lies outside the {W}x{H} image: u, v = " \
                      f"{np.round(pts[:, :2], 1).ravel().tolist()}"
            elif not cfg.alpha_range[0] <= a <= cfg.alpha_range[1]:
                why = f"alpha = {a:.6g} outside alpha_range {list(cfg.alpha_range)}"
        if why is None and self.measurement_t is not None and t_img <= self.measurement_t:
            why = f"captured before the measurement already applied ({self.measurement_t:.3f}" \
                  f" s)"
        if why is None and self.last_accepted is not None and \
                0 < t_img - self.last_accepted.t <= cfg.measurement_timeout_s:
            last = self.last_accepted
            du = abs(pts[cfg.feature_index, 0] - last.p[0])
            dv = abs(pts[cfg.feature_index, 1] - last.p[1])
            dla = abs(math.log(pts[cfg.feature_index, 2] / last.alpha))
            # angle of R_last^T R (trace = 1 + 2 cos angle)
            c = (float(np.sum(last.R * np.asarray(R, dtype=float))) - 1.0) / 2.0
            dth = math.acos(min(1.0, max(-1.0, c)))
            if du > cfg.max_innovation_px or dv > cfg.max_innovation_px or \
                    dla > cfg.max_innovation_log_alpha or dth > cfg.max_innovation_rot_rad:
                self._innovation_rejects += 1
                if self._innovation_rejects <= 3:
                    why = f"jump from the last accepted one: |du|, |dv| = {du:.1f}, " \
                          f"{dv:.1f} px, |d ln alpha| = {dla:.3f}, R_tilde turned by " \
                          f"{dth:.3f} rad"
                else:
                    self._event("warning", None, f"measurement at t = {t_img:.3f} s: "
                                f"{self._innovation_rejects - 1} consecutive jumps, taking it "
                                f"as a new track")
        if why is not None:
            self.counts["rejected"] += 1
            self._event("warning", "bad_meas:" + why[:12], f"measurement at t = {t_img:.3f} s "
                        f"rejected: {why}")
            if self.K is None and cfg.vision_delay_s > 0:
                # its CameraInfo is late or was lost: in lockstep the bridge publishes the
                # frame (image and CameraInfo) again, so the frame is still waited for
                self._resolved.pop(t_img, None)
                if t_img not in self.expected:
                    insort(self.expected, t_img)
            return False
        self._innovation_rejects = 0
        self._resolved[t_img] = True
        meas = Measurement(t_img, pts, np.asarray(R, dtype=float), reference,
                           cfg.feature_index)
        self.last_accepted = meas
        insort(self.queue, meas)
        if self._vision_down:
            self._vision_down = False
            self._event("info", None, "measurements are coming again: joint states wait for "
                        "announced frames again")
        return True

    other_reference = None

    # -- deferral (vision_delay_s > 0) ----------------------------------------------------
    def must_wait(self, t, wall):
        """Whether the joint state stamped t must wait for an announced frame's measurement.

        The wall-clock wait of each frame counts from the first joint state that waited for
        it (a newer joint state does not restart it); after vision_wait_timeout_s the frame
        is given up (logged) and, until a measurement comes again, no joint state waits.
        """
        cfg = self.cfg
        if cfg.vision_delay_s <= 0 or self._vision_down:
            return False
        if not self.expected:
            if self.K is not None or self.t0 is None or self._first_frame_assumed:
                return False
            # no CameraInfo yet (its first one lost while the links were matching): in
            # lockstep the first frame is captured with the first joint state, so that frame
            # is waited for as if announced (the bridge publishes it again)
            self._first_frame_assumed = True
            self.expected.append(self.t0)
        last = self.last_t
        if last is not None and not 0.0 < t - last <= cfg.time_jump_s:
            return False                     # a suspect stamp: tick() holds it
        due = t - cfg.vision_delay_s + 1e-9
        if self.expected[0] > due:
            return False
        tf = self.expected[0]
        since = self._wait_since.setdefault(tf, wall)
        if wall - since <= cfg.vision_wait_timeout_s:
            return True
        late = [x for x in self.expected if x <= due]
        for x in late:
            self._forget_frame(x)
        self._vision_down = True
        self._event("warning", "vision_late", f"no measurement of the frame at t = {tf:.3f} s "
                    f"within vision_wait_timeout_s = {cfg.vision_wait_timeout_s} s "
                    f"({len(late)} frame(s) given up): going on without waiting until "
                    f"measurements come again")
        return False

    # -- arming ---------------------------------------------------------------------------
    _ever_armed = False                   # auto_arm arms once (a disarm is not undone)

    def _set_state(self, state, reason):
        old = self.state
        if state == ARMED:
            self._ever_armed = True
        self.state = state
        self.state_reason = reason
        self.state_changed = True
        self._event("warning" if state in (DISARMING, STOPPED) else "info", None,
                    f"controller {old} -> {state}: {reason}")

    def why_not_ready(self):
        """Return why servoing cannot start now (None: it can).

        It needs a joint state, a valid CameraInfo and a recent measurement of the tag
        against the active reference.
        """
        if self.last_t is None:
            return "no joint state yet"
        if self._suspect is not None:
            return "the joint-state time jumped and is not confirmed yet"
        if self.K is None:
            return f"invalid CameraInfo: {self.info_error}" if self.info_error else \
                "no CameraInfo yet"
        meas = self.last_accepted
        if meas is None:
            if self.other_reference is not None and \
                    self.other_reference != self.active_reference():
                return (f"the measurements are against {self.other_reference!r}, the active "
                        f"reference is {self.active_reference()!r}")
            return "no measurement yet (the tag is not seen)"
        age = self.last_t - meas.t
        if age > self.cfg.measurement_timeout_s:
            return (f"the tag has not been seen for {age:.3f} s (measurement_timeout_s = "
                    f"{self.cfg.measurement_timeout_s:g} s)")
        return None

    def arm(self, reason="arm requested"):
        """Arm: servoing, the schedule, T_e and the start-up ramp start at the next tick.

        Returns (ok, one-line message); refused when servoing cannot start (why_not_ready),
        while disarming and once stopped.
        """
        if self.state == ARMED:
            return True, "already armed"
        if self.state == STOPPED:
            return False, f"cannot arm: the controller is stopped ({self.state_reason})"
        if self.state == DISARMING:
            return False, "cannot arm: disarming (the torque is ramping down); arm once disarmed"
        why = self.why_not_ready()
        if why is not None:
            return False, f"cannot arm: {why}"
        self._arm_pending = True
        self._set_state(ARMED, reason)
        return True, f"armed: servoing to {self.active_reference()!r}, the command ramps up " \
            f"from the one applied"

    def disarm(self, reason="disarm requested"):
        """Ramp the command to the safe torque at the rate limit, then stay disarmed."""
        if self.state in (DISARMED, STOPPED):
            return True, f"already {self.state}"
        if self.state == DISARMING:
            return True, "already disarming"
        self._arm_pending = False
        self._disarm_to = DISARMED
        self._set_state(DISARMING, reason)
        return True, "disarming: the torque ramps down to the safe command"

    def stop(self, reason):
        """Like :meth:`disarm`, but final (``stopped``): the node is about to exit."""
        if self.state == STOPPED or (self.state == DISARMING and self._disarm_to == STOPPED):
            return
        self._arm_pending = False
        self._disarm_to = STOPPED
        self._set_state(DISARMING, reason)

    def _start_armed(self):
        """At the first tick after arming: the schedule, T_e and the ramp start here."""
        self._arm_pending = False
        self.t_schedule = None                  # update_schedule: from this tick
        self.t_switch = None                    # the start-up ramp (ramp_at_start)
        self.measurement_t = None               # the newest queued measurement applies now
        self.measurement_applied = None
        self.kin_applied = None
        self.last_learn_t = None
        self._hold_since = None
        mem = getattr(self.law, "memory", None)
        if self.t_servo is not None:            # a re-arm
            self.t_servo = None
            if mem is not None and not mem.frozen:
                mem.reset()
                self._event("info", None, "re-armed: the learning memory was not frozen, its "
                            "samples are dropped and T_e counts again")

    def _newest_due(self, t):
        """Return the newest queued measurement due at t (the older due ones are dropped)."""
        due = t - self.cfg.vision_delay_s + 1e-9
        queue = self.queue
        while len(queue) > 1 and queue[1].t <= due:
            queue.pop(0)
        return queue[0] if queue and queue[0].t <= due else None

    def _command_dt(self, t):
        """Robot time since the last command for the rate limit (None: one nominal step)."""
        last = self._t_cmd
        if last is None:
            return None
        d = t - last
        nominal = self.limiter.dt if self.limiter is not None else 1e-3
        if d >= nominal * (1.0 - 1e-6):
            return None
        return d if d > 0.0 else 0.0

    def safe_torque(self, q, dq, damping=True):
        """Return (the safe command, g or None): zero, or g(q) (- K_d dq) with gravity."""
        if not self.cfg.gravity_in_command or q is None:
            return np.zeros(self.n), None
        g = self.robot.gravity(q)
        return (g - self.K_d * dq if damping and dq is not None else g.copy()), g

    def safe_step(self, dt=None):
        """Return one rate-limited step toward the safe command and whether it is reached.

        At the last joint state, without damping (no velocity known): for a caller with no
        joint state to answer (shutdown, errors).
        """
        tau, g = self.safe_torque(self.last_q, None, damping=False)
        out = self._publish(tau, None, g, dt)
        self._disarmed_if_safe(g is None)
        return out, self._reached

    def _not_armed(self, q, dq, dt):
        """Return the command while not armed: the safe torque, ramped."""
        self.out = None
        if self.state == DISARMED and self.cfg.arming == "auto" and not self._ever_armed \
                and self.last_t is not None:
            why = self._stale_reason(self.last_t)      # why auto_arm waits, once per reason
            key = "auto:" + _NUMBER.sub("#", why)
            if key != self._held_key:
                self._held_key = key
                self._event("warning", None, f"disarmed (safe torque), auto_arm waits: {why}")
        tau, g = self.safe_torque(q, dq)
        out = self._publish(tau, None, g, dt)
        self._disarmed_if_safe(g is None)
        return out

    def _disarmed_if_safe(self, zero):
        if self.state == DISARMING and self._reached:
            self._set_state(self._disarm_to, "the command reached the safe torque (" +
                            ("zero)" if zero else "g(q) plus damping)"))

    # -- the tick -------------------------------------------------------------------------
    joint_bounds = None       # a core.joint_bounds.JointBounds: hold beyond them

    def tick(self, t, q, dq):
        """Return the command for the joint state (t, q, dq); its values must be finite."""
        if self.joint_bounds is not None:
            why = self.joint_bounds.check(q, dq)
            if why is not None:                   # never learned, never in the buffer
                return self.bad_joint_state(why)
        why = self._check_stamp(t)
        dt_cmd = self._command_dt(t)
        if why is not None:
            self.counts["bad_js"] += 1
            self._event("warning", "stamp", why + ": holding")
            if self.state != ARMED:
                return self._not_armed(q, dq, dt_cmd)
            return self._hold(q, dq, None, why, log=False, dt=dt_cmd)
        self._t_cmd = t
        last = self.last_t
        dt = 1e-3 if last is None else min(t - last, 0.01)
        self.last_t = t
        self.last_q = q
        self.last_dq = dq
        self.buffer.push(t, q, dq)
        cfg = self.cfg
        if self.state == DISARMED and cfg.arming == "auto" and not self._ever_armed:
            meas = self._newest_due(t)
            if meas is not None and self.K is not None and \
                    t - meas.t <= cfg.measurement_timeout_s:
                self._set_state(ARMED, f"auto_arm: the measurement of t = "
                                f"{meas.t - (t if self.t0 is None else self.t0):.3f} s is due")
                self._arm_pending = True
                self._armed_at = min(meas.t, t)
        if self._arm_pending:
            self._start_armed()
        self.update_schedule(t)
        if self.state != ARMED:
            self._newest_due(t)                     # the queue keeps only the newest
            return self._not_armed(q, dq, dt_cmd)
        if cfg.switch_ramp_s > 0 and self.t_switch is not None:
            s = min(1.0, (t - self.t_switch) / cfg.switch_ramp_s)
            if s != self._ramp_scale:
                self._ramp_scale = s
                self.law.set_gain_scale(s)
                meas = self.measurement_applied
                if self.compensator is None and meas is not None:
                    self.law.set_measurement(meas)    # the scale acts at once, not at a frame
        kin = self.robot.kinematics(q)
        self.kin = kin
        queue = self.queue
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
            self.t_switch = t                     # the ramp again after a hold
            law.set_gain_scale(0.0)
            self._ramp_scale = None
            law.set_measurement(self.measurement_applied)
        self._hold_since = None
        comp = self.compensator
        if comp is not None and self.kin_applied is not None:   # the measurement, moved to now
            law.set_measurement_values(*comp.at(kin, x_prev))
        out = law.step(t - self.t0, q, dq, kin, dt)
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
        if mem is not None and mem.frozen and not self._freeze_logged:
            self._log_freeze(mem)
        return self._publish(tau, kin, None, dt_cmd)

    _freeze_logged = False
    _ie_warned = False
    _ramp_scale = None                        # the gain scale last set by the ramp

    def _in_box(self, x):
        x0, x1, x2 = x.tolist()                   # scalar compares: no arrays per tick
        b = self._box
        return b[0] <= x0 <= b[1] and b[2] <= x1 <= b[3] and b[4] <= x2 <= b[5]

    def _log_freeze(self, mem):
        self._freeze_logged = True
        if mem.frozen_at is None:
            return                                      # loaded frozen
        self._event("info", None, f"Psi_e frozen at t = {mem.frozen_at:.3f} s "
                    f"({mem.frozen_at - mem.t_start:.3f} s after the start of servoing), "
                    f"lambda_min(Psi_e) = {mem.lambda_min:.4g} (rho = {mem.rho:g})")

    def _stale_reason(self, t):
        if self.K is None:
            return f"invalid CameraInfo: {self.info_error}" if self.info_error else \
                "no CameraInfo yet"
        if self.measurement_t is None:
            if self.other_reference is not None and \
                    self.other_reference != self.active_reference():
                return (f"waiting for a measurement against {self.active_reference()!r} "
                        f"(measurements are against {self.other_reference!r})")
            return "no measurement yet"
        return f"measurement is {t - self.measurement_t:.3f} s old"

    def _apply_due(self, t):
        """Apply the queued measurements captured at or before t - vision_delay_s."""
        due = t - self.cfg.vision_delay_s + 1e-9
        queue = self.queue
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
                if self.last_learn_t is None:
                    weight = self.cfg.frame_period_s
                else:
                    weight = min(meas.t - self.last_learn_t, self.cfg.max_learning_gap_s)
                if weight > 0:
                    law.learn(meas.t - self.t0, meas, kin_img, weight)
                self.last_learn_t = meas.t
                self._check_ie(law.memory, t)
            law.set_measurement(meas)
            if self.compensator is not None and kin_img is not None:
                self.compensator.set_capture(meas.p, meas.R, meas.alpha, kin_img)
            if self.t_switch is None and self.cfg.ramp_at_start and \
                    self.cfg.switch_ramp_s > 0:
                self.t_switch = t                     # start-up ramp from here
                law.set_gain_scale(0.0)
                self._ramp_scale = None
                law.set_measurement(meas)
            self.kin_applied = kin_img
            self.measurement_applied = meas
            self.measurement_t = meas.t
            self.other_reference = None

    def _check_ie(self, mem, t):
        if mem.ie_missed and not mem.frozen and not self._ie_warned:
            self._ie_warned = True
            self._event("warning", None, f"no interval excitation at T_e = {mem.T_e:g} s after "
                        f"the start of servoing: lambda_min(Psi_e) = {mem.lambda_min:.4g} < "
                        f"rho = {mem.rho:g}; Psi_e keeps collecting and freezes once it "
                        f"reaches rho")

    def bad_joint_state(self, reason, dt=None):
        """Return the hold for an unusable joint state: damping on the last good one; logged.

        ``dt``: the time since the last command for the rate limit (the state's stamp is
        not known; None: one nominal step).
        """
        self.counts["bad_js"] += 1
        self._event("warning", "bad_js:" + reason[:24], f"{reason}: holding (damping on the "
                    f"last good velocity)")
        if self.state != ARMED:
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
        tau = np.zeros(self.n) if dq is None else -self.K_d * dq
        g = None
        if self.cfg.gravity_in_command and q is not None:
            g = kin.g if kin is not None else self.robot.gravity(q)
            tau = tau + g
        return self._publish(tau, kin, g, dt)

    _reached = True                   # the last command was not rate limited

    def _publish(self, tau, kin, g=None, dt=None):
        lim = self.limiter
        hit = False
        if self.cfg.gravity_in_command:
            if g is None:
                g = kin.g if kin is not None else None
            if g is None:
                g = np.zeros(self.n)
            if lim is not None:                 # the rate limit starts from g(q), not 0
                lim_tau, hit = lim(tau - g, dt)
                tau = lim_tau + g
        elif lim is not None:
            tau, hit = lim(tau, dt)
        self._reached = not hit
        if lim is not None and lim.rejected != self._rejected_seen:
            self._rejected_seen = lim.rejected
            self._event("warning", "limiter_nan", "non-finite torque into the limiter "
                        "rejected: the previous command is sent again")
        if not math.isfinite(float(tau @ tau)):              # never send NaN
            tau = self.tau.copy() if math.isfinite(float(self.tau @ self.tau)) else \
                np.zeros(self.n)
        self.tau = tau
        return tau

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


def rotation_from_quaternion(quat, tol=1e-3):
    """(3, 3) rotation of the quaternion (w, x, y, z); None unless finite and |q| = 1 +- tol."""
    w, x, y, z = (float(v) for v in quat)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and abs(n - 1.0) <= tol):
        return None
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
