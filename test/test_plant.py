"""The realistic plant (core.plant) and latency compensation (core.latency)."""

import math

import mujoco
import numpy as np
import pytest

from conftest import PAPER_SCENARIO


def _scenario():
    from clhbvs_ros.core.scenario import load_scenario
    return load_scenario(PAPER_SCENARIO)


# -- friction --------------------------------------------------------------------------
# Gaz et al. 2019 (RA-L 4(4)), identified friction of the Panda, as printed in
# panda_gaz2019.yaml of the project's reference material.
_PHI1 = [0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489]
_PHI2 = [5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336]
_PHI3 = [0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526]


def test_friction_model_is_the_gaz_formula():
    from clhbvs_ros.core.plant import GazFriction, REALISTIC
    f = GazFriction()
    rng = np.random.default_rng(1)
    for dq in [np.zeros(7), *rng.uniform(-2.0, 2.0, (20, 7)), np.full(7, 1e-3)]:
        want = [p1 / (1 + math.exp(-p2 * (v + p3))) - p1 / (1 + math.exp(-p2 * p3))
                for p1, p2, p3, v in zip(_PHI1, _PHI2, _PHI3, dq)]
        np.testing.assert_allclose(f.torque(dq), want, rtol=0, atol=1e-12)
    # the plant feels the opposite of the motors' friction torque, and realistic has it
    dq = rng.uniform(-1, 1, 7)
    np.testing.assert_allclose(REALISTIC.friction_torque(dq), -f.torque(dq))
    # passive: it never feeds energy into the arm
    for dq in rng.uniform(-3, 3, (200, 7)):
        assert np.all(REALISTIC.friction_torque(dq) * dq <= 0.0)


def test_friction_is_applied_as_joint_torque_in_the_offline_simulator():
    """A coasting wrist joint under the realistic plant's friction alone decelerates as
    M ddq = -tau_f(dq) says (MuJoCo's step against the formula)."""
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    from clhbvs_ros.core.plant import REALISTIC
    sim = OfflineSimulation(_scenario(), plant=REALISTIC)
    m, d = sim.mj_model, sim.mj_data
    m.opt.gravity[:] = 0.0
    d.qpos[:] = sim.sc.q0
    d.qvel[:] = 0.0
    d.qvel[6] = 1.5
    mujoco.mj_forward(m, d)
    acc_free = d.qacc.copy()
    f = REALISTIC.friction_torque(d.qvel[:7])
    d.qfrc_applied[:7] = f
    mujoco.mj_forward(m, d)
    # M (qacc - qacc without friction) = -tau_f(dq): the torque acts through the dynamics
    Mda = np.zeros(m.nv)
    mujoco.mj_mulM(m, d, Mda, d.qacc - acc_free)
    np.testing.assert_allclose(Mda[:7], f, atol=1e-9)
    assert f[6] < -0.2 and d.qacc[6] < acc_free[6]      # it decelerates the joint
    # the simulator applies exactly this each step: one step of its loop from this state
    m.opt.gravity[:] = (0.0, 0.0, -9.81)
    sim.run(0.01)
    d = sim.mj_data
    assert np.all(d.qfrc_applied[:7] != 0.0)
    np.testing.assert_array_equal(m.dof_armature[:7], 0.1)   # rotor inertia in the model


def test_joint_measurement_noise_and_quantisation():
    from clhbvs_ros.core.plant import ENCODER_19BIT, REALISTIC
    rng = np.random.default_rng(0)
    q = np.linspace(-1, 1, 7)
    dq = np.zeros(7)
    samples = [REALISTIC.measure_joints(q, dq, rng) for _ in range(2000)]
    qs = np.array([s[0] for s in samples])
    dqs = np.array([s[1] for s in samples])
    steps = qs / ENCODER_19BIT
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.abs(qs - q).max() <= ENCODER_19BIT / 2 + 1e-12
    assert np.std(dqs) == pytest.approx(REALISTIC.joint_velocity_noise_std, rel=0.1)


def test_camera_latency_jitter_within_bounds():
    from clhbvs_ros.core.plant import REALISTIC
    rng = np.random.default_rng(0)
    lat = np.array([REALISTIC.frame_latency(rng) for _ in range(2000)])
    assert 0.050 <= lat.min() < 0.052 and 0.068 < lat.max() <= 0.070
    assert lat.mean() == pytest.approx(0.060, abs=1e-3)


