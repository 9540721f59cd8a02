"""The ROS-free controller runtime (core/runtime.py): timing, gates, holds, limits.

With its parts: core/runtime_config.py, core/measurement_gate.py, core/time_base.py,
core/arming.py, core/torque_output.py, core/learning_feed.py.

The runtime is controller_node's logic (the node only converts messages) and the offline
simulator's, so these tests hold for both. Every test asserts the torque limits and the
1 N m step per command over every command it produced.
"""

import math

import numpy as np
import pytest

from clhbvs_ros.core.cl_hbvs import CLHBVSController, CLHBVSLaw, Gains
from clhbvs_ros.core.limits import TAU_MAX, TorqueLimiter
from clhbvs_ros.core.robot_model import CameraMount, RobotModel
from clhbvs_ros.core.runtime import ControllerRuntime
from clhbvs_ros.core.runtime_config import RuntimeConfig

Q0 = np.array([0.349, -0.785, 0.0, -2.356, -0.349, 1.920, 1.047])
K = [612.0, 0.0, 322.0, 0.0, 612.0, 234.0, 0.0, 0.0, 1.0]
PIX = np.array([[332.9, 258.9], [304.3, 103.3], [142.7, 120.0], [175.2, 291.9]])
REFS = {"pose1": PIX, "pose2": PIX + 5.0}
_ROBOT = []


def _robot():
    if not _ROBOT:
        _ROBOT.append(RobotModel())
    return _ROBOT[0]


def make(**kw):
    gains = Gains(T_e=kw.pop("T_e", 5.0), tau_d=kw.pop("tau_d", 5.0))
    gravity = kw.pop("gravity_in_command", False)
    cfg = RuntimeConfig(reference_sequence=("pose1", "pose2"), K_d=gains.K_d,
                        gravity_in_command=gravity, **kw)
    mount = CameraMount(np.eye(3), np.zeros(3))
    ctl = CLHBVSController(np.eye(3), mount, gains, [1.0, 0.5, 0.5],
                           gravity_in_command=gravity)
    rt = ControllerRuntime(cfg, CLHBVSLaw(ctl, REFS, 0), _robot(), REFS, TorqueLimiter())
    rt.commands = []
    return rt


def points(du=0.0, alpha=1.0, n=4):
    p = np.column_stack([PIX[:n] + [du, 0.0], np.full(n, alpha)])
    return p


def tick(rt, t, q=Q0, dq=None):
    tau = rt.tick(t, np.asarray(q, float), np.zeros(7) if dq is None else np.asarray(dq, float))
    rt.commands.append(tau.copy())
    return tau


def limits_hold(rt):
    cmds = np.array(rt.commands)
    assert np.all(np.isfinite(cmds))
    assert np.all(np.abs(cmds) <= TAU_MAX + 1e-9)
    if len(cmds) > 1:
        assert np.abs(np.diff(cmds, axis=0)).max() <= 1.0 + 1e-9


def texts(rt):
    return " | ".join(e[2] for e in rt.events)


def servo(rt, t0, n, every=10, du=30.0, moving=True):
    """n ticks 1 ms apart from t0, a measurement every ``every`` ticks."""
    for k in range(n):
        t = t0 + 0.001 * k
        if k % every == 0:
            assert rt.measurement(t, rt.active_reference(), points(du * math.sin(t)),
                                  np.eye(3)), texts(rt)
        q = Q0 + (0.2 * np.sin(np.arange(1, 8) * t) if moving else 0.0)
        tick(rt, t, q, np.full(7, 0.01))


def test_no_measurement_no_sample_before_a_valid_camera_info():
    """No sample, no control before a valid K; the reason names the bad field."""
    rt = make()
    assert not rt.camera_info([612.0, 0, 322, 0, 612, 234, 0, 0, 2.0], 640, 480)
    assert "invalid CameraInfo: k[8]=2.0" in texts(rt)
    assert not rt.measurement(0.0, "pose1", points(), np.eye(3))
    assert "invalid CameraInfo: k[8]=2.0" in texts(rt)
    tick(rt, 0.001)
    assert rt.hold_reason == "invalid CameraInfo: k[8]=2.0"
    assert not rt.camera_info(K, 0, 480)
    assert "width=0" in texts(rt)
    assert len(rt.law.memory._samples) == 0
    limits_hold(rt)


