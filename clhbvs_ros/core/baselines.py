"""Classic kinematic visual-servo baselines for the benchmark harness (not the paper's law).

Two textbook controllers, run in the same offline harness and scene as CL-HBVS so that
their convergence can be compared:

* :class:`TwoHalfDVS`: 2 1/2-D visual servoing (Malis, Chaumette, Boudet 1999, the
  paper's ref. [7]). Error ``e = [x - x*, y - y*, ln(Z / Z*), theta u]`` of the feature
  point Q in normalised coordinates, with ``Z / Z* = 1 / alpha`` and ``theta u`` from the
  homography; the interaction matrix is block triangular and is inverted exactly.
* :class:`PointIBVS`: classic image-based visual servoing on the N tag corners,
  ``v_c = -lambda L^+ (s - s*)`` with the interaction matrix at the current features and
  the estimated depths ``Z_i = Z*_i_hat / alpha_i``.

Both depend on a *constant* estimate ``Z*_hat`` of the depth of Q at the reference pose,
given to them as the true depth times ``depth_scale`` (1: exact, the baselines' best case;
the paper's initial guess ``b_x_hat(0)`` lies behind the reference camera, so it cannot
serve here). Removing that dependence is what the paper's depth learning is for.

Both output a camera twist ``[v_c; omega_c]`` in the current camera frame {C} (m/s,
rad/s). It is mapped to joint velocities by the damped pseudo-inverse of the flange
Jacobian, integrated into a joint reference ``q_d`` and tracked by a joint PD loop with
gravity compensation: ``tau = g(q) + K_q (q_d - q) + D_q (dq_d - dq)`` (N m), with
critically damped gains from the joint inertias, ``K_q = omega_n^2 M_jj``, ``D_q = 2 omega_n
M_jj`` (the model has no motor armature, so the fixed gains of franka_ros's joint impedance
example, D = 15 N m s/rad on a 0.007 kg m^2 wrist, are unstable at 1 kHz).
"""

import math

import numpy as np

from .cl_hbvs import ControlOutput
from .geometry import rotation_error


def point_interaction(x, y, Z):
    """Interaction matrix (2 x 6) of a normalised image point (x, y) at depth Z [m]."""
    return np.array([[-1.0 / Z, 0.0, x / Z, x * y, -(1.0 + x * x), y],
                     [0.0, -1.0 / Z, y / Z, 1.0 + y * y, -x * y, -x]])


