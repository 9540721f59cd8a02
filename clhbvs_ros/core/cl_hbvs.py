"""The CL-HBVS torque controller: control law (25) and composite learning law (30).

One :class:`CLHBVSController` owns the estimate ``b_x_hat`` of the feature point Q
(world frame {B}, metres) and the learning memory. Each control tick needs the joint
state, the robot kinematics at that state and the latest visual measurement:

* ``p``: homogeneous pixel ``[u, v, 1]`` of Q in the current image [px];
* ``R_tilde``: rotation ``c_R_cr`` from homography decomposition;
* ``alpha``: depth ratio ``z_r / z`` of Q.

``kappa = 0`` gives the Ad-HBVS baseline of the paper (no prediction-error term).
:class:`CLHBVSLaw` is the controller as the control law of
:class:`~clhbvs_ros.core.runtime.ControllerRuntime`.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from . import validate
from .geometry import _SMALL_ANGLE, depth, l_omega_coefficient, learning_regressor, \
    rotation_error
from .learning_law import LearningLaw


# The 1 kHz path: geometry.rotation_error and geometry.L_omega bit for bit (the same IEEE
# operations in the same order, every sum of products a numpy product), on plain floats
# where numpy would only add call overhead (test_cl_hbvs compares them).
def _rotation_error(R):
    """:func:`~clhbvs_ros.core.geometry.rotation_error` of a (3, 3) array, bit for bit."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    w0, w1, w2 = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)    # vee(R)
    w = np.array([w0, w1, w2])
    s = math.sqrt(w @ w)
    phi = math.atan2(s, 0.5 * (r00 + r11 + r22 - 1.0))
    if phi < _SMALL_ANGLE:
        k = 1.0 + phi * phi / 6.0 + 7.0 * phi ** 4 / 360.0
    elif phi < math.pi - 1e-3:
        k = phi / s
    else:
        return rotation_error(R)              # near pi: the axis from the symmetric part
    return np.array([w0 * k, w1 * k, w2 * k])


def _L_omega(e_omega):
    """:func:`~clhbvs_ros.core.geometry.L_omega` (eq. 16), bit for bit."""
    c = l_omega_coefficient(float(e_omega @ e_omega))
    e0, e1, e2 = e_omega.tolist()
    S = np.array([0.0, -e2, e1, e2, 0.0, -e0, -e1, e0, 0.0]).reshape(3, 3)   # skew(e_omega)
    s00, s01, s02, s10, s11, s12, s20, s21, s22 = (S @ S).ravel().tolist()
    # I - S / 2 + c S^2, element by element
    return np.array([(1.0 - 0.5 * 0.0) + c * s00, (0.0 - 0.5 * -e2) + c * s01,
                     (0.0 - 0.5 * e1) + c * s02, (0.0 - 0.5 * e2) + c * s10,
                     (1.0 - 0.5 * 0.0) + c * s11, (0.0 - 0.5 * -e0) + c * s12,
                     (0.0 - 0.5 * -e1) + c * s20, (0.0 - 0.5 * e0) + c * s21,
                     (1.0 - 0.5 * 0.0) + c * s22]).reshape(3, 3)


@dataclass
class Gains:
    """Gains of eqs. (25) and (30), paper values by default (Section IV).

    Attributes
    ----------
    K_d : (n,) joint damping [N m s / rad].
    K_p : (3,) gains on e_v = [u~, v~, -ln(alpha)].
    K_omega : (3,) gains on e_omega.
    Gamma : (3,) learning rates.
    kappa : weight of the prediction error (0: Ad-HBVS).
    rho : regularisation threshold of eq. (31).
    T_e : freezing time of Psi_e [s].
    tau_d : window of Psi_o [s].

    """

    K_d: np.ndarray = field(default_factory=lambda: np.array([22, 20, 22, 20, 5, 5, 4.0]))
    K_p: np.ndarray = field(default_factory=lambda: np.array([2.6e-4, 2.6e-4, 60.0]))
    K_omega: np.ndarray = field(default_factory=lambda: np.full(3, 25.0))
    Gamma: np.ndarray = field(default_factory=lambda: np.full(3, 0.3))
    kappa: float = 15.0
    rho: float = 1.0
    T_e: float = 5.0
    tau_d: float = 5.0

    def __post_init__(self):
        """Convert to float arrays and check sizes and signs (core.validate.vector)."""
        for name, n in (("K_d", None), ("K_p", 3), ("K_omega", 3), ("Gamma", 3)):
            try:
                v = validate.vector(getattr(self, name), name, n, lo=0.0, open_lo=True)
            except ValueError as exc:
                raise ValueError(f"gain {exc}") from None
            setattr(self, name, v)
        if not (math.isfinite(self.kappa) and self.kappa >= 0.0):
            raise ValueError(f"gain kappa must be >= 0, got {self.kappa}")
        for name in ("rho", "T_e", "tau_d"):
            v = float(getattr(self, name))
            if not v > 0.0:
                raise ValueError(f"gain {name} must be > 0, got {v}")
            setattr(self, name, v)