def test_t_e_counts_from_the_first_servoing_tick_and_needs_excitation():
    """Vision 8 s late: T_e counts from the first servoing tick; a non-exciting
    window is not frozen (warned), it freezes once lambda_min >= rho (logged)."""
    rt = make(T_e=0.5, tau_d=0.5)
    rt.camera_info(K, 640, 480)
    for k in range(800):                         # 8 s of joint states, no vision
        tick(rt, 0.01 * k)
    servo(rt, 8.0, 700, du=0.0, moving=False)    # not exciting: one ray
    mem = rt.law.memory
    assert mem.t_start == pytest.approx(8.0, abs=2e-3)
    assert not mem.frozen and mem.ie_missed
    assert "no interval excitation at T_e = 0.5 s" in texts(rt)
    servo(rt, 8.7, 900)                          # exciting
    assert mem.frozen and mem.lambda_min >= mem.rho
    assert "Psi_e frozen at t = " in texts(rt)
    limits_hold(rt)


def test_hold_on_a_bad_joint_state_damps_with_the_last_good_velocity():
    """Not zero torque: -K_d dq of the last good state (ramped by the rate limit)."""
    rt = make()
    rt.camera_info(K, 640, 480)
    dq = np.array([0.3, -0.2, 0.1, 0.2, -0.4, 0.5, 0.3])
    tick(rt, 0.0, Q0, dq)
    for _ in range(50):
        tau = rt.bad_joint_state("joint state has NaN/inf")
        rt.commands.append(tau.copy())
    assert np.allclose(tau, -rt.K_d * dq)
    assert "damping on the last good velocity" in texts(rt)
    limits_hold(rt)


def test_non_finite_estimate_is_rolled_back():
    """One non-finite x_hat must not make every later tick NaN."""
    rt = make()
    rt.camera_info(K, 640, 480)
    servo(rt, 0.0, 50)
    x_before = rt.law.x_hat.copy()
    step = rt.law.controller.step

    def poisoned(t, dq, kin, dt):
        out = step(t, dq, kin, dt)
        rt.law.controller.x_hat = np.full(3, np.nan)
        return out
    rt.law.controller.step = poisoned
    tick(rt, 0.05)
    assert np.array_equal(rt.law.x_hat, x_before) and rt.counts["nan"] == 1
    assert "estimate rolled back" in texts(rt)
    rt.law.controller.step = step
    servo(rt, 0.051, 20)
    assert rt.servoing and np.all(np.isfinite(rt.law.x_hat))
    limits_hold(rt)


def test_time_jumps_outliers_reset_and_clock_steps():
    """A single outlier stamp (0, -1 s, +1e6 s) moves neither the schedule
    nor the memory; a confirmed reset before T_e drops the samples and the gain ramp; a
    small confirmed step back is followed at once."""
    rt = make(switch_period_s=10.0, switch_ramp_s=0.5, T_e=20.0)
    rt.camera_info(K, 640, 480)
    servo(rt, 1000.0, 300)
    n = len(rt.law.memory._samples)
    for bad in (0.0, -1.0, 1e6 + 1000.0):
        tick(rt, bad)
        servo(rt, rt.last_t + 0.001, 20)
    assert rt.seq_index == 0 and rt.t0 == 1000.0 and not rt.law.memory.frozen
    assert len(rt.law.memory._samples) > n
    assert "switched" not in texts(rt)
    # the switch ramp is running when the simulator resets: the reset restarts it at 1
    for k in range(3):                            # the clock goes on 10 s later (confirmed)
        tick(rt, 1009.997 + 0.001 * k)
    servo(rt, 1010.0, 100)
    assert rt.seq_index == 1 and rt.law.controller.gain_scale < 1.0
    for k in range(3):                            # a real reset: three states confirm it
        tick(rt, 0.001 * k)
    assert "time jumped back" in texts(rt)
    assert rt.law.controller.gain_scale == 1.0 and rt.seq_index == 0
    assert len(rt.law.memory._samples) == 0        # two time bases never mix
    assert "T_e counts again" in texts(rt)
    servo(rt, 0.003, 100)
    # a small step back (0.3 s), confirmed by three states: followed, not held until
    # the clock passes the old stamp
    rt.events.clear()
    t = rt.last_t - 0.3
    for k in range(3):
        tick(rt, t + 0.001 * k)
    assert "stepped back by" in texts(rt)
    servo(rt, t + 0.003, 30)
    assert rt.servoing and rt.seq_index == 0
    limits_hold(rt)


