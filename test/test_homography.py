"""Homography estimation and decomposition (eqs. 2 and 4) on synthetic scenes."""

import math

import cv2
import numpy as np
import pytest

from clhbvs_ros.core import homography as hg
from clhbvs_ros.core.geometry import project, rotation_error

K = np.array([[612.0, 0.0, 322.0], [0.0, 612.0, 234.0], [0.0, 0.0, 1.0]])
CORNERS = np.array([[-0.06, -0.06, 0.0], [0.06, -0.06, 0.0], [0.06, 0.06, 0.0],
                    [-0.06, 0.06, 0.0], [0.0, 0.03, 0.0], [-0.03, -0.01, 0.0]])


def look_at(position, target, roll):
    """c_R_w, c_t_w of an optical frame at position looking at target, turned by roll."""
    z = target - position
    z /= np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    w_R_c = np.column_stack([x, y, z])
    return w_R_c.T, -w_R_c.T @ position


def camera_on_sphere(rng, side, max_tilt_deg, dist=(0.3, 0.7)):
    tilt = math.radians(rng.uniform(0.0, max_tilt_deg))
    az = rng.uniform(0.0, 2 * math.pi)
    r = rng.uniform(*dist)
    pos = r * np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az),
                        side * math.cos(tilt)])
    return look_at(pos, rng.normal(0.0, 0.01, 3) * [1, 1, 0], rng.uniform(-math.pi, math.pi))


def scene(rng, side, n_points=4, max_tilt_deg=40.0):
    """A reference and a current view of the planar points; returns truth and pixels."""
    R_r, t_r = camera_on_sphere(rng, side, max_tilt_deg)
    R_c, t_c = camera_on_sphere(rng, side, max_tilt_deg)
    pts = CORNERS[:n_points]
    x_r = pts @ R_r.T + t_r
    x_c = pts @ R_c.T + t_c
    R = R_c @ R_r.T
    t = t_c - R @ t_r
    n = R_r @ np.array([0.0, 0.0, 1.0])
    if n @ x_r[0] < 0:
        n = -n
    d_r = float(n @ x_r[0])
    return dict(p_r=project(K, x_r), p=project(K, x_c), R=R, t_d=t / d_r, n=n,
                alpha=x_r[:, 2] / x_c[:, 2])


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("n_points", [4, 6])
def test_noise_free_decomposition_is_exact(side, n_points):
    rng = np.random.default_rng(10 + n_points + int(side))
    angles = []
    for _ in range(200):
        s = scene(rng, side, n_points, max_tilt_deg=50.0)
        res = hg.compute(s["p"], s["p_r"], K, R_prior=s["R"])
        angles.append(np.linalg.norm(rotation_error(s["R"])))
        assert np.abs(res.R - s["R"]).max() <= 1e-9
        assert np.abs(res.alpha - s["alpha"]).max() <= 1e-9
        assert np.abs(res.n_r - s["n"]).max() <= 1e-7
        assert np.abs(res.t_d - s["t_d"]).max() <= 1e-7
        assert res.reprojection_rms_px < 1e-8
    # the random views cover relative rotations up to (and beyond) 90 degrees
    assert max(angles) > math.radians(90.0)


def test_roll_of_90_degrees_about_the_optical_axis():
    """Pure rotation (t = 0): H is a rotation, the decomposition is unique."""
    R_r, t_r = look_at(np.array([0.0, 0.0, 0.5]), np.zeros(3), 0.0)
    R_c, t_c = look_at(np.array([0.0, 0.0, 0.5]), np.zeros(3), math.pi / 2)
    p_r = project(K, CORNERS[:4] @ R_r.T + t_r)
    p = project(K, CORNERS[:4] @ R_c.T + t_c)
    res = hg.compute(p, p_r, K)
    assert np.abs(res.R - R_c @ R_r.T).max() <= 1e-9
    assert abs(np.linalg.norm(rotation_error(res.R)) - math.pi / 2) < 1e-9
    assert np.allclose(res.alpha, 1.0, atol=1e-9)