@pytest.mark.parametrize("section, needle", [
    ({"realistic": {"rotor_inertia": [0.1, 0.1]}}, "plant.realistic.rotor_inertia"),
    ({"realistic": {"camera_latency_s": -1}}, "plant.realistic.camera_latency_s"),
    ({"mine": {"friction": "coulomb"}}, "plant.mine.friction"),
    ({"mine": {"latency": 0.1}}, "plant.mine.latency"),
    ({"mine": {"camera_latency_s": 0.01, "camera_latency_jitter_s": 0.02}},
     "plant.mine.camera_latency_jitter_s"),
    ([1, 2], "field 'plant'"),
])
def test_bad_plant_section_is_named(section, needle):
    from clhbvs_ros.core.scenario import parse_scenario, ScenarioError
    from clhbvs_ros.core.yaml_io import read_yaml
    data = read_yaml(PAPER_SCENARIO, "scenario", ScenarioError)
    data["scenario"]["plant"] = section
    with pytest.raises(ScenarioError, match=needle.replace(".", r"\.")):
        parse_scenario(data, str(__import__("os").path.dirname(PAPER_SCENARIO)))


def test_scenario_plant_section_overrides_a_builtin():
    from clhbvs_ros.core.scenario import parse_scenario, ScenarioError
    from clhbvs_ros.core.yaml_io import read_yaml
    import os
    data = read_yaml(PAPER_SCENARIO, "scenario", ScenarioError)
    data["scenario"]["plant"] = {"realistic": {"camera_latency_s": 0.1},
                                 "lab": {"friction": "gaz2019", "rotor_inertia": 0.2}}
    sc = parse_scenario(data, os.path.dirname(PAPER_SCENARIO))
    assert sc.plant("realistic").camera_latency_s == 0.1
    assert sc.plant("realistic").friction is not None          # the rest from the built-in
    assert sc.plant("ideal").is_ideal
    np.testing.assert_array_equal(sc.plant("lab").rotor_inertia, np.full(7, 0.2))
    with pytest.raises(ScenarioError, match="'nope' is not defined"):
        sc.plant("nope")


# -- latency compensation ------------------------------------------------------------------
def _true_measurement(sim, q, ref):
    """Pixel of Q, R_tilde = c_R_cr and alpha = z_r / z from MuJoCo's kinematics at q."""
    d = sim.mj_data
    d.qpos[:] = q
    mujoco.mj_kinematics(sim.mj_model, d)
    c_R_b, c_t_b = sim.camera_pose_true()
    c_x = c_R_b @ sim.sc.x_true + c_t_b
    p = sim.sc.K @ c_x / c_x[2]
    return p, c_R_b @ ref.c_R_b.T, ref.z_r / c_x[2]


def test_compensation_is_exact_with_exact_depth():
    """The measurement at capture, propagated with the controller's (Pinocchio) kinematics
    to a later configuration, equals the simulator's (MuJoCo) measurement there."""
    from clhbvs_ros.core.latency import LatencyCompensator
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    sim = OfflineSimulation(_scenario())
    ref = sim.references["pose1"]
    comp = LatencyCompensator(sim.sc.K, sim.mount)
    rng = np.random.default_rng(3)
    worst_uncompensated = 0.0
    for _ in range(20):
        q_c = sim.sc.q0 + rng.uniform(-0.1, 0.1, 7)
        q_now = q_c + rng.uniform(-0.05, 0.05, 7)       # ~0.1 s of a fast swing
        p_c, R_c, a_c = _true_measurement(sim, q_c, ref)
        p_now, R_now, a_now = _true_measurement(sim, q_now, ref)
        comp.set_capture(p_c, R_c, a_c, sim.robot.kinematics(q_c))
        p, R, a = comp.at(sim.robot.kinematics(q_now), sim.sc.x_true)
        np.testing.assert_allclose(p, p_now, atol=1e-8)
        np.testing.assert_allclose(R, R_now, atol=1e-10)
        assert a == pytest.approx(a_now, rel=1e-10)
        worst_uncompensated = max(worst_uncompensated, np.abs(p_c - p_now).max())
    assert worst_uncompensated > 10.0                   # the motion matters (px)


def test_compensation_with_wrong_depth_errs_only_through_translation():
    """A depth estimate 0.9 m off (b_x_hat(0) of the paper): the rotation stays exact and
    a pure rotation about the optical centre still gives the exact pixel."""
    from clhbvs_ros.core.latency import propagate_measurement
    from clhbvs_ros.core.geometry import rotation_from_axis_angle
    K = np.array([[612.0, 0, 322.0], [0, 612.0, 234.0], [0, 0, 1]])
    x = np.array([0.05, -0.02, 0.45])                   # Q in {C(t_c)}, {B} = {C(t_c)}
    pose_c = (np.eye(3), np.zeros(3))
    R = rotation_from_axis_angle(np.array([0.02, -0.03, 0.01]))
    pose_now = (R, np.zeros(3))                         # the camera turned in place
    p_c = K @ x / x[2]
    x_now = R @ x
    p, R_t, _ = propagate_measurement(K, p_c, np.eye(3), 1.0, pose_c, pose_now,
                                      np.array([1.0, 0.5, 1.4]))
    np.testing.assert_allclose(p, K @ x_now / x_now[2], atol=1e-9)
    np.testing.assert_allclose(R_t, R, atol=1e-12)
    # and a depth far outside the clamp is clamped (no division by ~0 or negative depth)
    p2, _, a2 = propagate_measurement(K, p_c, np.eye(3), 1.0, pose_c,
                                      (np.eye(3), np.array([0.0, 0.0, -0.05])),
                                      np.array([0.0, 0.0, -4.0]))
    assert np.all(np.isfinite(p2)) and a2 == pytest.approx(0.1 / 0.05)   # z clamped to 0.1


