"""Arming, ramps and the rate limit per unit of robot time.

The runtime (core/runtime.py) with its parts core/arming.py and core/torque_output.py, and
core/limits.py.

Every test asserts the torque limits and the rate limit over every command it produced.
"""

import numpy as np

from clhbvs_ros.core.limits import DTAU_MAX, TAU_MAX, TorqueLimiter
from test_runtime import K, make, points, Q0, texts, tick

STEP = 1.0          # dtau_max * 1 ms [N m]


def _rate_holds(rt, stamps=None):
    """Limits over every command; each change <= dtau_max * the robot time since the last."""
    cmds = np.array(rt.commands)
    assert np.all(np.isfinite(cmds))
    assert np.all(np.abs(cmds) <= TAU_MAX + 1e-9)
    steps = np.abs(np.diff(cmds, axis=0)).max(axis=1)
    allowed = STEP if stamps is None else \
        np.minimum(np.diff(np.asarray(stamps)), 1e-3) * DTAU_MAX[0]
    assert np.all(steps <= allowed + 1e-9), (steps.max(), np.argmax(steps - allowed))
    return steps


def _pushing(**kw):
    """A runtime whose servo torque is large (the tag 200 px off): the ramps are visible."""
    rt = make(switch_period_s=1.0, **kw)
    rt.camera_info(K, 640, 480)
    return rt


def _measure(rt, t, du=200.0):
    assert rt.measurement(t, rt.active_reference(), points(du), np.eye(3)), texts(rt)


def test_disarmed_commands_zero_and_neither_schedule_nor_t_e_runs():
    rt = _pushing(arming="service")
    assert rt.state == "disarmed"
    for k in range(3000):                         # 3 s, measurements every 10 ms
        t = 0.001 * k
        if k % 10 == 0:
            _measure(rt, t)
        tick(rt, t)
    assert not np.any(rt.commands)                # zero torque throughout
    assert rt.active_reference() == "pose1"       # the 1 s schedule did not run
    assert rt.t_servo is None and rt.law.memory.t_freeze == 5.0      # T_e not started
    assert len(rt.law.memory._samples) == 0       # nothing learned
    assert len(rt.queue) <= 1                     # only the newest measurement is kept


def test_arm_refuses_with_the_reason_then_ramps_up_from_zero():
    rt = _pushing(arming="service")
    ok, msg = rt.arm()
    assert not ok and msg == "cannot arm: no joint state yet"
    tick(rt, 0.0)
    ok, msg = rt.arm()
    assert not ok and "no measurement yet (the tag is not seen)" in msg
    _measure(rt, 0.0)
    for k in range(1, 300):
        tick(rt, 0.001 * k)
    ok, msg = rt.arm()
    assert not ok and "the tag has not been seen for 0.299 s" in msg, msg
    t = 0.3
    _measure(rt, t)
    tick(rt, t)
    ok, msg = rt.arm()
    assert ok and rt.state == "armed", msg
    assert "controller disarmed -> armed" in texts(rt)
    n0 = len(rt.commands)
    for k in range(1, 400):
        t = 0.3 + 0.001 * k
        if k % 10 == 0:
            _measure(rt, t)
        tick(rt, t)
    armed = np.array(rt.commands[n0:])
    assert np.abs(armed[0]).max() <= STEP + 1e-9          # the first command is one step
    assert np.abs(armed[-1]).max() > 10.0                 # it did push (up to the limit)
    _rate_holds(rt)
    # the schedule (1 s per reference) and T_e count from arming
    assert rt.law.memory.t_start >= 0.3 - 1e-9
    for k in range(400, 1001):
        t = 0.3 + 0.001 * k
        if k % 10 == 0:
            _measure(rt, t)
        tick(rt, t)
    assert rt.active_reference() == "pose1"               # 0.999 s after arming
    tick(rt, 1.302)
    assert rt.active_reference() == "pose2"
    _rate_holds(rt)


def test_disarm_and_stop_ramp_down_to_zero_never_a_step():
    rt = _pushing(arming="auto")
    for k in range(400):
        t = 0.001 * k
        if k % 10 == 0:
            _measure(rt, t)
        tick(rt, t)
    assert rt.state == "armed" and "auto_arm" in texts(rt)
    assert np.abs(rt.commands[-1]).max() > 10.0
    ok, _ = rt.disarm()
    assert ok and rt.state == "disarming"
    n = 0
    while rt.state == "disarming":
        n += 1
        tick(rt, 0.4 + 0.001 * n)
        assert n < 200
    assert rt.state == "disarmed" and not np.any(rt.commands[-1])
    assert n > 10                                          # a ramp, not a step
    assert "controller disarming -> disarmed" in texts(rt)
    rt.stop("shutting down")
    tick(rt, 0.5)
    assert rt.state == "stopped"
    assert rt.arm() == (False, "cannot arm: the controller is stopped (the command reached "
                               "the safe torque (zero))")
    _rate_holds(rt)


def test_rate_limit_holds_per_robot_time_at_10_khz():
    """10 kHz joint states: each command changes by at most dtau_max per robot time
    (0.1 N m per 0.1 ms message), and at most 1 N m over any 1 ms of stamps."""
    rt = _pushing()                                    # armed from the start
    stamps = []
    for k in range(4000):                              # 0.4 s at 10 kHz
        t = 1e-4 * k
        if k % 100 == 0:
            _measure(rt, t)
        tick(rt, t)
        stamps.append(t)
    steps = _rate_holds(rt, stamps)
    cmds = np.array(rt.commands)
    assert np.abs(cmds[-1]).max() > 5.0                # it pushed (rate-limited rise)
    assert steps.max() <= 0.1 + 1e-9
    assert np.abs(cmds[10:] - cmds[:-10]).max() <= STEP + 1e-9    # per ms of robot time