def test_prior_normal_selects_the_physical_solution_near_identity():
    rng = np.random.default_rng(5)
    s = scene(rng, 1.0)
    tracker = hg.HomographyTracker(K, s["p_r"])
    first = tracker.update(s["p"], R_prior=s["R"])
    assert np.allclose(first.R, s["R"], atol=1e-9)
    assert np.allclose(tracker.n_r, s["n"], atol=1e-7)
    # nearly at the reference, with noise: the kept normal picks the right rotation
    p = s["p_r"] + rng.normal(0.0, 0.3, s["p_r"].shape)
    near = tracker.update(p)
    assert np.linalg.norm(rotation_error(near.R)) < 0.02


def test_two_candidates_without_prior_are_reported_as_ambiguous():
    rng = np.random.default_rng(6)
    for _ in range(50):
        s = scene(rng, 1.0)
        H = hg.euclidean_homography(hg.estimate_projective_homography(s["p"], s["p_r"]), K,
                                    np.hstack([s["p_r"], np.ones((4, 1))]) @ np.linalg.inv(K).T)
        x_r = np.hstack([s["p_r"], np.ones((4, 1))]) @ np.linalg.inv(K).T
        x = np.hstack([s["p"], np.ones((4, 1))]) @ np.linalg.inv(K).T
        if len(hg.visible_solutions(hg.decompose(H), x_r, x)) == 2:
            with pytest.raises(hg.HomographyError, match="ambiguous"):
                hg.compute(s["p"], s["p_r"], K)
            return
    pytest.fail("no scene with two physical solutions was generated")


def test_agrees_with_opencv_decomposition():
    rng = np.random.default_rng(7)
    for _ in range(20):
        s = scene(rng, 1.0)
        res = hg.compute(s["p"], s["p_r"], K, R_prior=s["R"])
        # same G: the two decompositions agree
        _, Rs, ts, ns = cv2.decomposeHomographyMat(res.G, K)
        assert min(np.abs(Rc - res.R).max() for Rc in Rs) < 1e-9
        # OpenCV's own G (least squares + refinement) lands within 1e-5
        G, _ = cv2.findHomography(s["p_r"], s["p"], 0)
        _, Rs, ts, ns = cv2.decomposeHomographyMat(G, K)
        assert min(np.abs(Rc - res.R).max() for Rc in Rs) < 1e-5


def test_error_growth_with_pixel_noise(capsys):
    """Rotation and depth-ratio errors grow with pixel noise (0.1, 0.3, 1 px); printed."""
    rng = np.random.default_rng(8)
    scenes = [scene(rng, 1.0) for _ in range(300)]
    rows = []
    for sigma in (0.1, 0.3, 1.0):
        rot, alpha = [], []
        for s in scenes:
            p = s["p"] + rng.normal(0.0, sigma, s["p"].shape)
            res = hg.compute(p, s["p_r"], K, n_prior=s["n"])
            rot.append(np.linalg.norm(rotation_error(res.R @ s["R"].T)))
            alpha.append(abs(res.alpha[0] - s["alpha"][0]))
        rows.append((sigma, float(np.median(rot)), float(np.percentile(rot, 95)),
                     float(np.median(alpha))))
    with capsys.disabled():
        print("\npixel noise [px] | rot err median / p95 [rad] | |alpha err| median")
        for r in rows:
            print(f"  {r[0]:4.1f}           | {r[1]:.2e} / {r[2]:.2e}        | {r[3]:.2e}")
    meds = [r[1] for r in rows]
    assert meds[0] < meds[1] < meds[2]
    assert 4.0 < meds[2] / meds[0] < 20.0   # roughly linear in the noise (ratio 10)
    assert meds[2] < 0.1                    # 12 cm tag at 0.3-0.7 m, 1 px: ~0.05 rad