# -- start-up ramp and closed loops at 100 ms ------------------------------------------------
def _sim(**kw):
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    return OfflineSimulation(_scenario(), torque_limits=True, record_every=1, **kw)


def test_start_up_ramp_softens_the_first_command():
    """switch_ramp_s also ramps K_p, K_omega from the first measurement on: the first
    100 ms of servoing command far less torque (beyond damping and gravity)."""
    peaks = {}
    for ramp in (0.0, 0.5):
        res = _sim(switch_ramp_s=ramp, latency_compensation=True).run(0.15)
        tau = res.series["tau"]
        g = np.array([_sim_model_gravity(q) for q in res.series["q"]])
        peaks[ramp] = np.abs(tau - g)[:100].max()
    assert peaks[0.5] < 0.3 * peaks[0.0], peaks


_ROBOT = []


def _sim_model_gravity(q):
    if not _ROBOT:
        from clhbvs_ros.core.robot_model import RobotModel
        _ROBOT.append(RobotModel())
    return _ROBOT[0].gravity(q)


def test_closed_loop_at_100ms_latency_on_the_realistic_plant():
    """100 ms camera latency (+- 10 ms), rotor inertia, Gaz friction, encoder noise: with
    latency compensation the depth converges and the tag stays in view; the paper's law
    (no compensation) loses the tag."""
    from clhbvs_ros.core.plant import REALISTIC
    res = _sim(plant=REALISTIC, vision_delay_s=0.1, latency_compensation=True,
               friction_compensation=True, switch_ramp_s=0.3).run(4.0)
    on = res.metrics
    assert on["tag_always_in_view"]
    assert on["x_err_below_1cm_s"] is not None and on["x_err_below_1cm_s"] < 2.5
    err = np.hypot(res.series["u_err_true"], res.series["v_err_true"])
    assert err[-1] < 0.2 * err[0], (err[0], err[-1])     # the image error shrinks
    off = _sim(plant=REALISTIC, vision_delay_s=0.1).run(4.0).metrics
    assert not off["tag_always_in_view"]


def test_bridge_physics_uses_the_same_plant():
    """sim_bridge's physics: the plant's rotor inertia, friction as a joint torque each
    step, and the reported joint state quantised like the encoders."""
    from clhbvs_ros.core.plant import ENCODER_19BIT, REALISTIC
    from sim_bridge.physics import BridgePhysics
    phys = BridgePhysics(_scenario(), plant=REALISTIC)
    np.testing.assert_array_equal(phys.model.dof_armature[:7], 0.1)
    phys.set_command(np.zeros(7))
    phys.data.qvel[6] = 1.0
    phys.step()
    want = -REALISTIC.friction.torque(np.array([0, 0, 0, 0, 0, 0, 1.0]))[6]
    assert want < -0.2 and phys.data.qfrc_applied[6] == pytest.approx(want)
    q, dq, _ = phys.joint_state()
    steps = q / ENCODER_19BIT
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert not np.array_equal(q, phys.data.qpos)
    ideal = BridgePhysics(_scenario())
    ideal.step()
    q, _, _ = ideal.joint_state()
    np.testing.assert_array_equal(q, ideal.data.qpos)          # the paper's plant: exact
    assert not np.any(ideal.data.qfrc_applied)


def test_the_plant_says_which_compensations_it_calls_for_and_simulate_uses_them():
    """One definition of what a plant implies: the offline CLI's defaults follow it."""
    from clhbvs_ros.core.plant import BUILTIN
    from clhbvs_ros.simulate import build_parser, compensations
    ideal, realistic = BUILTIN["ideal"], BUILTIN["realistic"]
    assert ideal.compensations() == {"latency_compensation": False,
                                     "friction_compensation": False}
    assert realistic.compensations() == {"latency_compensation": True,
                                         "friction_compensation": True}
    args = build_parser().parse_args(["--metrics", "m.json"])
    assert compensations(args, realistic) == realistic.compensations()
    assert compensations(args, ideal) == ideal.compensations()        # the paper's law
    args = build_parser().parse_args(["--metrics", "m.json", "--latency-compensation", "off"])
    assert compensations(args, realistic) == {"latency_compensation": False,
                                              "friction_compensation": True}