def test_a_nan_into_the_limiter_does_not_poison_later_outputs():
    lim = TorqueLimiter()
    out, _ = lim(np.full(7, 0.5))
    bad = np.full(7, 0.5)
    bad[3] = np.nan
    held, hit = lim(bad)
    nxt, _ = lim(np.full(7, 1.2))                       # rate limited from 0.5, finite
    assert np.all(np.isfinite(nxt)) and np.allclose(nxt, 1.2), nxt
    assert hit and np.array_equal(held, out) and lim.rejected == 1
    assert np.all(np.isfinite(lim.last))
    lim.reset(np.full(7, np.nan))                        # a NaN reset is refused too
    assert np.all(np.isfinite(lim.last))


def test_a_nan_gravity_into_the_runtime_s_limiter_is_rejected_and_recovers():
    """g(q) NaN once (gravity in the command): one line, the previous command again, the
    later commands normal (not zero forever)."""
    rt = make(gravity_in_command=True)                 # armed from the start
    rt.camera_info(K, 640, 480)
    robot = rt.robot
    real = type(robot).gravity
    dq = np.full(7, 0.05)
    try:
        for k in range(100):
            robot.gravity = (lambda q: np.full(7, np.nan)) if k == 50 else \
                (lambda q: real(robot, q))
            tick(rt, 0.001 * k, Q0, dq)
    finally:
        del robot.gravity
    assert np.allclose(rt.commands[-1], real(robot, Q0) - rt.K_d * dq, atol=1e-9)
    assert np.array_equal(rt.commands[50], rt.commands[49])
    assert "non-finite torque into the limiter rejected" in texts(rt)
    _rate_holds(rt)


def test_safe_command_is_gravity_plus_damping_when_the_robot_does_not_add_gravity():
    """The panda sim profile (gravity in the command): disarmed, disarming and the
    shutdown ramp end at g(q) (- K_d dq), never at zero (which drops the arm)."""
    rt = _pushing(arming="service", gravity_in_command=True)
    dq = np.full(7, 0.02)
    g = rt.robot.gravity(Q0)
    for k in range(50):
        tick(rt, 0.001 * k, Q0, dq)
    assert np.allclose(rt.commands[-1], g - rt.K_d * dq, atol=1e-9)
    # armed and pushing, then stopped: the ramp ends at g(q) at the rate limit
    _measure(rt, 0.05)
    tick(rt, 0.05, Q0, dq)
    assert rt.arm()[0]
    for k in range(1, 300):
        t = 0.05 + 0.001 * k
        if k % 10 == 0:
            _measure(rt, t)
        tick(rt, t, Q0, dq)
    assert np.abs(rt.commands[-1] - g).max() > 10.0
    rt.stop("shutting down")
    n = 0
    while rt.state != "stopped":                           # no joint states: safe_step
        tau, _ = rt.safe_step()
        rt.commands.append(tau.copy())
        n += 1
        assert n < 200
    assert np.allclose(rt.commands[-1], g, atol=1e-9)
    assert n > 10
    steps = np.abs(np.diff(np.array(rt.commands) - g, axis=0)).max()
    assert steps <= STEP + 1e-9


def test_a_limiter_set_on_the_runtime_is_the_one_its_commands_pass_through():
    """rt.limiter is the torque output's limiter (core.torque_output), not a copy: a test
    or a caller that replaces it changes what limits the commands."""
    rt = _pushing(arming="start", switch_ramp_s=0.0)
    unlimited_rate = TorqueLimiter(dtau_max=np.full(7, 1e9))
    rt.limiter = unlimited_rate
    assert rt.output.limiter is unlimited_rate and rt.limiter is unlimited_rate


def test_torque_scale_scales_the_servo_torque():
    outs = []
    for s in (1.0, 0.5):
        rt = _pushing(arming="start", torque_scale=s, switch_ramp_s=0.0)
        rt.limiter = TorqueLimiter(dtau_max=np.full(7, 1e9))
        for k in range(3):
            _measure(rt, 0.001 * k, du=5.0)
            tick(rt, 0.001 * k)
        outs.append(rt.commands[-1])
    assert np.abs(outs[0]).max() > 0.1
    assert np.allclose(outs[1], 0.5 * outs[0], rtol=1e-9, atol=1e-12)


def test_the_refusals_that_pass_on_their_own_are_the_runtime_s_own():
    """core.arming.refusal_passes (the arming sequence retries on it) is true for arm()'s
    refusals before the first joint state, CameraInfo and measurement, false once the
    refusal cannot pass (stopped) and for a reason that is not the runtime's."""
    from clhbvs_ros.core.arming import refusal_passes
    rt = make(arming="service")
    seen = []
    ok, msg = rt.arm()
    seen.append(msg)                                          # no joint state yet
    tick(rt, 0.0)
    ok, msg = rt.arm()
    seen.append(msg)                                          # no CameraInfo yet
    rt.camera_info(K, 640, 480)
    ok, msg = rt.arm()
    seen.append(msg)                                          # no measurement yet
    assert not ok and len(set(seen)) == 3, seen
    assert all(refusal_passes(m) for m in seen), seen
    rt.stop("test")
    ok, msg = rt.arm()
    assert not ok and not refusal_passes(msg), msg
    assert not refusal_passes("no measurement yet")           # not an arm refusal
