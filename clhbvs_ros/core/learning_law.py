"""Learning-law variants of CL-HBVS: the paper's law (30) and "ie_hold".

The paper's law (30) is ``x_hat_dot = Gamma (Y(p, q, K_p e_v) dq - kappa Psi_rho^+ xi)``.
After a reference switch the gradient term ``Gamma Y dq`` is large (e_v steps, the arm
accelerates) and throws the estimate far from b_x although Psi_e is frozen with
``lambda_min(Psi_e) >= rho`` (interval excitation, IE, reached): the estimate is exact only
between switches.

``ie_hold`` (an option; "paper" stays the default) changes two things *once IE is reached*
(Psi_e frozen at T_e with lambda_min >= rho); before that it is the paper's law exactly:

1. the gradient term is weighted by ``w`` (``gradient_weight``, default 0):
   ``x_hat_dot = Gamma (w Y dq - kappa Psi_rho^+ xi)``;
2. (``information_memory``, default on) the memory keeps learning from every later image
   instead of freezing the first window: each image adds ``Phi Phi^T / z_i^2`` (and
   ``Phi y / z_i^2``), z_i the depth of Q in that image from the current solution. With
   ``Phi^T b_x = y`` the linear residual of eq. (9) is ``z`` times the pixel error, so these
   weights make Psi the Fisher information of b_x (up to sigma^2 and a constant) and
   ``Psi^-1 int(Phi y)`` the Gauss-Newton step of the maximum-likelihood estimate from all
   images so far (:mod:`clhbvs_ros.core.cramer_rao`). The window's samples are re-weighted
   at T_e with the least-squares solution of the frozen Psi_e; the weights are scaled so
   that their mean over that window is 1 (Psi keeps the paper's units for rho).

Stability (docs/design.md, "Learning that stays learned"): with exact data
``int(Phi y) = Psi b_x`` for any positive weights, so ``xi = Psi x_tilde``; with w = 0,
``x_tilde_dot = -kappa Gamma Psi_rho^+ Psi x_tilde`` and ``Psi_rho^+ Psi`` is symmetric
positive semi-definite (Lemma 1 holds for any PSD Psi, also a growing one), so
``x_tilde^T Gamma^-1 x_tilde`` never increases after IE, switches included; for 0 < w <= 1
the law is the paper's with ``Gamma' = w Gamma`` and ``kappa' = kappa / w``, so V of (32)
with Gamma' never increases.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np

from .learning import CompositeLearningMemory

LAWS = ("paper", "ie_hold")


@dataclass
class LearningLaw:
    """Which learning law the controller uses.

    Attributes
    ----------
    name : "paper" (eq. 30 as published) or "ie_hold" (see the module doc).
    gradient_weight : w in [0, 1], weight of the gradient term Gamma Y dq once IE is
        reached ("ie_hold" only; 1 gives the paper's gradient term).
    information_memory : "ie_hold" only: keep adding every image to Psi after IE,
        weighted by 1 / z^2 (Fisher information), instead of the paper's frozen Psi_e.
    adaptive_correction : "ie_hold" only: the part ``(1 - w) Gamma Y dq`` that the
        estimate no longer takes drives a correction delta (``delta_dot = Gamma ((1 - w) Y dq
        - kappa Psi_rho^+ Psi delta)``, delta = 0 until IE) that the control law (25) adds
        to x_hat: the torque is then exactly the paper's (same convergence), while x_hat,
        the estimate of Q (depth, Remark 4), stays exact. False: (25) uses x_hat itself.

    """

    name: str = "paper"
    gradient_weight: float = 0.0
    information_memory: bool = True
    adaptive_correction: bool = True

    def __post_init__(self):
        """Check the name and the weight."""
        if self.name not in LAWS:
            raise ValueError(f"learning_law must be one of {', '.join(LAWS)}, got "
                             f"{self.name!r}")
        w = float(self.gradient_weight)
        if not 0.0 <= w <= 1.0:
            raise ValueError(f"gradient_weight must be in [0, 1], got {self.gradient_weight}")
        self.gradient_weight = w
        self.information_memory = bool(self.information_memory)
        self.adaptive_correction = bool(self.adaptive_correction)

    @property
    def is_paper(self):
        """True for the published law (30)."""
        return self.name == "paper"

    def make_memory(self, tau_d, T_e, rho):
        """Return the learning memory this law needs."""
        if self.name == "ie_hold" and self.information_memory:
            return InformationMemory(tau_d, T_e, rho)
        return CompositeLearningMemory(tau_d, T_e, rho)

    def gradient_gain(self, memory):
        """Weight of Gamma Y dq now: 1 until IE is reached, then w ("ie_hold")."""
        if self.name == "paper" or not ie_reached(memory):
            return 1.0
        return self.gradient_weight


def ie_reached(memory):
    """Return True once Psi_e is frozen (29) with lambda_min(Psi_e) >= rho (Definition 1)."""
    flag = getattr(memory, "ie", None)
    if flag is not None:
        return flag
    return bool(memory.frozen and memory.lambda_min >= memory.rho)


class InformationMemory(CompositeLearningMemory):
    """The paper's memory until T_e; after IE, a growing 1/z^2-weighted information matrix.

    ``add`` takes the depth row ``(g, h)`` of each image, with ``z(b_x) = g^T b_x + h``
    (``g = c_R_b^T k_3``, ``h = k_3^T c_t_b``), to weight it. Until IE is reached the
    window keeps sliding as in the paper's memory (the freeze rule).
    """

    uses_depth = True                    # add() takes each image's depth row

    def reset(self):
        """Forget every sample, unfreeze and leave the information mode."""
        super().reset()
        self._window = deque()           # (t, PP, Py, g, h) of the paper's window
        self.ie = False
        self.scale = 1.0                 # normalisation of the 1 / z^2 weights [m^2]

    def add(self, t, Phi, y, weight, depth_row=None):
        """Add one image's (Phi, y); after IE weighted by scale / z^2 and never expired."""
        if not self.frozen:
            super().add(t, Phi, y, weight)          # (may freeze first, then ignores it)
            if not self.frozen:
                if depth_row is not None:
                    self._window.append((t, (Phi @ Phi.T) * weight, (Phi @ y) * weight,
                                         np.asarray(depth_row[0], float),
                                         float(depth_row[1])))
                    while self._window and self._window[0][0] <= t - self.tau_d:
                        self._window.popleft()
                return
        if not self.ie or depth_row is None:
            return
        z = float(depth_row[0] @ self.solution + depth_row[1])
        if not z > 0.0:
            return                       # the current solution puts Q behind the camera
        s = weight * self.scale / (z * z)
        self._Psi += (Phi @ Phi.T) * s
        self._Phi_y += (Phi @ y) * s
        self._set_inverse()

    def update_time(self, t):
        """As the paper's memory; at the freeze, start the information mode if IE holds."""
        was = self.frozen
        froze = super().update_time(t)
        if self.frozen and not was:
            self._start_information()
        return froze

    def _start_information(self):
        # the memory freezes only with IE (lambda_min >= rho, CompositeLearningMemory)
        x = np.linalg.solve(self._Psi, self._Phi_y)
        inside = {s[0] for s in self._samples}      # the samples of the frozen Psi_e
        kept = [s for s in self._window if s[0] in inside]
        z = np.array([g @ x + h for _, _, _, g, h in kept])
        self._window.clear()
        self.ie = True
        if len(kept) == 0 or not np.all(z > 0.0):
            return                       # no depth rows: keep the unweighted Psi_e
        inv_z2 = 1.0 / z ** 2
        self.scale = 1.0 / float(inv_z2.mean())
        w = self.scale * inv_z2
        self._Psi = sum((wi * s[1] for wi, s in zip(w, kept)), np.zeros((3, 3)))
        self._Phi_y = sum((wi * s[2] for wi, s in zip(w, kept)), np.zeros(3))
        self._set_inverse()

    @property
    def solution(self):
        """``Psi_rho^+ int(Phi y)``: the least-squares b_x of the memory (when IE holds)."""
        return self.inv_Psi_Phi_y

    def state(self):
        """As the paper's memory, plus the information mode and its weight scale."""
        s = super().state()
        s.update({"information": bool(self.ie), "scale": float(self.scale)})
        return s

    def load_state(self, state):
        """Restore :meth:`state`; a saved information memory keeps growing."""
        super().load_state(state)
        self._window = deque()
        self.ie = bool(state.get("information", False)) and self.frozen
        self.scale = float(state.get("scale", 1.0))