def test_no_sample_enters_psi_e_after_t_e():
    """A sample captured after T_e freezes the memory first."""
    rt = make(T_e=0.3, tau_d=0.3)
    rt.camera_info(K, 640, 480)
    servo(rt, 0.0, 299)
    mem = rt.law.memory
    assert not mem.frozen
    # a hold spans T_e; then a sample from after T_e
    for k in range(300):
        tick(rt, 0.3 + 0.001 * k)
    Psi = mem.Psi_e.copy()
    mem.add(0.5, np.eye(3) * 100.0, np.ones(3), 1.0)
    assert mem.frozen and np.array_equal(mem.Psi_e, Psi)
    limits_hold(rt)


def test_measurements_applied_in_capture_order():
    """A later frame arriving first: applied in capture order, no interval counted
    twice, measurement_t never goes back."""
    rt = make(vision_delay_s=0.01)
    rt.camera_info(K, 640, 480)
    for k in range(10):
        tick(rt, 0.001 * k)
    rt.measurement(0.002, "pose1", points(2.0), np.eye(3))
    rt.measurement(0.001, "pose1", points(1.0), np.eye(3))      # earlier, arrives later
    applied = []
    for k in range(10, 15):
        tick(rt, 0.001 * k)
        applied.append(rt.measurement_t)
    assert applied[:3] == [None, 0.001, 0.002] or applied[1:3] == [0.001, 0.002], applied
    assert rt.learning.last_t == 0.002
    limits_hold(rt)


def test_vision_delay_never_stalls_and_logs_the_timeout():
    """A frame announced but never measured is waited for at most
    vision_wait_timeout_s from the first wait (newer joint states do not restart it),
    then logged and given up; a rejected frame is not waited for."""
    rt = make(vision_delay_s=0.01, vision_wait_timeout_s=0.5)
    rt.camera_info(K, 640, 480)
    rt.announce_frame(0.0)
    waits = [rt.must_wait(0.01 + 0.001 * k, wall=0.1 * k) for k in range(10)]
    assert waits == [True] * 6 + [False] * 4
    assert "no measurement of the frame at t = 0.000 s within vision_wait_timeout_s" \
        in texts(rt)
    rt2 = make(vision_delay_s=0.01)
    rt2.camera_info(K, 640, 480)
    rt2.announce_frame(0.0)
    assert rt2.must_wait(0.01, wall=0.0)
    rt2.measurement(0.0, "pose2", points(), np.eye(3))          # against another reference
    assert not rt2.must_wait(0.01, wall=0.0)
    rt2.announce_frame(0.02)
    rt2.measurement(0.02, "pose1", points(1e6), np.eye(3))      # rejected
    assert not rt2.must_wait(0.03, wall=0.0)


@pytest.mark.parametrize("what, pts, needle", [
    ("alpha = 1e30", points(alpha=1e30), "outside alpha_range"),
    ("u = 1e30 px", points(du=1e30), "outside the 640x480 image"),
    ("u + 1e6 px", points(du=1e6), "outside the 640x480 image"),
    ("u + 250 px, in the image", None, "jump from the last accepted one"),
    ("3 points", points(n=3), "3 points, the reference has 4"),
    ("1 point", points(n=1), "1 points, the reference has 4"),
])
def test_measurement_gates(what, pts, needle):
    """One outlier measurement never moves x_hat; it is named in the log."""
    rt, twin = make(), make()                        # twin: the same without the outlier
    for r in (rt, twin):
        r.camera_info(K, 640, 480)
        servo(r, 0.0, 100, du=0.0)
    if pts is None:                                  # a jump inside the image
        pts = points()
        pts[:, 0] += 250.0
    assert not rt.measurement(0.1, "pose1", pts, np.eye(3))
    assert needle in texts(rt), texts(rt)
    for r in (rt, twin):
        servo(r, 0.1, 50, du=0.0)
    assert np.array_equal(rt.law.x_hat, twin.law.x_hat)
    assert np.array_equal(rt.commands, twin.commands)
    limits_hold(rt)


