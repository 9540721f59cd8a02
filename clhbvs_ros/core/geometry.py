"""Camera and rotation geometry of the CL-HBVS paper (Lai et al., IEEE TIE 2023).

Conventions
-----------
* ``b`` is the world frame {B} (robot base), ``c`` the current camera frame {C}
  (OpenCV optical convention: x right, y down, z forward), ``e`` the end-effector
  frame {E} (the flange).
* ``c_R_b`` (3x3) rotates vectors from {B} to {C}; ``c_t_b`` (3,) [m] is the origin of
  {B} expressed in {C}, so that a point ``b_x`` in {B} is ``c_x = c_R_b @ b_x + c_t_b``
  in {C} (eq. 6).
* Pixel coordinates ``p = [u, v, 1]`` are homogeneous [px]; ``K`` is the 3x3 intrinsic
  matrix [px].

Everything here is plain numpy: no ROS, no robot model.
"""

import math

import numpy as np

# Below this angle [rad] series expansions replace the closed forms (exact to ~1e-17).
_SMALL_ANGLE = 1e-4


def skew(w):
    """Return the skew-symmetric matrix [w]x of a 3-vector w (eq. 14)."""
    return np.array([[0.0, -w[2], w[1]],
                     [w[2], 0.0, -w[0]],
                     [-w[1], w[0], 0.0]])


def vee(S):
    """Return w such that [w]x = (S - S^T) / 2 for a 3x3 matrix S (inverse of skew)."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def project(K, c_x):
    """Pinhole projection (eq. 3/5): pixels of points given in the camera frame.

    Parameters
    ----------
    K : (3, 3) intrinsic matrix [px].
    c_x : (3,) or (N, 3) points in {C} [m], with positive depth.

    Returns
    -------
    (2,) or (N, 2) pixel coordinates (u, v) [px].

    """
    c_x = np.asarray(c_x, dtype=float)
    h = c_x @ K.T
    return h[..., :2] / h[..., 2:3]


def depth(K, c_R_b, c_t_b, b_x):
    """Depth z of the point b_x in {C} (eq. 7; eq. 8 when b_x is an estimate) [m].

    ``k_3^T (c_R_b b_x + c_t_b)``: with the last row of K equal to [0, 0, 1] this is the
    z coordinate of the point in the camera frame.
    """
    return float(K[2] @ (c_R_b @ b_x + c_t_b))


def K_c(K, p):
    """Return the matrix of Property 1 (eq. 9) at pixel p: rows k1 - u k3, k2 - v k3, 0.

    Written as ``K - p k_3^T`` with ``p = [u, v, 1]``, whose last row vanishes. It
    satisfies ``K_c(p) @ c_x = 0`` for every point ``c_x`` that projects to ``p``.
    """
    return K - np.outer(p, K[2])


def learning_regressor(K, p, c_R_b, c_t_b):
    """Return (Phi, y) of the linear projection model y = Phi^T b_x (eq. 9).

    Parameters
    ----------
    K : (3, 3) intrinsics [px].
    p : (3,) homogeneous pixel [u, v, 1] of the feature at the capture time.
    c_R_b, c_t_b : pose of {B} in {C} at the *same* capture time.

    Returns
    -------
    Phi : (3, 3) regressor ``c_R_b^T K_c(p)^T``.
    y : (3,) vector ``-K_c(p) c_t_b`` [px m].

    """
    Kc = K_c(K, p)
    return c_R_b.T @ Kc.T, -Kc @ c_t_b


def rotation_error(R):
    """Axis-angle rotation error e_omega = mu * phi of a rotation matrix (eqs. 11, 13).

    Exact and smooth near phi = 0 (series of phi / sin(phi)) and well defined near
    phi = pi (axis from the symmetric part of R). phi is in [0, pi].

    Returns
    -------
    (3,) e_omega [rad].

    """
    w = vee(R)                                  # sin(phi) * mu
    s = math.sqrt(w @ w)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)   # cos(phi)
    phi = math.atan2(s, c)
    if phi < _SMALL_ANGLE:
        # phi / sin(phi) = 1 + phi^2/6 + 7 phi^4/360
        return w * (1.0 + phi * phi / 6.0 + 7.0 * phi ** 4 / 360.0)
    if phi < math.pi - 1e-3:
        return w * (phi / s)
    # Near pi: (R + R^T)/2 - cos(phi) I = (1 - cos(phi)) mu mu^T.
    B = 0.5 * (R + R.T) - c * np.eye(3)
    i = int(np.argmax(np.diag(B)))
    mu = B[:, i] / math.sqrt(B[i, i] * (1.0 - c))
    if mu @ w < 0.0:
        mu = -mu
    return mu * phi


def rotation_from_axis_angle(e):
    """Rotation matrix exp([e]x) of an axis-angle vector e [rad] (Rodrigues)."""
    phi = math.sqrt(e @ e)
    S = skew(e)
    if phi < _SMALL_ANGLE:
        a = 1.0 - phi * phi / 6.0
        b = 0.5 - phi * phi / 24.0
    else:
        a = math.sin(phi) / phi
        b = (1.0 - math.cos(phi)) / (phi * phi)
    return np.eye(3) + a * S + b * (S @ S)


def L_omega(e_omega):
    """Jacobian-like matrix L_omega of eq. (16), as a function of e_omega = mu * phi.

    ``I - phi/2 [mu]x + (1 - sinc(phi) / sinc^2(phi/2)) [mu]x^2``, written as
    ``I - 1/2 [e]x + c(phi) [e]x^2`` with ``c = (1 - sinc(phi)/sinc^2(phi/2)) / phi^2``,
    whose series ``1/12 + phi^2/720 + phi^4/30240`` is used near phi = 0 (the paper's
    "sinc(0) = 0" is a misprint: sinc(0) = 1). It satisfies
    ``d e_omega / dt = -L_omega c_omega`` when ``dR/dt = -[c_omega]x R`` (eq. 15), and
    ``det(L_omega) = 1 / sinc^2(phi/2)`` (eq. 17).
    """
    c = l_omega_coefficient(float(e_omega @ e_omega))
    S = skew(e_omega)
    return np.eye(3) - 0.5 * S + c * (S @ S)


def l_omega_coefficient(phi2):
    """Return c of L_omega = I - S/2 + c S^2 (eq. 16) for phi2 = ||e_omega||^2 [rad^2].

    c = 1/phi^2 - (1 + cos phi) / (2 phi sin phi); its series below 1e-3 rad.
    """
    phi = math.sqrt(phi2)
    if phi < 1e-3:
        return 1.0 / 12.0 + phi2 / 720.0 + phi2 * phi2 / 30240.0
    return 1.0 / phi2 - (1.0 + math.cos(phi)) / (2.0 * phi * math.sin(phi))


def is_rotation(R, tol=1e-6):
    """Return True when R is a proper rotation matrix to within tol."""
    R = np.asarray(R, dtype=float)
    return (R.shape == (3, 3) and np.all(np.isfinite(R))
            and np.allclose(R @ R.T, np.eye(3), atol=tol)
            and abs(np.linalg.det(R) - 1.0) < tol)


def rotation_from_quaternion(quat, tol=1e-3):
    """(3, 3) rotation of the quaternion (w, x, y, z); None unless finite and |q| = 1 +- tol."""
    w, x, y, z = (float(v) for v in quat)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and abs(n - 1.0) <= tol):
        return None
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
