"""When to take a hand-eye view from live streams: stillness, novelty, pairing by stamp.

No ROS here: ``calibrate_hand_eye --live`` (:mod:`clhbvs_ros.hand_eye_live`) feeds a
:class:`ViewCollector` the joint states and the tag's corners as they come and prints what
it answers. Everything is decided on the messages' stamps, never on their arrival: a frame
is paired with the joint positions interpolated at its capture stamp, and the arm counts as
still at that stamp when every joint state of the ``still_s`` before it moved slower than
``still_speed`` (the norm of the joint velocities).

A view is taken once per still pose: when the arm has been still for ``still_s``, the tag
is seen in the current frame and in at least half of the window's frames, and the pose (the
median of the window's frames: corners and joint positions) is at least
``min_rotation_deg`` away from every view taken (the flange's rotation). A pose that is too
close is reported once and not taken; the arm must move (faster than ``still_speed``)
before the next pose is judged. What the views still lack is the advice of
:func:`~clhbvs_ros.core.hand_eye.check_views`, the one the offline path gives.
"""

import bisect
import collections
from dataclasses import dataclass

import numpy as np

from .hand_eye import CalibrationError, View, check_views, rotation_angle_deg, still_points

#: the arm is still below this joint speed (norm of the joint velocities) [rad/s]
STILL_SPEED = 0.01
#: ... for this long before a view is taken [s of stamps]
STILL_S = 0.5
#: a new view's flange rotation from every earlier view [deg]
MIN_ROTATION_DEG = 5.0
#: joint states farther apart than this leave a gap: the arm is not known to be still [s]
MAX_GAP_S = 0.1
#: joint states kept for pairing late frames [s of stamps]
HISTORY_S = 5.0
#: frames waiting for the joint states of their stamp, at most
MAX_PENDING = 300


@dataclass
class Taken:
    """A view was taken (``index`` counts from 1)."""

    view: View
    index: int
    stamp: float
    frames: int                      # frames of the still window it is the median of
    nearest: int = None              # index of the nearest earlier view; None: the first
    rotation_deg: float = None       # its rotation from that view [deg]
    missing: str = None              # check_views' advice; None: the views can be solved


@dataclass
class Skipped:
    """A still pose with the tag in sight was not taken: too close to view ``nearest``."""

    stamp: float
    nearest: int
    rotation_deg: float


