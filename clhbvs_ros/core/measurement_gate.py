"""Which visual measurements the runtime takes, ROS-free: CameraInfo, stamps, gates, frames.

:class:`MeasurementGate` is the part of :class:`~clhbvs_ros.core.runtime.ControllerRuntime`
between the vision messages and the control law:

* the camera intrinsics (:func:`check_camera_info`: one rule for every node);
* the measurement queue, ordered by capture time, gated (image bounds from CameraInfo,
  plausible alpha, innovation against the last accepted measurement, point count, active
  reference); the runtime applies each ``vision_delay_s`` after capture (0: at the next
  tick);
* which reference a frame was measured against: at a reference switch the frame captured
  at the switch instant or later is measured against the new reference, whichever of the
  frame and the switch homography_node sees first; a frame captured before it is never used;
* in ``vision_delay_s`` mode, the announced frames a joint state must wait for
  (:meth:`MeasurementGate.must_wait`), with the wall-clock wait bounded per frame.

The gate does not own the time base: the runtime passes the stamps it needs (the newest
joint state, the capture time of the measurement applied, the start of the time base).
"""

from bisect import insort
from collections import deque
import math

import numpy as np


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


class MeasurementGate:
    """Intrinsics, measurement acceptance and the frames waited for; see the module doc.

    Parameters
    ----------
    config : :class:`~clhbvs_ros.core.runtime_config.RuntimeConfig`.
    references : name -> (N, 2) reference pixels (for the point count).
    counts : the runtime's counters ("rejected", "duplicate", "stale_reference" counted here).
    event : ``event(level, key, text)``, the runtime's event log.

    """

    def __init__(self, config, references, counts, event):
        self.cfg = config
        self.references = references
        self.counts = counts
        self._event = event
        self.K = None                     # (3, 3) intrinsics of the last valid CameraInfo [px]
        self.image_size = None            # (width, height) [px]
        self.info_error = None            # "field=value" of the last invalid CameraInfo
        self.other_reference = None       # a measurement came against this reference
        self._vision_down = False
        self._wait_since = {}
        self.reset()

    def reset(self):
        """Forget every frame and the last switch (a new time base)."""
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
        self.last_accepted = None
        self._innovation_rejects = 0
        self._wait_since.clear()

    def clear(self):
        """Forget the frames and the last switch (the joint-state clock jumped)."""
        self.queue.clear()
        self.expected.clear()
        self._wait_since.clear()
        self._resolved.clear()
        self._resolved_order.clear()
        self.t_reference = None
        self.previous_reference = None
        self.last_accepted = None

    def switched(self, t, previous):
        """At the switch at stamp t [s] from reference ``previous``: wait for the new one's."""
        self.t_reference = t
        self.previous_reference = previous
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
        self.last_accepted = None

    def no_camera_info(self):
        """Why there are no intrinsics (an invalid or no CameraInfo); None when there are."""
        if self.K is not None:
            return None
        return f"invalid CameraInfo: {self.info_error}" if self.info_error else \
            "no CameraInfo yet"

    def why_not_measured(self, active, last_t):
        """Return why there is no recent measurement of the tag (None: there is one).

        ``active``: the reference in force; ``last_t``: the newest joint state's stamp [s].
        """
        if self.K is None:
            return self.no_camera_info()
        meas = self.last_accepted
        if meas is None:
            if self.other_reference is not None and self.other_reference != active:
                return (f"the measurements are against {self.other_reference!r}, the active "
                        f"reference is {active!r}")
            return "no measurement yet (the tag is not seen)"
        age = last_t - meas.t
        if age > self.cfg.measurement_timeout_s:
            return (f"the tag has not been seen for {age:.3f} s (measurement_timeout_s = "
                    f"{self.cfg.measurement_timeout_s:g} s)")
        return None

    # -- inputs -------------------------------------------------------------------------
    def camera_info(self, k, width, height):
        """Take K and the image size; return (ok, the new K or None when unchanged)."""
        K, err = check_camera_info(k, width, height)
        if err is not None:
            self.info_error = err
            self._event("warning", "bad_info", f"invalid CameraInfo: {err}")
            return False, None
        self.info_error = None
        changed = None
        if self.K is None or not np.array_equal(K, self.K):
            self.K = changed = K
        self.image_size = (int(width), int(height))
        return True, changed

    def announce_frame(self, t_img, measurement_t):
        """Announce that the frame captured at t_img will be measured (vision_delay_s mode).

        ``measurement_t``: capture time of the measurement applied [s] (None: none).
        """
        if self.cfg.vision_delay_s <= 0:
            return
        if measurement_t is not None and t_img <= measurement_t:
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

    def resolve_frame(self, t_img, accepted=False):
        """Record that the frame at t_img has its measurement (or is lost): not waited for."""
        self._forget_frame(t_img)
        if t_img not in self._resolved:
            order = self._resolved_order
            order.append(t_img)
            if len(order) > 256:
                self._resolved.pop(order.popleft(), None)
        self._resolved[t_img] = accepted

    def accept(self, t_img, reference, points, R, active, last_t, measurement_t):
        """Queue the measurement of the image captured at t_img [s]; False if rejected.

        ``points``: (N, 3) [u, v, alpha] per point; ``R``: (3, 3) R_tilde; ``reference``:
        the name of the reference it is against; ``active``: the reference in force;
        ``last_t``: the newest joint state's stamp [s]; ``measurement_t``: capture time of
        the measurement applied [s] (None: none). A second measurement of a frame whose
        measurement was accepted (the same capture time: sim_bridge repeats a frame in
        lockstep when no command comes) is dropped without a word.
        """
        if self._resolved.get(t_img):
            self.counts["duplicate"] += 1
            return False
        cfg = self.cfg
        last = last_t
        if last is not None and t_img > last + cfg.measurement_timeout_s:
            # captured after the newest joint state: an image of the run before a clock reset
            # still in flight; not resolved, so the real frame with this stamp is taken later
            self.counts["rejected"] += 1
            self._event("warning", "future_meas", f"measurement at t = {t_img:.3f} s rejected: "
                        f"captured more than measurement_timeout_s after the newest joint "
                        f"state ({last:.3f} s)")
            return False
        if self.t_reference is not None and t_img < self.t_reference - 1e-9:
            # captured before the last switch: against the old reference it is of no use,
            # against the new one it would depend on whether homography_node saw the
            # switch before this frame (a race): never used
            self.resolve_frame(t_img)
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
        self.resolve_frame(t_img)
        if reference != active:
            self.other_reference = reference
            self._event("warning", "other_ref", f"measurement at t = {t_img:.3f} s is against "
                        f"reference {reference!r} while {active!r} is active: ignored")
            return False
        pts = np.asarray(points, dtype=float)
        why = self._why_rejected(t_img, pts, R, len(self.references[active]), measurement_t)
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

    def _why_rejected(self, t_img, pts, R, n_ref, measurement_t):
        """Return why the gates refuse one measurement against the active one, or None."""
        cfg = self.cfg
        why = None
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] != n_ref:
            why = f"{pts.shape[0] if pts.ndim == 2 else pts.size} points, the reference has " \
                  f"{n_ref}"
        elif not np.all(np.isfinite(pts)) or not np.all(np.isfinite(R)):
            why = f"non-finite values u, v, alpha = {pts.ravel().tolist()}"
        elif self.K is None:
            why = self.no_camera_info()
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
        if why is None and measurement_t is not None and t_img <= measurement_t:
            why = f"captured before the measurement already applied ({measurement_t:.3f}" \
                  f" s)"
        if why is None and self.last_accepted is not None and \
                0 < t_img - self.last_accepted.t <= cfg.measurement_timeout_s:
            why = self._innovation(t_img, pts, R)
        return why

    def _innovation(self, t_img, pts, R):
        """Return the jump the innovation gate refuses (against the last accepted), or None."""
        cfg = self.cfg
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
                return f"jump from the last accepted one: |du|, |dv| = {du:.1f}, " \
                       f"{dv:.1f} px, |d ln alpha| = {dla:.3f}, R_tilde turned by " \
                       f"{dth:.3f} rad"
            self._event("warning", None, f"measurement at t = {t_img:.3f} s: "
                        f"{self._innovation_rejects - 1} consecutive jumps, taking it "
                        f"as a new track")
        return None

    def newest_due(self, t):
        """Return the newest queued measurement due at t (the older due ones are dropped)."""
        due = t - self.cfg.vision_delay_s + 1e-9
        queue = self.queue
        while len(queue) > 1 and queue[1].t <= due:
            queue.pop(0)
        return queue[0] if queue and queue[0].t <= due else None

    # -- deferral (vision_delay_s > 0) ----------------------------------------------------
    def must_wait(self, t, wall, t0, last_t):
        """Whether the joint state stamped t must wait for an announced frame's measurement.

        ``wall``: wall-clock time [s]; ``t0``: the time base's first stamp [s] (None: no
        joint state yet); ``last_t``: the newest accepted joint state's stamp [s]. The
        wall-clock wait of each frame counts from the first joint state that waited for it
        (a newer joint state does not restart it); after vision_wait_timeout_s the frame is
        given up (logged) and, until a measurement comes again, no joint state waits.
        """
        cfg = self.cfg
        if cfg.vision_delay_s <= 0 or self._vision_down:
            return False
        if not self.expected:
            if self.K is not None or t0 is None or self._first_frame_assumed:
                return False
            # no CameraInfo yet (its first one lost while the links were matching): in
            # lockstep the first frame is captured with the first joint state, so that frame
            # is waited for as if announced (the bridge publishes it again)
            self._first_frame_assumed = True
            self.expected.append(t0)
        last = last_t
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
