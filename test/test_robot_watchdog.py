"""core.robot_watchdog: silent and stopped robots (ROS-free)."""

import numpy as np
import pytest

from clhbvs_ros.core.robot_watchdog import RobotWatchdog


def _stream(w, t0, t1, q=None, tau=1.0, dt=1e-3):
    t = t0
    while t < t1:
        qq = np.full(7, t) if q is None else q
        w.joint_state(t, qq, np.zeros(7), np.zeros(7))
        w.commanded(t, np.full(7, tau))
        assert w.check(t) is None
        t += dt
    return t


def test_silence_stops_once_and_a_new_joint_state_revives():
    w = RobotWatchdog(silence_s=0.1, frozen_s=0.2)
    assert w.check(0.0) is None                       # nothing yet: nothing to watch
    t = _stream(w, 0.0, 0.5)
    assert w.check(t + 0.05) is None
    why = w.check(t + 0.11)
    assert why and "no joint state" in why
    assert w.check(t + 0.5) is None                   # reported once
    assert w.joint_state(t + 0.6, np.full(7, 9.0), np.zeros(7)) is True
    assert w.stopped is None


def test_frozen_joint_states_while_commanding_stop_and_change_revives():
    w = RobotWatchdog(silence_s=0.1, frozen_s=0.2)
    t = _stream(w, 0.0, 0.3)
    frozen = np.full(7, 0.123)
    whys = []
    for k in range(400):                              # fresh messages, same values
        now = t + k * 1e-3
        w.joint_state(now, frozen, np.zeros(7), np.zeros(7))
        w.commanded(now, np.full(7, 1.0))
        why = w.check(now)
        if why:
            whys.append((now - t, why))
    assert len(whys) == 1 and 0.2 < whys[0][0] < 0.21 and "stopped" in whys[0][1]
    assert w.joint_state(t + 0.5, frozen, np.zeros(7), np.zeros(7)) is False   # still frozen
    assert w.joint_state(t + 0.501, frozen + 1e-9, np.zeros(7), np.zeros(7)) is True


def test_a_still_arm_under_zero_torque_is_not_a_stopped_robot():
    """At rest with zero commands (a hold at standstill, a dry run) nothing is reported."""
    w = RobotWatchdog(silence_s=0.1, frozen_s=0.2)
    _stream(w, 0.0, 2.0, q=np.zeros(7), tau=0.0)
    assert w.stopped is None


def test_a_pause_in_the_stream_is_not_a_frozen_state():
    """No joint state for a while is silence (silence_s), not 'unchanged' (frozen_s)."""
    w = RobotWatchdog(silence_s=5.0, frozen_s=0.2)
    t = _stream(w, 0.0, 0.5)
    assert w.check(t + 0.4) is None                   # 0.4 s without messages, < silence_s
    assert w.check(t + 5.1) and "silent" in w.stopped


def test_frozen_check_off_and_small_torques_do_not_count():
    w = RobotWatchdog(silence_s=0.1, frozen_s=0.0)
    _stream(w, 0.0, 1.0, q=np.zeros(7), tau=1.0)
    assert w.stopped is None
    w = RobotWatchdog(silence_s=0.1, frozen_s=0.2)
    _stream(w, 0.0, 1.0, q=np.zeros(7), tau=0.01)     # below active_torque (0.05 N m)
    assert w.stopped is None


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="silence_s"):
        RobotWatchdog(silence_s=0.0)


def test_a_late_answer_restarts_the_silence_window():
    """A joint state answered 0.5 s late (the controller waited for a frame; in lockstep the
    robot waited for the controller) gets no zero torque right after its answer: one
    command per joint state."""
    w = RobotWatchdog(silence_s=0.1, frozen_s=0.0)
    t = _stream(w, 0.0, 0.2)
    w.joint_state(t, np.full(7, 5.0), np.zeros(7))
    w.commanded(t + 0.5, np.full(7, 1.0))             # its answer, 0.5 s later
    assert w.check(t + 0.51) is None
    assert w.check(t + 0.61) and "silent" in w.stopped


def test_a_waiting_joint_state_lengthens_the_silence_allowed_by_the_grace():
    w = RobotWatchdog(silence_s=0.1, frozen_s=0.0)
    t = _stream(w, 0.0, 0.2)
    assert w.check(t + 0.5, grace=1.0) is None        # waiting for vision, up to 1 s more
    assert w.check(t + 1.2, grace=1.0) and "(> 1.1 s)" in w.stopped
