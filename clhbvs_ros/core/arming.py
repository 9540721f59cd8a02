"""Arming of the controller runtime, ROS-free: its states and their transitions.

:class:`Arming` is the state machine of :class:`~clhbvs_ros.core.runtime.ControllerRuntime`
(:attr:`~clhbvs_ros.core.runtime.ControllerRuntime.state`): ``disarmed``, ``armed``,
``disarming``, ``stopped``. A runtime that is not armed commands the safe torque (zero, or
g(q) plus damping when the command includes gravity; :mod:`clhbvs_ros.core.torque_output`),
does not learn, and its schedule, T_e clock and start-up ramp do not run; arming starts
them from the tick after it (the command then rises from the one the robot applies, rate
limited), and disarming / stopping ramp the command to the safe torque at the rate limit.

How it arms (:attr:`~clhbvs_ros.core.runtime_config.RuntimeConfig.arming`): ``start`` armed
from the first joint state (the offline simulator); ``auto`` disarmed until the first tick
a measurement is due, once (a disarm is not undone); ``service`` disarmed until
:meth:`Arming.arm`.
"""

#: states of :attr:`Arming.state`
DISARMED, ARMED, DISARMING, STOPPED = "disarmed", "armed", "disarming", "stopped"
#: The start of every refusal of :meth:`Arming.arm`.
REFUSED = "cannot arm: "
#: The reasons of ControllerRuntime.why_not_ready that pass on their own: an input not
#: received yet, a time jump not confirmed yet.
NOT_READY_YET = ("no joint state yet", "the joint-state time jumped", "no CameraInfo yet",
                 "no measurement yet")


def refusal_passes(message):
    """Return True when an arm refusal (``message``) passes on its own (NOT_READY_YET)."""
    return message.startswith(REFUSED) and \
        message.removeprefix(REFUSED).startswith(NOT_READY_YET)


class Arming:
    """The arming state machine; transitions are logged through ``event(level, key, text)``.

    Attributes: ``state`` (one of the four); ``reason`` of the last transition; ``changed``
    set at every transition (the caller clears it); ``pending`` armed, the schedule etc.
    start at the next tick; ``disarm_to`` DISARMED or STOPPED once the ramp is done;
    ``ever_armed`` (auto arms once).
    """

    def __init__(self, mode, event):
        self.mode = mode
        self._event = event
        self.state = ARMED if mode == "start" else DISARMED
        self.reason = "armed from the start" if self.state == ARMED else \
            ("arms itself at the first measurement" if mode == "auto" else
             "waiting for arm")
        self.changed = True
        self.pending = False
        self.disarm_to = None
        self.ever_armed = False

    def set(self, state, reason):
        """Go to ``state`` for ``reason`` (logged: a warning toward disarming or stopped)."""
        old = self.state
        if state == ARMED:
            self.ever_armed = True
        self.state = state
        self.reason = reason
        self.changed = True
        self._event("warning" if state in (DISARMING, STOPPED) else "info", None,
                    f"controller {old} -> {state}: {reason}")

    def auto_arms(self):
        """Whether the ``auto`` mode still waits to arm itself at a due measurement."""
        return self.state == DISARMED and self.mode == "auto" and not self.ever_armed

    def arm(self, reason, why_not_ready, active_reference):
        """Arm: servoing, the schedule, T_e and the start-up ramp start at the next tick.

        ``why_not_ready()`` says why servoing cannot start (None: it can);
        ``active_reference()`` names the reference in force. Returns (ok, one-line
        message); refused when servoing cannot start, while disarming and once stopped.
        """
        if self.state == ARMED:
            return True, "already armed"
        if self.state == STOPPED:
            return False, f"{REFUSED}the controller is stopped ({self.reason})"
        if self.state == DISARMING:
            return False, f"{REFUSED}disarming (the torque is ramping down); arm once disarmed"
        why = why_not_ready()
        if why is not None:
            return False, f"{REFUSED}{why}"
        self.pending = True
        self.set(ARMED, reason)
        return True, f"armed: servoing to {active_reference()!r}, the command ramps up " \
            f"from the one applied"

    def disarm(self, reason):
        """Ramp the command to the safe torque at the rate limit, then stay disarmed."""
        if self.state in (DISARMED, STOPPED):
            return True, f"already {self.state}"
        if self.state == DISARMING:
            return True, "already disarming"
        self.pending = False
        self.disarm_to = DISARMED
        self.set(DISARMING, reason)
        return True, "disarming: the torque ramps down to the safe command"

    def stop(self, reason):
        """Like :meth:`disarm`, but final (``stopped``): the node is about to exit."""
        if self.state == STOPPED or (self.state == DISARMING and self.disarm_to == STOPPED):
            return
        self.pending = False
        self.disarm_to = STOPPED
        self.set(DISARMING, reason)

    def disarmed_if_safe(self, reached, zero):
        """End a disarm once the command ``reached`` the safe torque (``zero``: no g(q))."""
        if self.state == DISARMING and reached:
            self.set(self.disarm_to, "the command reached the safe torque (" +
                     ("zero)" if zero else "g(q) plus damping)"))


class GainRamp:
    """The ramp of K_p and K_omega from 0 to 1 over ``ramp_s`` [s] (0: a step).

    It runs after a reference switch and, with ``at_start`` (``ramp_at_start``), from the
    first servoing tick after arming and whenever servoing resumes after a hold of at least
    :data:`~clhbvs_ros.core.runtime_config.RAMP_AFTER_HOLD_S`. Attributes: ``t_start`` the
    stamp the ramp runs from [s] (None: none); ``scale`` the gain scale it last set.
    """

    def __init__(self, ramp_s, at_start):
        self.ramp_s = ramp_s
        self.at_start = at_start
        self.t_start = None
        self.scale = None

    def restart(self, t, law, meas):
        """Ramp from 0 at stamp t [s]: the scale acts at once (``meas`` is set again)."""
        self.t_start = t
        law.set_gain_scale(0.0)
        self.scale = None
        law.set_measurement(meas)

    def update(self, t, law, meas, compensated):
        """Set the law's gain scale at stamp t [s].

        ``meas`` (the measurement applied, or None) is set again so that the new scale acts
        at once, not at the next frame, unless the measurement is ``compensated`` (set
        every tick anyway).
        """
        if self.ramp_s > 0 and self.t_start is not None:
            s = min(1.0, (t - self.t_start) / self.ramp_s)
            if s != self.scale:
                self.scale = s
                law.set_gain_scale(s)
                if not compensated and meas is not None:
                    law.set_measurement(meas)