class ViewCollector:
    """Take views from joint states and corner frames as they come (see the module doc).

    ``ee_pose(q) -> (b_R_e, b_t_e)``: the flange pose of joint positions.
    ``joint_state`` and ``corners`` return a list of events (:class:`Taken`,
    :class:`Skipped`); :attr:`status` says what the collector waits for.
    """

    def __init__(self, ee_pose, n_views, still_speed=STILL_SPEED, still_s=STILL_S,
                 min_rotation_deg=MIN_ROTATION_DEG, max_gap_s=MAX_GAP_S,
                 history_s=HISTORY_S, board=False):
        if n_views < 1 or not still_speed > 0 or not still_s > 0 or min_rotation_deg < 0:
            raise ValueError(f"n_views {n_views}, still_speed {still_speed}, still_s "
                             f"{still_s}, min_rotation_deg {min_rotation_deg}: out of range")
        self.ee_pose, self.n_views = ee_pose, int(n_views)
        self.board = bool(board)         # a board's points come as (M, 3) [u, v, point id]
        self.target = "board" if self.board else "tag"
        self.still_speed, self.still_s = float(still_speed), float(still_s)
        self.min_rotation_deg, self.max_gap_s = float(min_rotation_deg), float(max_gap_s)
        self.history_s = max(float(history_s), 2.0 * self.still_s)
        self.views = []
        self._t, self._q, self._speed = [], [], []       # joint states (stamp order)
        self._moves = []                 # stamps of motion (a fast sample, a gap, a restart)
        self._pending = collections.deque()               # frames waiting for joint states
        self._frames = collections.deque()                # (t, pixels, q) paired, recent
        self._judged = None              # start of the still period already judged
        self.dropped = 0                 # frames that could not be paired
        self.status = "waiting for joint states"
        self.status_kind = "no_joint_states"

    @property
    def done(self):
        """True once ``n_views`` views are taken."""
        return len(self.views) >= self.n_views

    # -- inputs -------------------------------------------------------------------------
    def joint_state(self, t, q, dq=None):
        """Add a joint state (stamp [s], positions, velocities or None); return events."""
        t, q = float(t), np.asarray(q, dtype=float)
        if self._t and t <= self._t[-1]:
            if t < self._t[-1] - self.max_gap_s:          # the clock restarted (a reset)
                self._t, self._q, self._speed, self._moves = [], [], [], []
                self._frames.clear()
                self._judged = None
            else:
                return []                                 # a repeated or reordered stamp
        if dq is not None and len(dq) == len(q) and np.all(np.isfinite(dq)):
            speed = float(np.linalg.norm(dq))
        elif self._t:
            speed = float(np.linalg.norm(q - self._q[-1]) / (t - self._t[-1]))
        else:
            speed = 0.0
        if not self._t or t - self._t[-1] > self.max_gap_s or speed >= self.still_speed:
            self._moves.append(t)        # not known still up to here
        self._t.append(t)
        self._q.append(q)
        self._speed.append(speed)
        self._trim()
        return self._process()

    def corners(self, t, pixels):
        """Add a frame's points at its stamp; return events.

        ``pixels``: one tag's corners (4, 2) [px], or a board's seen points (M, 3) [u, v,
        point id] (``board=True``), as feature_node publishes them; None or empty: nothing
        found.
        """
        if pixels is not None:
            pixels = np.asarray(pixels, dtype=float)
            shape_ok = pixels.ndim == 2 and pixels.shape[1] == 3 and len(pixels) > 0 \
                if self.board else pixels.shape == (4, 2)
            if not shape_ok or not np.all(np.isfinite(pixels)):
                pixels = None
        self._pending.append((float(t), pixels))
        while len(self._pending) > MAX_PENDING:
            self._pending.popleft()
            self.dropped += 1
        return self._process()

    # -- decisions ------------------------------------------------------------------------
    def _trim(self):
        cut = bisect.bisect_left(self._t, self._t[-1] - self.history_s)
        if cut > 1000:                   # in blocks: list slicing is O(n)
            del self._t[:cut], self._q[:cut], self._speed[:cut]
        mcut = bisect.bisect_left(self._moves, self._t[0])
        if mcut > 100:
            del self._moves[:mcut - 1]   # keep the last move before the buffer

    def _process(self):
        events = []
        while self._pending and self._t and self._pending[0][0] <= self._t[-1]:
            t, pixels = self._pending.popleft()
            ev = self._frame(t, pixels)
            if ev is not None:
                events.append(ev)
        if not self._t:
            self._set("no_joint_states", "waiting for joint states")
        return events

    def q_at(self, t):
        """Joint positions interpolated at stamp ``t``, or None (outside, or in a gap)."""
        i = bisect.bisect_left(self._t, t)
        if i >= len(self._t) or (i == 0 and self._t[0] > t):
            return None
        if self._t[i] == t:
            return self._q[i]
        t0, t1 = self._t[i - 1], self._t[i]
        if t1 - t0 > self.max_gap_s:
            return None
        w = (t - t0) / (t1 - t0)
        return (1.0 - w) * self._q[i - 1] + w * self._q[i]

    def still_since(self, t):
        """Stamp from which the arm has been still up to ``t`` (the last motion before it)."""
        i = bisect.bisect_right(self._moves, t)
        return self._moves[i - 1] if i else self._t[0]

    def _set(self, kind, text):
        self.status_kind, self.status = kind, text

    def _frame(self, t, pixels):
        q = self.q_at(t)
        if q is None:
            self.dropped += 1
            return None
        self._frames.append((t, pixels, q))
        while self._frames and self._frames[0][0] < t - 2.0 * self.still_s:
            self._frames.popleft()
        if self.done:
            return None
        start = self.still_since(t)
        i = max(bisect.bisect_right(self._t, t) - 1, 0)
        if self._speed[i] >= self.still_speed:
            self._set("moving", f"the arm moves ({self._speed[i]:.3f} rad/s)")
            return None
        if t - start < self.still_s:
            self._set("settling", f"still for {t - start:.2f} of {self.still_s:g} s")
            return None
        if start == self._judged:
            self._set("judged", "this pose is judged: move the arm to the next pose")
            return None
        if pixels is None:
            self._set("no_tag", f"the arm is still but the {self.target} is not seen")
            return None
        window = [(p, qq) for tt, p, qq in self._frames
                  if tt > start and tt >= t - self.still_s]
        seen = [(p, qq) for p, qq in window if p is not None]
        pix, ids = still_points([p for p, _ in window])
        if pix is None:
            self._set("no_tag", f"the {self.target} is seen in {len(seen)} of the still "
                      f"window's {len(window)} frames")
            return None
        self._judged = start
        q_view = np.median([qq for _, qq in seen], axis=0)
        b_R_e, b_t_e = self.ee_pose(q_view)
        view = View(np.asarray(b_R_e), np.asarray(b_t_e), pix, q_view, t, ids)
        nearest, rot = None, None
        if self.views:
            angles = [rotation_angle_deg(v.b_R_e.T @ view.b_R_e) for v in self.views]
            k = int(np.argmin(angles))
            nearest, rot = k + 1, float(angles[k])
            if rot < self.min_rotation_deg:
                self._set("judged", f"this pose is {rot:.1f} deg from view {nearest} (at "
                          f"least {self.min_rotation_deg:g} from every view): move on")
                return Skipped(t, nearest, rot)
        self.views.append(view)
        try:
            check_views(self.views, what=self.target)
            missing = None
        except CalibrationError as exc:
            missing = str(exc)
        self._set("judged", f"view {len(self.views)} taken: move the arm to the next pose")
        return Taken(view, len(self.views), t, len(seen), nearest, rot, missing)


def taken_line(ev, n_views):
    """One line for a taken view (what ``calibrate_hand_eye --live`` prints)."""
    where = "the first view" if ev.nearest is None else \
        f"rotation {ev.rotation_deg:.1f} deg from the nearest view ({ev.nearest})"
    need = "nothing missing (enough to solve)" if ev.missing is None else \
        f"still missing: {ev.missing}"
    return (f"view {ev.index}/{n_views} taken at t = {ev.stamp:.3f} s ({ev.frames} frames): "
            f"{where}; {need}")


def skipped_line(ev, min_rotation_deg):
    """One line for a still pose that was not taken."""
    return (f"pose at t = {ev.stamp:.3f} s not taken: rotation {ev.rotation_deg:.1f} deg "
            f"from view {ev.nearest} (at least {min_rotation_deg:g} deg from every view): "
            f"move to a new pose")