def test_known_normal_refinement_is_exact_without_noise():
    """With exact pixels, refining with the true normal keeps the exact solution."""
    rng = np.random.default_rng(21)
    for _ in range(100):
        s = scene(rng, 1.0, max_tilt_deg=50.0)
        res = hg.compute(s["p"], s["p_r"], K, R_prior=s["R"], n_known=s["n"])
        assert np.abs(res.R - s["R"]).max() <= 1e-9
        assert np.abs(res.t_d - s["t_d"]).max() <= 1e-8
        assert np.abs(res.alpha - s["alpha"]).max() <= 1e-9
        assert np.array_equal(res.n_r, s["n"])
        assert res.reprojection_rms_px < 1e-8


def test_known_normal_refinement_matches_opencv_pnp_and_reduces_error(capsys):
    """Known n_r: the fit equals OpenCV's PnP on the plane's points, and beats the plain
    decomposition under noise (median rotation error over 300 scenes, 0.1 px)."""
    rng = np.random.default_rng(22)
    Kinv = np.linalg.inv(K)
    plain, known = [], []
    for _ in range(300):
        s = scene(rng, 1.0)
        p = s["p"] + rng.normal(0.0, 0.1, s["p"].shape)
        p_r = s["p_r"] + rng.normal(0.0, 0.1, s["p_r"].shape)
        res0 = hg.compute(p, p_r, K, n_prior=s["n"])
        res = hg.compute(p, p_r, K, n_prior=s["n"], n_known=s["n"])
        plain.append(np.linalg.norm(rotation_error(res0.R @ s["R"].T)))
        known.append(np.linalg.norm(rotation_error(res.R @ s["R"].T)))
        if len(known) <= 20:     # peer: cv2.solvePnP (LM) on X_i = x_ri / (n^T x_ri)
            x_r = np.column_stack([p_r, np.ones(len(p_r))]) @ Kinv.T
            X = x_r / (x_r @ s["n"])[:, None]
            rvec0, _ = cv2.Rodrigues(res.R)
            ok, rvec, tvec = cv2.solvePnP(X, p.reshape(-1, 1, 2), K, None, rvec0.copy(),
                                          res.t_d.reshape(3, 1).copy(), True,
                                          cv2.SOLVEPNP_ITERATIVE)
            R_cv, _ = cv2.Rodrigues(rvec)
            assert ok and np.abs(R_cv - res.R).max() < 1e-6
            assert np.abs(tvec.ravel() - res.t_d).max() < 1e-6
    with capsys.disabled():
        print(f"\n0.1 px noise, median rotation error: decomposition {np.median(plain):.2e} "
              f"rad, known normal {np.median(known):.2e} rad")
    assert np.median(known) < 0.8 * np.median(plain)


def test_known_normal_pointing_away_is_rejected():
    s = scene(np.random.default_rng(23), 1.0)
    with pytest.raises(hg.HomographyError, match="known plane normal|not in front"):
        hg.compute(s["p"], s["p_r"], K, R_prior=s["R"], n_known=-s["n"])


@pytest.mark.parametrize("p, p_r, msg", [
    (np.zeros((3, 2)), np.zeros((3, 2)), "at least 4 points"),
    (np.array([[0, 0], [1, 1], [2, 2], [5, 0.0]]), np.array([[0, 0], [1, 0], [0, 1], [1, 1.0]]),
     "collinear"),
    (np.array([[0, 0], [1, 0], [0, np.nan], [1, 1.0]]), np.array([[0, 0], [1, 0], [0, 1],
                                                                  [1, 1.0]]), "NaN"),
    (np.zeros((5, 2)), np.zeros((4, 2)), "do not match"),
    (np.zeros((4, 3)), np.zeros((4, 2)), "shape"),
])
def test_degenerate_input_raises_a_clear_error(p, p_r, msg):
    with pytest.raises(hg.HomographyError, match=msg):
        hg.compute(p, p_r, K)