class KinematicVS:
    """Common part: reference, measurement, twist to joint torque.

    Parameters
    ----------
    K : (3, 3) intrinsics [px].
    mount : :class:`~clhbvs_ros.core.robot_model.CameraMount`.
    feature_index : index of Q among the N points.
    lam : visual-servo gain lambda [1 / s].
    max_twist : (2,) caps on ||v_c|| [m/s] and ||omega_c|| [rad/s] (a real robot's
        Cartesian limits are 1.7 m/s and 2.5 rad/s).
    damping : damping of the Jacobian pseudo-inverse (least squares).
    joint_inertia : (n,) diagonal of M(q) [kg m^2] for the joint PD gains.
    omega_n : bandwidth of the joint PD loop [rad / s].

    """

    name = "kinematic"

    def __init__(self, K, mount, feature_index=0, lam=1.0, max_twist=(0.5, 1.0),
                 damping=1e-3, joint_inertia=np.ones(7), omega_n=25.0):
        self.K = np.asarray(K, dtype=float)
        self.K_inv = np.linalg.inv(self.K)
        self.mount = mount
        self.x_hat = np.full(3, np.nan)                          # no estimate of b_x
        self.fi = int(feature_index)
        self.lam = float(lam)
        self.max_twist = (float(max_twist[0]), float(max_twist[1]))
        self.damping = float(damping)
        inertia = np.asarray(joint_inertia, dtype=float)
        self.K_q, self.D_q = omega_n ** 2 * inertia, 2.0 * omega_n * inertia
        self.gain_scale = 1.0
        self.reset()

    def reset(self):
        """Forget the reference, the measurement and the joint reference."""
        self.m_r = self.Z_r = self.p_r = None
        self.twist = np.zeros(6)
        self.e_v = self.e_omega = None
        self.q_d = None

    def set_reference(self, p_r, z_q, n_r):
        """Set the reference image.

        Parameters
        ----------
        p_r : (N, 2) reference pixels [px].
        z_q : estimate Z*_hat of the depth of Q at the reference [m] (> 0).
        n_r : (3,) plane normal in the reference camera frame.

        """
        if not z_q > 0.0:
            raise ValueError(f"reference depth estimate must be > 0, got {z_q}")
        p_r = np.asarray(p_r, dtype=float)
        self.m_r = np.column_stack([p_r, np.ones(len(p_r))]) @ self.K_inv.T
        # points of one plane: 1 / Z_i is proportional to n_r^T m_i
        nm = self.m_r @ np.asarray(n_r, dtype=float)
        self.Z_r = z_q * nm[self.fi] / nm
        self.p_r = p_r

    def set_measurement(self, p, R_tilde, alpha):
        """Set the current pixels (N, 2), ``R_tilde = c_R_cr`` and depth ratios (N,)."""
        p = np.asarray(p, dtype=float)
        m = np.column_stack([p, np.ones(len(p))]) @ self.K_inv.T
        alpha = np.asarray(alpha, dtype=float)
        # reported like the paper's e_v, e_omega (eq. 19, 11), for the plots and metrics
        self.e_v = np.array([p[self.fi, 0] - self.p_r[self.fi, 0],
                             p[self.fi, 1] - self.p_r[self.fi, 1],
                             -math.log(alpha[self.fi])])
        self.e_omega = rotation_error(np.asarray(R_tilde, dtype=float))
        v = self.camera_twist(m, np.asarray(R_tilde, dtype=float), alpha)
        for i, cap in ((slice(0, 3), self.max_twist[0]), (slice(3, 6), self.max_twist[1])):
            n = np.linalg.norm(v[i])
            if n > cap:
                v[i] *= cap / n
        self.twist = v

    def camera_twist(self, m, R_tilde, alpha):
        """Twist [v_c; omega_c] in {C} from normalised points m (N, 3)."""
        raise NotImplementedError

    def step(self, t, dq, kin, dt, q):
        """Joint torque tracking the joint velocity that realises the camera twist."""
        b_R_c = kin.b_R_e @ self.mount.e_R_c
        s = self.gain_scale
        w_b = s * (b_R_c @ self.twist[3:])
        v_c_b = s * (b_R_c @ self.twist[:3])
        r = kin.b_R_e @ self.mount.e_t_c                       # flange -> camera, in {B}
        v_e = v_c_b - np.cross(w_b, r)                         # velocity of the flange
        J = kin.J
        JJt = J @ J.T + self.damping ** 2 * np.eye(6)
        dq_d = J.T @ np.linalg.solve(JJt, np.concatenate([v_e, w_b]))
        if self.q_d is None:
            self.q_d = np.asarray(q, dtype=float).copy()
        self.q_d = self.q_d + dt * dq_d
        tau = kin.g + self.K_q * (self.q_d - q) + self.D_q * (dq_d - dq)
        return ControlOutput(tau, self.e_v, self.e_omega, np.zeros(3))


class TwoHalfDVS(KinematicVS):
    """2 1/2-D visual servoing (Malis et al. 1999) with a constant depth estimate."""

    name = "2.5d"

    def camera_twist(self, m, R_tilde, alpha):
        """Exponential decrease of e = [x - x*, y - y*, ln(Z/Z*), theta u]."""
        x, y = m[self.fi, 0], m[self.fi, 1]
        e_t = np.array([x - self.m_r[self.fi, 0], y - self.m_r[self.fi, 1],
                        -math.log(alpha[self.fi])])
        # theta u of c*_R_c = R_tilde^T; omega = -lambda theta u  (L_omega theta u = theta u)
        w = self.lam * rotation_error(R_tilde)
        L_v = np.array([[-1.0, 0.0, x], [0.0, -1.0, y], [0.0, 0.0, -1.0]])
        L_vw = np.array([[x * y, -(1.0 + x * x), y],
                         [1.0 + y * y, -x * y, -x],
                         [-y, x, 0.0]])
        Z_hat = self.Z_r[self.fi] / alpha[self.fi]
        v = -Z_hat * np.linalg.solve(L_v, self.lam * e_t + L_vw @ w)
        return np.concatenate([v, w])


class PointIBVS(KinematicVS):
    """Point-based IBVS on all N points, interaction matrix at the current features."""

    name = "ibvs"

    def camera_twist(self, m, R_tilde, alpha):
        """``-lambda L^+ (s - s*)`` with ``Z_i = Z*_i_hat / alpha_i``."""
        Z = self.Z_r / alpha
        L = np.vstack([point_interaction(m[i, 0], m[i, 1], Z[i]) for i in range(len(m))])
        e = (m[:, :2] - self.m_r[:, :2]).ravel()
        return -self.lam * np.linalg.lstsq(L, e, rcond=None)[0]


BASELINES = {TwoHalfDVS.name: TwoHalfDVS, PointIBVS.name: PointIBVS}
