"""The last stage of every command of the controller runtime, ROS-free: limits, never NaN.

:class:`TorqueOutput` turns the torque a tick wants into the one published: the torque
limits and the rate limit per unit of robot time (each command changes by at most
``dtau_max`` times the joint-state time since the previous command, at most one nominal
step, so a 10 kHz stream gets a tenth of the 1 kHz step per message; one message = one
step whatever the stamps say), applied to the command without g(q) when the command
includes gravity (as on a robot that adds gravity itself), and never a non-finite value.
It also knows the safe command (zero, or g(q) minus K_d dq) and the hold (damping, plus g(q)
with gravity in the command), which the rate limit ramps to.
"""

import math

import numpy as np


class TorqueOutput:
    """Safe torque, hold torque and the limited, finite command; see the module doc.

    Parameters
    ----------
    robot : :class:`~clhbvs_ros.core.robot_model.RobotModel` (g(q) [N m]).
    K_d : (n,) hold damping [N m s/rad].
    limiter : :class:`~clhbvs_ros.core.limits.TorqueLimiter` or None (no limits).
    gravity_in_command : commands include g(q).
    event : ``event(level, key, text)``, the runtime's event log.

    """

    def __init__(self, robot, K_d, limiter, gravity_in_command, event):
        self.robot = robot
        self.K_d = K_d
        self.n = K_d.size
        self.limiter = limiter
        self.gravity_in_command = gravity_in_command
        self._event = event
        self.tau = np.zeros(self.n)       # last published command [N m]
        self.t_cmd = None                 # stamp of the last command [s] (rate limit)
        self.reached = True               # the last command was not rate limited
        self._rejected_seen = 0

    def command_dt(self, t):
        """Robot time since the last command for the rate limit (None: one nominal step)."""
        last = self.t_cmd
        if last is None:
            return None
        d = t - last
        nominal = self.limiter.dt if self.limiter is not None else 1e-3
        if d >= nominal * (1.0 - 1e-6):
            return None
        return d if d > 0.0 else 0.0

    def safe_torque(self, q, dq, damping=True):
        """Return (the safe command, g or None): zero, or g(q) (- K_d dq) with gravity."""
        if not self.gravity_in_command or q is None:
            return np.zeros(self.n), None
        g = self.robot.gravity(q)
        return (g - self.K_d * dq if damping and dq is not None else g.copy()), g

    def hold_torque(self, q, dq, kin):
        """Return (the hold command, g or None): - K_d dq, plus g(q) with gravity.

        Zero without ``dq``; g(q) from ``kin`` when given.
        """
        tau = np.zeros(self.n) if dq is None else -self.K_d * dq
        g = None
        if self.gravity_in_command and q is not None:
            g = kin.g if kin is not None else self.robot.gravity(q)
            tau = tau + g
        return tau, g

    def publish(self, tau, kin, g=None, dt=None):
        """Return the command to send for ``tau`` [N m]: limited, rate limited, finite.

        ``dt``: robot time since the last command (None: one nominal step); a non-finite
        command is replaced by the previous one (or zero).
        """
        lim = self.limiter
        hit = False
        if self.gravity_in_command:
            if g is None:
                g = kin.g if kin is not None else None
            if g is None:
                g = np.zeros(self.n)
            if lim is not None:                 # the rate limit starts from g(q), not 0
                lim_tau, hit = lim(tau - g, dt)
                tau = lim_tau + g
        elif lim is not None:
            tau, hit = lim(tau, dt)
        self.reached = not hit
        if lim is not None and lim.rejected != self._rejected_seen:
            self._rejected_seen = lim.rejected
            self._event("warning", "limiter_nan", "non-finite torque into the limiter "
                        "rejected: the previous command is sent again")
        if not math.isfinite(float(tau @ tau)):              # never send NaN
            tau = self.tau.copy() if math.isfinite(float(self.tau @ self.tau)) else \
                np.zeros(self.n)
        self.tau = tau
        return tau