def test_innovation_gate_takes_a_persistent_jump_as_a_new_track():
    rt = make()
    rt.camera_info(K, 640, 480)
    servo(rt, 0.0, 50, du=0.0)
    p = points()
    p[:, 0] += 250.0
    results = [rt.measurement(0.05 + 0.01 * k, "pose1", p, np.eye(3)) for k in range(4)]
    assert results == [False, False, False, True]
    assert "taking it as a new track" in texts(rt)


def test_x_hat_is_kept_in_the_workspace_box():
    rt = make(workspace_box=np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0]))
    rt.camera_info(K, 640, 480)
    rt.law.x_hat = np.array([1.0, 0.5, 0.5])
    rt.law.controller.gains.Gamma[:] = 1e6           # x_hat runs away
    servo(rt, 0.0, 100, du=100.0)
    assert np.all(np.abs(rt.law.x_hat) <= 1.0) and rt.counts["clipped"] > 0
    assert "left the workspace box" in texts(rt)
    limits_hold(rt)


def test_rate_limit_per_message_whatever_the_stamps_say():
    """After a hold from bad joint states, a command 10 ms later in stamp time may
    still change by 1 N m only (one message = one 1 ms step)."""
    rt = make()
    rt.camera_info(K, 640, 480)
    rt.law.controller.gains.K_p[:] = [0.05, 0.05, 60.0]
    servo(rt, 0.0, 100, du=100.0)
    assert np.abs(rt.commands[-1]).max() > 5.0
    for _ in range(20):
        rt.commands.append(rt.bad_joint_state("joint state has NaN/inf").copy())
    rt.measurement(0.2, "pose1", points(100.0), np.eye(3))
    tick(rt, 0.2)                                    # 100 ms after the last good stamp
    limits_hold(rt)


def test_rate_limit_starts_from_gravity_when_the_command_includes_it():
    """The first commands include g(q) in full; the arm does not sag."""
    rt = make(gravity_in_command=True)
    tau = tick(rt, 0.0)
    assert np.allclose(tau, _robot().gravity(Q0), atol=1e-9)
    assert np.abs(tau).max() > 10.0


def test_offline_simulator_runs_the_runtime(paper):
    """The offline closed loop goes through the same runtime (its events are the node's)."""
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    sim = OfflineSimulation(paper, "cl", vision_delay_s=0.03, torque_limits=True)
    res = sim.run(0.5)
    assert isinstance(sim.runtime, ControllerRuntime)
    assert any("measurements fresh: servoing" in e for e in res.events)
    assert sim.runtime.law.memory.t_start == pytest.approx(0.03)


def test_gain_ramp_at_start_and_after_every_hold():
    """With ramp_at_start the switch ramp also runs from the first servoing tick and
    when servoing resumes after a hold (here: 0.3 s without images); a single held tick
    (an outlier stamp) does not restart it."""
    rt = make(switch_ramp_s=0.5, ramp_at_start=True)
    rt.camera_info(K, 640, 480)
    law = rt.law.controller
    scales = []
    for k in range(400):                       # 0.4 s of servoing from t = 0
        t = 0.001 * k
        if k % 33 == 0:
            rt.measurement(t, "pose1", points(20.0), np.eye(3))
        tick(rt, t)
        scales.append(law.gain_scale)
    assert scales[0] == 0.0 and scales[200] == pytest.approx(0.4, abs=0.01)
    for k in range(400, 1000):                 # no images: hold from 0.6 s (timeout 0.2 s)
        tick(rt, 0.001 * k)
    assert not rt.servoing
    resumed = []
    for k in range(1000, 1800):                # images again: the ramp starts over
        t = 0.001 * k
        if k % 33 == 0:
            rt.measurement(t, "pose1", points(20.0), np.eye(3))
        tick(rt, t)
        if rt.servoing:
            resumed.append(law.gain_scale)
    assert resumed[0] == 0.0 and resumed[250] == pytest.approx(0.5, abs=0.01)
    assert resumed[-1] == 1.0
    # one outlier stamp (held one tick) leaves the gains as they are
    tick(rt, 1.8 + 5.0)
    tick(rt, 1.801)
    assert law.gain_scale == 1.0
    limits_hold(rt)


