"""Notices a silent or stopped robot from its joint-state stream (ROS-free).

franka_ros2's forward_command_controller applies the last torque command every 1 ms with no
timeout. A controller that goes on commanding a robot whose joint states stopped (the
stream is silent) or stopped changing (franka_hardware after a reflex re-publishes the same
state) would leave its last torque applied when the robot comes back. The controller asks
:meth:`RobotWatchdog.check` on every joint state and on a timer; on a reason it publishes one
zero torque (the robot holds itself against gravity) and stops commanding until the robot
is back (a new joint state, one that differs from the frozen one).
"""

import numpy as np


class RobotWatchdog:
    """Silence and frozen-state detection on wall-clock times.

    Parameters
    ----------
    silence_s : a robot whose last joint state is older than this is silent [s, wall].
    frozen_s : joint states bit-identical (q, dq and whatever else is given) for this long,
        while the controller commands a torque above ``active_torque``, mean a stopped robot
        [s, wall] (a servoed arm moves); <= 0: no frozen check.
    active_torque : |tau| [N m] above which a command counts as commanding (0.05: torques a
        real arm's friction holds, e.g. a converged servo's, do not count).

    """

    def __init__(self, silence_s=0.1, frozen_s=0.2, active_torque=0.05):
        if not silence_s > 0:
            raise ValueError(f"silence_s = {silence_s} must be > 0")
        self.silence_s = float(silence_s)
        self.frozen_s = float(frozen_s)
        self.active_torque = float(active_torque)
        self.last_arrival = None        # wall time of the last joint state
        self.last_command = None        # wall time of the last command (its answer)
        self._values = None             # bytes of (q, dq, effort) of the last joint state
        self._changed_at = None         # wall time the values last changed
        self._commanding_since = None   # wall time of the first non-zero command in a row
        self.stopped = None             # the reason commanding stopped, or None

    def joint_state(self, now, q, dq, effort=()):
        """Record a joint state arriving at wall time ``now``; return True if it revives.

        A stopped watchdog revives on a joint state after silence, or on one whose values
        differ from the frozen ones.
        """
        if type(q) is np.ndarray and type(dq) is np.ndarray and q.dtype == dq.dtype == \
                np.float64 and not len(effort):       # the 1 kHz case: the same bytes, faster
            values = q.tobytes() + dq.tobytes()
        else:
            values = np.concatenate([np.ravel(q), np.ravel(dq), np.ravel(effort)]).tobytes()
        changed = values != self._values
        if changed or self._changed_at is None:
            self._changed_at = now
        self._values = values
        self.last_arrival = now
        if self.stopped is not None and (changed or self.stopped.startswith("no joint state")):
            self.stopped = None
            self._commanding_since = None
            return True
        return False

    def commanded(self, now, tau):
        """Record the torque just published (the frozen check runs while it is non-zero).

        The silence window counts from the later of the last joint state and this command:
        a joint state answered late (the controller waited for a frame's measurement, the
        robot in lockstep waited for the controller) is no silence of the robot's.
        """
        self.last_command = now
        a = self.active_torque
        if tau.max() > a or tau.min() < -a:        # max |tau_i| > a
            if self._commanding_since is None:
                self._commanding_since = now
        else:
            self._commanding_since = None

    def check(self, now, grace=0.0):
        """Return why commanding must stop (a new reason once), else None.

        ``grace`` [s] lengthens the silence allowed (a joint state kept unanswered on
        purpose may wait that long: the robot may be waiting for the answer).
        """
        if self.stopped is not None or self.last_arrival is None:
            return None
        last = self.last_arrival if self.last_command is None else \
            max(self.last_arrival, self.last_command)
        if now - last > self.silence_s + grace:
            self.stopped = (f"no joint state for {now - last:.3f} s "
                            f"(> {self.silence_s + grace:g} s): the robot is silent")
            return self.stopped
        if self._commanding_since is not None and self.frozen_s > 0:
            # time covered by identical joint states (a pause without any is silence)
            frozen_for = self.last_arrival - max(self._changed_at, self._commanding_since)
            if frozen_for > self.frozen_s:
                self.stopped = (f"joint states unchanged for {frozen_for:.3f} s while "
                                f"commanding (> {self.frozen_s:g} s): the robot has stopped")
                return self.stopped
        return None
