"""The controller runtime's time, ROS-free: joint-state stamp jumps and the reference schedule.

:class:`StampCheck` decides which joint-state stamps the runtime goes on from: a stamp that
jumps by more than ``time_jump_s`` either way (or does not increase) is held as suspect;
only ``stamp_confirm`` consecutive states that go on from it confirm it, so a single
outlier stamp never moves the schedule or the learning memory.
:class:`ReferenceSchedule` is the reference in force: ``switch_period_s`` per reference,
counted from arming.
"""


class StampCheck:
    """The jump rule of the joint-state stamps (``time_jump_s`` [s], ``stamp_confirm``)."""

    def __init__(self, time_jump_s, stamp_confirm):
        self.time_jump_s = time_jump_s
        self.stamp_confirm = stamp_confirm
        self.suspect = None               # (first stamp, last stamp, count)

    def check(self, t, last):
        """Check stamp t [s] against the last accepted one (None: none yet).

        Returns (hold reason or None, jump): ``jump`` is None, or (d, first) for a confirmed
        jump of d = t - last [s] whose first stamp was ``first`` [s].
        """
        if last is None:
            return None, None
        d = t - last
        if 0.0 < d <= self.time_jump_s:
            self.suspect = None
            return None, None
        s = self.suspect
        if s is not None and 0.0 < t - s[1] <= self.time_jump_s:
            s = (s[0], t, s[2] + 1)
        else:
            s = (t, t, 1)
        self.suspect = s
        if s[2] < self.stamp_confirm:
            what = "is not newer than" if d <= 0 else "jumps ahead of"
            return (f"joint state at t = {t:.4f} s {what} the previous one ({last:.4f} s): "
                    f"held until {self.stamp_confirm} consecutive states confirm it"), None
        self.suspect = None               # confirmed: the clock really jumped
        return None, (d, s[0])


class ReferenceSchedule:
    """Which reference is in force.

    ``sequence`` in order, ``period`` [s] each (<= 0: the first stays), counted from the
    stamp the runtime armed at. Attributes: ``index`` of the reference in force (-1: none
    selected yet); ``origin`` of the schedule [s] (None: not running); ``armed_at`` the
    stamp an auto-arm starts it from.
    """

    def __init__(self, sequence, period):
        self.sequence = sequence
        self.period = period
        self.armed_at = None
        self.reset()

    def reset(self):
        """No reference selected, the schedule not running (a new time base)."""
        self.index = -1
        self.origin = None

    def active(self):
        """Name of the reference in force."""
        return self.sequence[max(self.index, 0)]

    def index_at(self, t, armed):
        """Return the index of the reference due at stamp t [s].

        While ``armed``, the schedule runs (from t, or from ``armed_at``, at its first armed
        call); otherwise the reference in force stays.
        """
        period = self.period
        seq = self.sequence
        origin = self.origin
        if origin is None and armed:
            # from arming (auto_arm: from the capture of the measurement that armed it);
            # a re-arm goes on with the reference in force, for a full period
            start = t if self.armed_at is None else self.armed_at
            self.armed_at = None
            origin = self.origin = start - max(self.index, 0) * max(period, 0.0)
        if origin is None:                        # not armed: the schedule does not run
            return max(self.index, 0)
        return 0 if period <= 0 else min(int((t - origin) / period + 1e-9), len(seq) - 1)