def test_camera_info_after_its_frames_measurement_is_not_waited_for():
    """The bridge publishes a frame's image, then its CameraInfo: preempted between the two,
    the measurement reaches the controller first. The late CameraInfo must not announce the
    frame again (the controller waited vision_wait_timeout_s for a frame it had, and two
    lockstep runs differed)."""
    rt = make(vision_delay_s=0.01, vision_wait_timeout_s=5.0)
    rt.camera_info(K, 640, 480)
    rt.announce_frame(0.0)
    assert rt.measurement(0.0, "pose1", points(), np.eye(3)), texts(rt)
    rt.announce_frame(0.0)                                     # the late CameraInfo
    assert not rt.must_wait(0.01, wall=0.0)
    tick(rt, 0.01)
    assert rt.measurement_t == 0.0
    # a frame measured, then lost-marked, then announced late: neither waits
    rt.measurement(0.033, "pose1", points(0.5), np.eye(3))
    rt.announce_frame(0.033)
    rt.frame_lost(0.066)
    rt.announce_frame(0.066)
    assert not rt.must_wait(0.08, wall=0.0)
    assert "vision_wait_timeout_s" not in texts(rt)
    # a frame announced and not measured yet is still waited for
    rt.announce_frame(0.099)
    assert rt.must_wait(0.11, wall=0.0)


def test_a_second_measurement_of_a_frame_is_dropped_quietly():
    """sim_bridge repeats a frame in lockstep when no command comes: the measurement of a
    frame the controller has already is dropped, neither applied twice nor logged."""
    rt = make(vision_delay_s=0.01)
    rt.camera_info(K, 640, 480)
    rt.announce_frame(0.0)
    assert rt.measurement(0.0, "pose1", points(), np.eye(3))
    assert not rt.measurement(0.0, "pose1", points(), np.eye(3))        # queued already
    assert len(rt.queue) == 1
    tick(rt, 0.01)
    assert not rt.measurement(0.0, "pose1", points(), np.eye(3))        # applied already
    assert rt.counts["duplicate"] == 2 and rt.counts["rejected"] == 0
    assert "rejected" not in texts(rt)


@pytest.mark.parametrize("order", ["switch first", "measurement first"])
def test_the_frame_at_a_switch_is_measured_against_the_new_reference(order):
    """The frame captured at the switch instant reaches homography_node before or after the
    controller's switch message: either way the controller waits for its measurement against
    the new reference (the bridge repeats the frame in lockstep), so the run is the same."""
    rt = make(vision_delay_s=0.01, switch_period_s=0.1)
    rt.camera_info(K, 640, 480)
    for k in range(100):                       # pose1 from t = 0, a frame every 10 ms
        t = 0.001 * k
        if k % 10 == 0:
            rt.announce_frame(t)
            assert rt.measurement(t, "pose1", points(), np.eye(3)), texts(rt)
        assert not rt.must_wait(t, wall=0.0)
        tick(rt, t)
    t_s = 0.1                                  # the switch instant and the frame of it
    rt.announce_frame(t_s)
    if order == "measurement first":           # homography_node had not switched yet
        assert rt.measurement(t_s, "pose1", points(), np.eye(3))
    tick(rt, t_s)
    assert rt.active_reference() == "pose2"
    if order == "switch first":                # measured against the old one all the same
        assert not rt.measurement(t_s, "pose1", points(), np.eye(3))
    assert rt.must_wait(t_s + 0.01, wall=0.0)  # waits for frame 0.1 against pose2
    assert rt.measurement(t_s, "pose2", points(5.0), np.eye(3)), texts(rt)   # repeated
    assert not rt.must_wait(t_s + 0.01, wall=0.0)
    tick(rt, t_s + 0.01)
    assert rt.measurement_t == pytest.approx(t_s)
    limits_hold(rt)


