"""Torque limits of the Panda/FR3 and a franka-like command limiter (ROS-free)."""

from dataclasses import dataclass, field
import math

import numpy as np

#: Joint torque limits [N m] and torque-rate limit [N m / s] of the Panda and the FR3.
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
DTAU_MAX = np.full(7, 1000.0)


@dataclass
class ClampCounts:
    """How many times each joint's command was clamped."""

    torque: np.ndarray = field(default_factory=lambda: np.zeros(7, dtype=np.int64))
    rate: np.ndarray = field(default_factory=lambda: np.zeros(7, dtype=np.int64))


class TorqueLimiter:
    """Clamp to ``tau_max`` [N m], then limit the change per step to ``dtau_max * dt``.

    ``dt`` is the nominal step [s]; :meth:`__call__` may be given the actual step (the
    robot time since the previous command; 0: no change). A torque with a NaN or inf is
    rejected: the previous command is returned and :attr:`rejected` counts it, so that the
    limiter's state stays finite.
    """

    def __init__(self, tau_max=TAU_MAX, dtau_max=DTAU_MAX, dt=0.001):
        self.tau_max = np.asarray(tau_max, dtype=float)
        self.dtau_max = np.asarray(dtau_max, dtype=float)
        self.dt = float(dt)
        self.step_max = self.dtau_max * dt
        self.counts = ClampCounts(np.zeros(self.tau_max.size, dtype=np.int64),
                                  np.zeros(self.tau_max.size, dtype=np.int64))
        self.last = np.zeros(self.tau_max.size)
        self.rejected = 0                 # non-finite torques rejected

    def reset(self, last=None):
        """Forget the previous command (the rate limit starts from ``last`` or zero)."""
        last = np.zeros(self.tau_max.size) if last is None else np.asarray(last, float)
        if np.all(np.isfinite(last)):
            self.last = last

    def __call__(self, tau, dt=None):
        """Return (limited torque, whether anything was clamped); counts every clamp."""
        if not math.isfinite(float(np.dot(tau, tau))) and not np.all(np.isfinite(tau)):
            self.rejected += 1                        # the previous command, unchanged
            return self.last.copy(), True
        clamped = np.minimum(np.maximum(tau, -self.tau_max), self.tau_max)
        step = self.step_max if dt is None else self.dtau_max * dt
        limited = np.minimum(np.maximum(clamped, self.last - step), self.last + step)
        hit = clamped != tau
        rate_hit = limited != clamped
        any_hit = bool(np.count_nonzero(hit) or np.count_nonzero(rate_hit))   # (.any() is slower)
        if any_hit:
            self.counts.torque += hit
            self.counts.rate += rate_hit
        self.last = limited
        return limited, any_hit
