"""Cramer-Rao bound of b_x (the feature point Q in {B}) from images with known kinematics.

Each image i gives the pixel of Q, ``p_i = pi(c_R_b,i b_x + c_t_b,i) + n_i`` with
independent Gaussian noise ``n_i ~ N(0, sigma^2 I_2)`` and the camera pose known from the
joint state (eq. 6). The Fisher information of b_x is

    ``F = sum_i J_i^T J_i / sigma^2``,  ``J_i = d pi / d b_x = K_c(p_i)[:2] c_R_b,i / z_i``

(``K_c = K - p k_3^T`` of eq. 9; its rows 1-2 are the derivative of the projection times
z). Any unbiased estimator from these images has ``Cov(b_x_hat) >= F^-1``; the depth
``z_hat = g^T b_x_hat + h`` of Q in a camera with ``g = c_R_b^T k_3`` then has a standard
deviation of at least ``sqrt(g^T F^-1 g)``. The pixels of the other corners add nothing:
with known camera poses each corner is an independent unknown (F is block diagonal).

The noise must be independent from image to image for the bound to hold: real detections
of a still tag repeat their error, and then the images of a still camera count as one.
"""

import numpy as np

from .geometry import K_c, project


class CramerRaoBound:
    """Accumulates the Fisher information of b_x image by image (true geometry).

    Parameters
    ----------
    K : (3, 3) intrinsics [px].
    b_x : (3,) true position of Q in {B} [m] (the bound is evaluated at the truth).
    sigma_px : standard deviation of the pixel noise per coordinate [px] (> 0).

    """

    def __init__(self, K, b_x, sigma_px):
        if not sigma_px > 0.0:
            raise ValueError(f"sigma_px must be > 0, got {sigma_px}")
        self.K = np.asarray(K, dtype=float)
        self.b_x = np.asarray(b_x, dtype=float).reshape(3)
        self.sigma_px = float(sigma_px)
        self.fisher = np.zeros((3, 3))
        self.images = 0

    def add(self, c_R_b, c_t_b):
        """Add one image taken with the camera pose (c_R_b, c_t_b)."""
        c_x = c_R_b @ self.b_x + c_t_b
        z = float(c_x[2] * self.K[2, 2])
        if not z > 0.0:
            return                        # Q behind the camera: no pixel
        p = np.append(project(self.K, c_x), 1.0)
        J = K_c(self.K, p)[:2] @ c_R_b / z
        self.fisher += J.T @ J / self.sigma_px ** 2
        self.images += 1

    def covariance(self):
        """Lower bound F^-1 on the covariance of b_x_hat [m^2]; inf while F is singular."""
        lam = np.linalg.eigvalsh(self.fisher)
        if self.images == 0 or lam[0] <= 1e-12 * max(lam[-1], 1e-300):
            return np.full((3, 3), np.inf)
        return np.linalg.inv(self.fisher)

    def depth_std(self, c_R_b):
        """Bound on the standard deviation of z_hat in the camera c_R_b [m]."""
        g = c_R_b.T @ self.K[2]
        C = self.covariance()
        if not np.all(np.isfinite(C)):
            return float("inf")
        return float(np.sqrt(g @ C @ g))