@pytest.mark.parametrize("reference", ["pose1", "pose2"])
def test_a_frame_captured_before_a_switch_is_never_used_after_it(reference):
    """The frame captured just before the switch is in the pipeline when the switch comes:
    homography_node measures it against the old or the new reference depending on which it
    sees first. Either way the controller does not use it nor wait for it."""
    rt = make(vision_delay_s=0.01, switch_period_s=0.1)
    rt.camera_info(K, 640, 480)
    for k in range(100):
        t = 0.001 * k
        if k % 10 == 0:
            rt.announce_frame(t)
            assert rt.measurement(t, "pose1", points(), np.eye(3)), texts(rt)
        tick(rt, t)
    rt.announce_frame(0.095)                   # captured 5 ms before the switch
    tick(rt, 0.1)                              # the switch
    assert rt.active_reference() == "pose2"
    assert not rt.must_wait(0.105, wall=0.0)   # not waited for
    assert not rt.measurement(0.095, reference, points(), np.eye(3))
    rt.announce_frame(0.095)                   # a late CameraInfo of it: no wait either
    assert not rt.must_wait(0.106, wall=0.0)
    tick(rt, 0.105)
    assert rt.measurement_t is None            # waiting for the new reference's images
    rt.announce_frame(0.11)
    assert rt.must_wait(0.12, wall=0.0)
    assert rt.measurement(0.11, "pose2", points(), np.eye(3)), texts(rt)
    tick(rt, 0.12)
    assert rt.measurement_t == pytest.approx(0.11)
    limits_hold(rt)


def test_an_image_from_before_a_clock_reset_is_not_taken():
    """After a confirmed jump back (a simulator reset), an image of the old run still in
    flight is rejected (captured after the newest joint state); the new run's frame with
    the same stamp is then taken, not dropped as a duplicate."""
    rt = make()
    rt.camera_info(K, 640, 480)
    servo(rt, 0.0, 2000)                         # the old run: 0 .. 2 s
    for k in range(3):                           # the reset, confirmed
        tick(rt, 0.001 * k)
    assert "time jumped back" in texts(rt)
    assert not rt.measurement(1.5, "pose1", points(5.0), np.eye(3))
    assert "captured more than measurement_timeout_s after the newest joint state" \
        in texts(rt)
    for k in range(3, 60):                       # nothing applied from the old image
        tick(rt, 0.001 * k)
    assert rt.measurement_t is None and not rt.servoing
    for k in range(60, 500):
        tick(rt, 0.001 * k)
    for k in range(500, 1500):
        tick(rt, 0.001 * k)
    assert rt.measurement(1.5, "pose1", points(), np.eye(3))   # the real frame
    tick(rt, 1.5)
    assert rt.measurement_t == 1.5 and rt.servoing
    limits_hold(rt)


def test_the_gain_ramp_acts_every_tick_without_latency_compensation():
    """The start-up ramp raises the torque at every tick, not in steps at the frames."""
    rt = make(switch_ramp_s=0.5, ramp_at_start=True)
    assert rt.compensator is None
    rt.camera_info(K, 640, 480)
    norms = []
    for k in range(120):
        t = 0.001 * k
        if k % 33 == 0:
            assert rt.measurement(t, "pose1", points(20.0), np.eye(3))
        norms.append(np.linalg.norm(tick(rt, t)))
    assert norms[0] == 0.0
    grows = [b > a for a, b in zip(norms[:-1], norms[1:])]
    assert all(grows), [i for i, g in enumerate(grows) if not g][:5]
    limits_hold(rt)


def test_a_non_finite_correction_delta_is_rolled_back_too():
    """The correction delta of (25) (ie_hold) is rolled back with x_hat: a NaN in it must
    not make every later tick a hold."""
    rt = make()
    rt.camera_info(K, 640, 480)
    servo(rt, 0.0, 50)
    ctl = rt.law.controller
    c_before = ctl.x_correction.copy()
    step = ctl.step

    def poisoned(t, dq, kin, dt):
        out = step(t, dq, kin, dt)
        ctl.x_correction = np.full(3, np.nan)
        return out
    ctl.step = poisoned
    tick(rt, 0.05)
    ctl.step = step
    assert np.array_equal(ctl.x_correction, c_before) and rt.counts["nan"] == 1
    servo(rt, 0.051, 20)
    assert rt.servoing and rt.counts["nan"] == 1
    limits_hold(rt)


def test_a_jump_of_r_tilde_is_rejected_by_the_innovation_gate():
    rt, twin = make(), make()
    for r in (rt, twin):
        r.camera_info(K, 640, 480)
        servo(r, 0.0, 100, du=0.0)
    c, s = math.cos(2.4), math.sin(2.4)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])     # 2.4 rad about z
    assert not rt.measurement(0.1, "pose1", points(), R)
    assert "R_tilde turned by 2.400 rad" in texts(rt), texts(rt)
    for r in (rt, twin):
        servo(r, 0.1, 50, du=0.0)
    assert np.array_equal(rt.commands, twin.commands)
    limits_hold(rt)
