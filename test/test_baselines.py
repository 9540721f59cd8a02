"""Kinematic baselines (2 1/2-D VS, point IBVS) of the benchmark harness."""

import numpy as np
import pytest

from clhbvs_ros.core.baselines import point_interaction
from clhbvs_ros.core.geometry import rotation_from_axis_angle
from clhbvs_ros.core.offline_sim import OfflineSimulation


def test_point_interaction_matches_finite_differences():
    """ds/dt = L(x, y, Z) [v; w] for a point fixed in space, camera moving by a twist."""
    rng = np.random.default_rng(3)
    X = np.array([0.05, -0.03, 0.6])                 # point in the camera frame [m]
    x, y = X[:2] / X[2]
    L = point_interaction(x, y, X[2])
    h = 1e-6
    for _ in range(5):
        twist = rng.normal(size=6)
        v, w = twist[:3], twist[3:]
        # camera moves by (h v, h w): the point in the new frame is R^T (X - h v)
        R = rotation_from_axis_angle(h * w)
        X1 = R.T @ (X - h * v)
        ds = (X1[:2] / X1[2] - np.array([x, y])) / h
        np.testing.assert_allclose(ds, L @ twist, rtol=1e-4, atol=1e-6)


def test_twist_is_realised_by_the_joint_reference(paper):
    """The joint velocity from the pseudo-inverse moves the camera by the commanded twist."""
    sim = OfflineSimulation(paper, "2.5d")
    ctl, robot = sim.controller, sim.robot
    q = paper.q0.copy()
    dt = 1e-3
    for twist in ([0, 0, 0.05, 0, 0, 0], [0.03, -0.02, 0, 0, 0, 0], [0, 0, 0, 0.1, 0, 0.2]):
        ctl.twist = np.array(twist, dtype=float)
        ctl.q_d = None
        kin = robot.kinematics(q)
        ctl.step(0.0, np.zeros(7), kin, dt, q)
        kin1 = robot.kinematics(ctl.q_d)
        R0, t0 = sim.mount.camera_in_world(kin.b_R_e, kin.b_t_e)
        R1, t1 = sim.mount.camera_in_world(kin1.b_R_e, kin1.b_t_e)
        v = R0.T @ (t1 - t0) / dt                      # camera velocity in {C}
        dR = R0.T @ R1
        w = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * dt)
        np.testing.assert_allclose(np.concatenate([v, w]), twist, atol=2e-3)


@pytest.mark.parametrize("name", ["2.5d", "ibvs"])
def test_baseline_converges_on_first_segment(paper, name):
    """With the exact reference depth both baselines converge and keep the tag in view."""
    res = OfflineSimulation(paper, name).run(12.0)
    m = res.metrics
    print(name, "converged at", m["converged_s"], "s")
    assert m["tag_always_in_view"]
    assert m["converged_s"] is not None and m["converged_s"] < 10.0
    last = -1
    assert abs(res.series["u_err"][last]) < 0.05 and abs(res.series["v_err"][last]) < 0.05
    assert res.series["rot_err"][last] < 1e-4


def test_depth_error_slows_two_half_d(paper):
    """Underestimating Z* by half slows the translation (the dependence CL-HBVS removes)."""
    exact = OfflineSimulation(paper, "2.5d").run(14.0).metrics["converged_s"]
    half = OfflineSimulation(paper, "2.5d", depth_scale=0.5).run(14.0).metrics["converged_s"]
    print("2.5d converged at", exact, "s (exact Z*),", half, "s (Z* / 2)")
    assert exact is not None and half is not None and half > exact + 1.0


def test_bad_reference_depth_is_rejected(paper):
    """A depth estimate that is not positive is refused with a message naming it."""
    sim = OfflineSimulation(paper, "ibvs")
    with pytest.raises(ValueError, match="reference depth estimate"):
        sim.controller.set_reference(np.zeros((4, 2)), -0.1, np.array([0, 0, 1.0]))
