"""Joint-state history, looked up by time (ROS-free).

The learning law needs the robot kinematics at each image's capture time (a 30 Hz
camera's features paired with the current kinematics bias the estimate by about 2.7 cm).
A ring buffer of (t, q, dq) gives them by linear interpolation.
"""

import numpy as np


class JointStateBuffer:
    """Ring buffer of joint states; ``at(t)`` interpolates q and dq linearly.

    Parameters
    ----------
    capacity : number of samples kept (1000 = 1 s at 1 kHz).
    n : number of joints.

    """

    def __init__(self, capacity=2000, n=7):
        self.t = np.full(capacity, -np.inf)
        self.q = np.zeros((capacity, n))
        self.dq = np.zeros((capacity, n))
        self.capacity = capacity
        self.count = 0

    def clear(self):
        """Forget everything."""
        self.t[:] = -np.inf
        self.count = 0

    def push(self, t, q, dq):
        """Append a sample; t must increase (the caller rejects out-of-order states)."""
        i = self.count % self.capacity
        self.t[i] = t
        self.q[i] = q
        self.dq[i] = dq
        self.count += 1

    def span(self):
        """(oldest, newest) time held, or None when empty."""
        if self.count == 0:
            return None
        newest = self.t[(self.count - 1) % self.capacity]
        oldest = self.t[0] if self.count <= self.capacity else self.t[self.count % self.capacity]
        return float(oldest), float(newest)

    def at(self, t):
        """(q, dq) at time t, interpolated; None when t is outside the buffer's span."""
        sp = self.span()
        if sp is None or not sp[0] <= t <= sp[1]:
            return None
        n = min(self.count, self.capacity)
        start = (self.count - n) % self.capacity
        order = (np.arange(n) + start) % self.capacity
        ts = self.t[order]
        j = int(np.searchsorted(ts, t))
        if j < n and ts[j] == t:
            k = order[j]
            return self.q[k].copy(), self.dq[k].copy()
        k0, k1 = order[j - 1], order[j]
        w = (t - ts[j - 1]) / (ts[j] - ts[j - 1])
        return ((1 - w) * self.q[k0] + w * self.q[k1], (1 - w) * self.dq[k0] + w * self.dq[k1])
