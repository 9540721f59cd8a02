"""The learning samples the controller runtime feeds the law, ROS-free, and their events.

One sample per applied image, with the kinematics at the image's capture time (eq. 9: the
runtime interpolates its joint-state ring buffer), weighted by the time since the previous
image learned (at most ``max_learning_gap_s``; the first image weighs ``frame_period_s``).
The memory's milestones are logged once: interval excitation missed at T_e (eq. 29; the
memory then keeps collecting, see :mod:`clhbvs_ros.core.learning`) and its freeze.
"""


class LearningFeed:
    """Weights the learning samples and logs the memory's milestones.

    Parameters: ``frame_period_s`` the weight of the first image [s] (0: it only starts the
    clock); ``max_learning_gap_s`` the largest weight [s]; ``event(level, key, text)`` the
    runtime's event log. Attribute ``last_t``: capture time of the last image learned [s]
    (None: none since the time base or arming started).
    """

    def __init__(self, frame_period_s, max_learning_gap_s, event):
        self.frame_period_s = frame_period_s
        self.max_learning_gap_s = max_learning_gap_s
        self._event = event
        self.last_t = None
        self.freeze_logged = False
        self._ie_warned = False

    def add(self, law, meas, kin_img, t0):
        """Give ``law`` the sample of measurement ``meas``.

        ``kin_img``: the kinematics at its capture time; ``t0``: the time base's origin [s].
        """
        if self.last_t is None:
            weight = self.frame_period_s
        else:
            weight = min(meas.t - self.last_t, self.max_learning_gap_s)
        if weight > 0:
            law.learn(meas.t - t0, meas, kin_img, weight)
        self.last_t = meas.t
        mem = law.memory
        if mem.ie_missed and not mem.frozen and not self._ie_warned:
            self._ie_warned = True
            self._event("warning", None, f"no interval excitation at T_e = {mem.T_e:g} s after "
                        f"the start of servoing: lambda_min(Psi_e) = {mem.lambda_min:.4g} < "
                        f"rho = {mem.rho:g}; Psi_e keeps collecting and freezes once it "
                        f"reaches rho")

    def log_freeze(self, mem):
        """Log the freeze of Psi_e once (the caller checks ``freeze_logged`` first)."""
        self.freeze_logged = True
        if mem.frozen_at is None:
            return                                      # loaded frozen
        self._event("info", None, f"Psi_e frozen at t = {mem.frozen_at:.3f} s "
                    f"({mem.frozen_at - mem.t_start:.3f} s after the start of servoing), "
                    f"lambda_min(Psi_e) = {mem.lambda_min:.4g} (rho = {mem.rho:g})")
