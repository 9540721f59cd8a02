"""The rules of :class:`~clhbvs_ros.core.runtime.ControllerRuntime`: its configuration (SI units).

One definition of the runtime's defaults: controller_node declares its parameters from
:class:`RuntimeConfig`'s fields and the offline simulator builds one; :meth:`RuntimeConfig.check`
refuses values the runtime cannot run with.
"""

from dataclasses import dataclass, field

import numpy as np

#: Where b_x_hat may be [m] (x_min, x_max, y_min, y_max, z_min, z_max in the base frame): an
#: estimate outside is clipped to it. One default for the node and the offline simulator.
WORKSPACE_BOX = (-2.0, 2.0, -2.0, 2.0, -1.0, 2.0)

#: A hold at least this long restarts the gain ramp when servoing resumes [s]
#: (ramp_at_start); a single held tick does not.
RAMP_AFTER_HOLD_S = 0.05
#: values of :attr:`RuntimeConfig.arming`
ARMING_MODES = ("start", "auto", "service")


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

    def check(self):
        """Raise ValueError for an arming mode or torque_scale the runtime cannot run with."""
        if self.arming not in ARMING_MODES:
            raise ValueError(f"arming = {self.arming!r}: must be one of {ARMING_MODES}")
        if not 0.0 < self.torque_scale <= 1.0:
            raise ValueError(f"torque_scale = {self.torque_scale}: must be in (0, 1]")