@dataclass
class ControlOutput:
    """One tick of the controller (all in SI units; frames as in the module doc).

    Attributes
    ----------
    tau : (n,) command [N m]; includes g(q) unless the robot compensates gravity.
    e_v : (3,) extended translation error [px, px, 1] (eq. 19).
    e_omega : (3,) rotation error [rad] (eq. 11).
    x_hat_dot : (3,) estimate rate [m / s] (eq. 30), already applied when learning.

    """

    tau: np.ndarray
    e_v: np.ndarray
    e_omega: np.ndarray
    x_hat_dot: np.ndarray


class CLHBVSController:
    """Dynamics-based composite-learning HBVS, eqs. (25) and (30).

    Parameters
    ----------
    K : (3, 3) camera intrinsics [px].
    mount : :class:`~clhbvs_ros.core.robot_model.CameraMount` (hand-eye, flange to camera).
    gains : :class:`Gains`.
    x_hat0 : (3,) initial estimate of b_x [m].
    gravity_in_command : include g(q) in the torque (eq. 25 as written). False for
        robots that add gravity themselves (libfranka / franka_ros2 effort interface).
    learning_law : :class:`~clhbvs_ros.core.learning_law.LearningLaw` (default: the
        paper's law (30)).

    """

    def __init__(self, K, mount, gains, x_hat0, gravity_in_command=True, learning_law=None):
        self.K = K
        self.mount = mount
        self.gains = gains
        self.x_hat0 = np.asarray(x_hat0, dtype=float).copy()
        self.x_hat = self.x_hat0.copy()
        # "ie_hold" with adaptive_correction: delta, added to x_hat in (25) (learning_law.py)
        self.x_correction = np.zeros(3)
        self.gravity_in_command = bool(gravity_in_command)
        self.learning_law = learning_law or LearningLaw()
        self.memory = self.learning_law.make_memory(gains.tau_d, gains.T_e, gains.rho)
        self.p_r = None
        self.e_v = self.e_omega = self._ab_e = None
        self.alpha = 1.0
        # Scale of K_p and K_omega in [0, 1] (1: the paper's law). A ramp from 0 to 1 after
        # a reference switch softens the step in e_v, e_omega (an option, off by default).
        self.gain_scale = 1.0

    def set_intrinsics(self, K):
        """Set the camera intrinsics K (3, 3) [px] used by (21) and the regressor (9)."""
        self.K = np.asarray(K, dtype=float).reshape(3, 3).copy()

    @property
    def K(self):
        """The camera intrinsics (3, 3) [px]."""
        return self._K

    @K.setter
    def K(self, K):
        self._K = np.asarray(K, dtype=float)
        self.k3 = self._K[2].copy()
        self._K_rows = self._K.tolist() if self._K.shape == (3, 3) else None

    def reset(self):
        """Restore the initial estimate and forget the learning memory."""
        self.x_hat = self.x_hat0.copy()
        self.x_correction = np.zeros(3)
        self.memory.reset()

    def set_reference(self, p_r):
        """Set the reference pixel p_r = [u_r, v_r] (or [u_r, v_r, 1]) of Q [px]."""
        p_r = np.asarray(p_r, dtype=float).ravel()
        self.p_r = p_r[:2].copy()
        self._p_r = self.p_r.tolist()

    # -- eq. (9): learning data ---------------------------------------------------
    def add_learning_sample(self, t, p, kin, weight):
        """Add (Phi, y) of an image captured at time t with kinematics ``kin`` at t.

        Parameters
        ----------
        t : capture time of the image [s].
        p : (3,) homogeneous pixel of Q in that image.
        kin : :class:`~clhbvs_ros.core.robot_model.Kinematics` at the capture time.
        weight : time this image stands for [s] (its frame period).

        """
        c_R_b, c_t_b = self.mount.world_in_camera(kin.b_R_e, kin.b_t_e)
        Phi, y = learning_regressor(self.K, p, c_R_b, c_t_b)
        if not getattr(self.memory, "uses_depth", False):
            self.memory.add(t, Phi, y, weight)
        else:       # z(b_x) = k_3^T (c_R_b b_x + c_t_b) weights the image (learning_law.py)
            k3 = self.K[2]
            self.memory.add(t, Phi, y, weight, (c_R_b.T @ k3, float(k3 @ c_t_b)))

    # -- eq. (25) and (30) ----------------------------------------------------------
    def set_measurement(self, p, R_tilde, alpha):
        """Set the latest visual measurement of Q; it is held until the next one.

        Parameters
        ----------
        p : (2,) or (3,) pixel [u, v] of Q in the current image [px].
        R_tilde : (3, 3) ``c_R_cr`` from homography decomposition.
        alpha : depth ratio z_r / z of Q (> 0).

        Everything of eqs. (19), (11), (16) and (21) that does not depend on the joint
        state is computed here once per image, not once per control tick.
        """
        if self.p_r is None:
            raise RuntimeError("set_reference() must be called before set_measurement()")
        g = self.gains
        alpha = float(alpha)
        # Plain floats where numpy would only add call overhead (element-wise arithmetic,
        # the same IEEE operations in the same order); every sum of products stays a numpy
        # product, so the results are bit for bit those of the array expressions in the
        # comments (test_cl_hbvs checks it).
        u, v = float(p[0]), float(p[1])
        p_r0, p_r1 = self._p_r
        e_v = [u - p_r0, v - p_r1, -math.log(alpha)]                                 # (19)
        self.e_v = np.array(e_v)
        e_omega = _rotation_error(np.asarray(R_tilde, dtype=float))                  # (11)
        self.e_omega = e_omega
        # Kc0 = K_c(K, [u, v, 0]) = K - p_0 k_3^T, eq. (21)
        (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = self._K_rows
        Kc0 = np.array([k00 - u * k20, k01 - u * k21, k02 - u * k22,
                        k10 - v * k20, k11 - v * k21, k12 - v * k22,
                        k20 - 0.0 * k20, k21 - 0.0 * k21, k22 - 0.0 * k22]).reshape(3, 3)
        # K_e = Kc0 c_R_b, so K_e^T K_p e_v = c_R_b^T a and the rotation term of (25)
        # is J_w^T c_R_b^T b with:
        s = self.gain_scale
        kp0, kp1, kp2 = g.K_p.tolist()
        a = Kc0.T @ np.array([(s * kp0) * e_v[0], (s * kp1) * e_v[1], (s * kp2) * e_v[2]])
        kw0, kw1, kw2 = g.K_omega.tolist()
        w0, w1, w2 = e_omega.tolist()
        b = (_L_omega(e_omega).T @                                                    # (16)
             np.array([(s * kw0) * w0, (s * kw1) * w1, (s * kw2) * w2]))
        # c_R_b^T = b_R_e c_R_e^T: keep c_R_e^T [alpha a, b] so a tick needs one product.
        # (The sign factors are +1; see their definition below.)
        ka = self.translation_sign * alpha
        kb = self.rotation_sign
        (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
        ab = np.array([ka * a0, kb * b0, ka * a1, kb * b1, ka * a2, kb * b2]).reshape(3, 2)
        self._ab_e = self.mount.c_R_e.T @ ab
        self._kappa_signed = self.prediction_sign * g.kappa
        self.alpha = alpha

    def step(self, t, dq, kin, dt):
        """Torque (25) at the current state and one Euler step of the learning law (30).

        Parameters
        ----------
        t : current time [s] (freezes Psi_e at T_e).
        dq : (n,) joint velocity [rad / s].
        kin : kinematics at the current joint position.
        dt : step of the estimate update [s].

        Returns
        -------
        ControlOutput.

        """
        g = self.gains
        wm = kin.b_R_e @ self._ab_e                   # c_R_b^T [alpha a, b]
        (aw0, m0), (aw1, m1), (aw2, m2) = wm.tolist()   # aw = wm[:, 0]: alpha K_e^T K_p e_v
        # r = b_x_hat + delta - b_t_e (delta: 0 in (30))
        x0, x1, x2 = self.x_hat.tolist()
        c0, c1, c2 = self.x_correction.tolist()
        t0, t1, t2 = kin.b_t_e.tolist()
        r0, r1, r2 = (x0 + c0) - t0, (x1 + c1) - t1, (x2 + c2) - t2
        # alpha J^T A_e_hat^T K_p e_v = J^T [-alpha w; alpha w x r]          (21), (26)
        # f = [aw, wm[:, 1] - aw x r]
        f = np.array([aw0, aw1, aw2, m0 - (aw1 * r2 - aw2 * r1), m1 - (aw2 * r0 - aw0 * r2),
                      m2 - (aw0 * r1 - aw1 * r0)])
        tau = kin.J.T @ f - g.K_d * dq                                               # (25)
        if self.gravity_in_command:
            tau += kin.g
        # eq. (26): Y(p, q, K_p e_v) dq = -alpha [w]x J_w dq = (J_w dq) x (alpha w)
        v0, v1, v2 = (kin.J[3:] @ dq).tolist()
        y0, y1, y2 = v1 * aw2 - v2 * aw1, v2 * aw0 - v0 * aw2, v0 * aw1 - v1 * aw0
        mem = self.memory
        mem.update_time(t)
        # Psi_rho^+ xi = Psi_rho^+ Psi_e x_hat - Psi_rho^+ int(Phi y)          (28), (31)
        # (the gradient term is weighted by w once IE is reached with law "ie_hold")
        law = self.learning_law
        w = 1.0 if law.is_paper else law.gradient_gain(mem)
        ws = w * self.adaptation_sign
        ks = self._kappa_signed
        i0, i1, i2 = (mem.inv_Psi_Psi @ self.x_hat).tolist()
        j0, j1, j2 = mem.inv_Psi_Phi_y.tolist()
        G0, G1, G2 = g.Gamma.tolist()
        # x_hat_dot = Gamma (w Y dq - kappa Psi_rho^+ xi)                                (30)
        d0 = G0 * (ws * y0 - ks * (i0 - j0))
        d1 = G1 * (ws * y1 - ks * (i1 - j1))
        d2 = G2 * (ws * y2 - ks * (i2 - j2))
        self.x_hat = np.array([x0 + dt * d0, x1 + dt * d1, x2 + dt * d2])
        x_hat_dot = np.array([d0, d1, d2])
        if w < 1.0 and law.adaptive_correction:         # the rest of Gamma Y dq drives delta
            Y_dq = np.array([y0, y1, y2])
            self.x_correction = self.x_correction + dt * g.Gamma * (
                ((1.0 - w) * self.adaptation_sign) * Y_dq
                - self._kappa_signed * (mem.inv_Psi_Psi @ self.x_correction))
        return ControlOutput(tau, self.e_v, self.e_omega, x_hat_dot)

    def depth_estimate(self, kin):
        """Estimated depth z_hat of Q at kinematics ``kin`` [m] (eq. 8)."""
        c_R_b, c_t_b = self.mount.world_in_camera(kin.b_R_e, kin.b_t_e)
        return depth(self.K, c_R_b, c_t_b, self.x_hat)

    # Signs of the terms of (25) and (30). They are +1; tests flip one at a time to
    # show that the Lyapunov check (32) detects a wrong sign. They are folded into the
    # per-image quantities of set_measurement(), so they cost nothing per tick.
    translation_sign = 1.0
    rotation_sign = 1.0
    adaptation_sign = 1.0
    prediction_sign = 1.0


class CLHBVSLaw:
    """The CL-HBVS law (25, 30) as the runtime's control law (Ad-HBVS with kappa = 0)."""

    def __init__(self, controller, references, feature_index):
        self.controller = controller
        self.references = references          # name -> (N, 2) pixels
        self.fi = int(feature_index)
        self.learns = True

    def set_intrinsics(self, K):
        """Set the camera intrinsics (from a valid CameraInfo)."""
        self.controller.set_intrinsics(K)

    def select_reference(self, name):
        """Servo to the reference called ``name``."""
        self.controller.set_reference(self.references[name][self.fi])

    def set_measurement(self, meas):
        """Use :class:`~.measurement_gate.Measurement` ``meas`` from this tick on."""
        self.controller.set_measurement(meas.p, meas.R, meas.alpha)

    def set_measurement_values(self, p, R, alpha):
        """Use (p, R_tilde, alpha), e.g. a measurement propagated to now."""
        self.controller.set_measurement(p, R, alpha)

    def learn(self, t, meas, kin_img, weight):
        """Add the learning sample of ``meas`` with the kinematics at its capture time."""
        self.controller.add_learning_sample(t, meas.p, kin_img, weight)

    def step(self, t, q, dq, kin, dt):
        """Torque (25) and one step of (30)."""
        return self.controller.step(t, dq, kin, dt)

    def set_gain_scale(self, s):
        """Scale K_p and K_omega by s in [0, 1] (switch ramp)."""
        self.controller.gain_scale = s

    @property
    def memory(self):
        """The composite learning memory."""
        return self.controller.memory

    @property
    def x_hat(self):
        """The estimate b_x_hat [m]."""
        return self.controller.x_hat

    @x_hat.setter
    def x_hat(self, value):
        self.controller.x_hat = value

    @property
    def x_correction(self):
        """The correction delta that (25) adds to x_hat ("ie_hold", learning_law.py)."""
        return self.controller.x_correction

    @x_correction.setter
    def x_correction(self, value):
        self.controller.x_correction = value
