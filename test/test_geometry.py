"""Camera and rotation geometry (eqs. 3, 5, 7-9, 11, 13-17)."""

import math

import numpy as np
import pytest

from clhbvs_ros.core import geometry as geo


def random_rotation(rng, max_angle=math.pi):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return geo.rotation_from_axis_angle(axis * rng.uniform(0, max_angle))


def test_skew_and_vee_are_inverse():
    w = np.array([0.3, -1.2, 2.0])
    S = geo.skew(w)
    assert np.allclose(S, -S.T)
    assert np.allclose(S @ np.array([1.0, 2.0, 3.0]), np.cross(w, [1.0, 2.0, 3.0]))
    assert np.allclose(geo.vee(S), w)


@pytest.mark.parametrize("phi", [0.0, 1e-12, 1e-8, 1e-5, 1e-3, 0.5, 2.0, math.pi - 1e-2,
                                 math.pi - 1e-6, math.pi])
def test_rotation_error_round_trip(phi):
    rng = np.random.default_rng(1)
    for _ in range(20):
        mu = rng.normal(size=3)
        mu /= np.linalg.norm(mu)
        R = geo.rotation_from_axis_angle(mu * phi)
        e = geo.rotation_error(R)
        assert abs(np.linalg.norm(e) - phi) < 1e-9
        # the axis is unique except at phi = pi, where -mu is as good as mu
        assert np.allclose(geo.rotation_from_axis_angle(e), R, atol=1e-9)
        if 1e-6 < phi < math.pi - 1e-6:
            assert np.allclose(e, mu * phi, atol=1e-9)


def test_rotation_error_is_smooth_near_zero():
    """Closed form and series agree across the switch-over angle."""
    mu = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    for phi in np.linspace(0.5e-4, 2e-4, 31):
        e = geo.rotation_error(geo.rotation_from_axis_angle(mu * phi))
        assert np.allclose(e, mu * phi, rtol=0, atol=1e-15)


def test_L_omega_is_the_jacobian_of_e_omega():
    """d e_omega/dt = -L_omega c_omega when dR/dt = -[c_omega]x R (eq. 15)."""
    rng = np.random.default_rng(2)
    for max_angle in (1e-6, 1e-2, 1.0, 2.5, 3.0):
        R = random_rotation(rng, max_angle)
        w = rng.normal(size=3)
        h = 1e-6
        Rp = geo.rotation_from_axis_angle(-w * h) @ R
        Rm = geo.rotation_from_axis_angle(w * h) @ R
        de = (geo.rotation_error(Rp) - geo.rotation_error(Rm)) / (2 * h)
        L = geo.L_omega(geo.rotation_error(R))
        assert np.allclose(de, -L @ w, atol=1e-6), max_angle


def test_L_omega_determinant_eq17():
    for phi in (1e-6, 0.3, 1.5, 3.0):
        e = np.array([0.0, 0.6, 0.8]) * phi
        expected = 1.0 / (math.sin(phi / 2) / (phi / 2)) ** 2
        assert abs(np.linalg.det(geo.L_omega(e)) - expected) < 1e-9 * expected


def test_projection_depth_and_linear_model():
    """p = K c_x / z (5), z (7), y = Phi^T b_x (9) and K_c(p) c_x = 0."""
    rng = np.random.default_rng(3)
    K = np.array([[612.0, 0, 322], [0, 612, 234], [0, 0, 1]])
    c_R_b = random_rotation(rng)
    b_x = np.array([0.53, -0.11, 0.04])
    c_t_b = np.array([0.0, 0.0, 0.5]) - c_R_b @ b_x      # Q 0.5 m in front
    c_x = c_R_b @ b_x + c_t_b
    uv = geo.project(K, c_x)
    assert np.allclose(uv, [322.0, 234.0])
    p = np.array([uv[0], uv[1], 1.0])
    assert abs(geo.depth(K, c_R_b, c_t_b, b_x) - 0.5) < 1e-12
    assert np.allclose(geo.K_c(K, p) @ c_x, 0.0, atol=1e-10)
    Phi, y = geo.learning_regressor(K, p, c_R_b, c_t_b)
    assert np.allclose(Phi.T @ b_x, y, atol=1e-10)
    # a wrong point violates the model
    assert not np.allclose(Phi.T @ (b_x + [0.01, 0.0, 0.0]), y, atol=1e-3)


def test_is_rotation():
    assert geo.is_rotation(np.eye(3))
    assert not geo.is_rotation(np.diag([1.0, 1.0, -1.0]))
    assert not geo.is_rotation(np.eye(3) * 1.01)
