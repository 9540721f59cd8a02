"""Composite learning memory of CL-HBVS (eqs. 28, 29 and 31).

``Psi_o(t) = int_{t - tau_d}^{t} Phi Phi^T`` and ``int Phi y`` over a sliding window,
kept as running sums over stored samples (O(1) per sample, amortised), frozen at
``t = t_start + T_e`` into ``Psi_e`` (eq. 29), ``t_start`` being the start of servoing
(:meth:`CompositeLearningMemory.start`; 0 unless set). The freeze needs interval excitation
(IE, ``lambda_min(Psi_o) >= rho``): if the window is not exciting at that time the memory keeps
sliding and freezes at the first later time it is (``ie_missed`` tells), so that a late or
weak start never freezes an empty memory. ``Psi_rho^+`` is the regularised inverse of
``Psi_e`` by eigen-decomposition (eq. 31). The prediction error is
``xi = Psi_e b_x_hat - int Phi y`` (eq. 28; ``Psi_e b_x = int Phi y`` by eq. 9).

Samples are weighted by the time they stand for: with a camera at rate f, every image
contributes ``Phi Phi^T / f`` (the sample-and-hold integral), and each image's Phi and y
must use the robot kinematics at that image's capture time.
"""

from collections import deque

import numpy as np


class CompositeLearningMemory:
    """Sliding-window excitation memory with freezing and regularised inversion.

    Parameters
    ----------
    tau_d : window length [s] (> 0).
    T_e : freezing time [s] after :meth:`start` (eq. 29); ``inf`` never freezes (pure
        sliding window).
    rho : regularisation threshold of eq. (31) (> 0), in the units of Psi.
    recompute_every : number of expired samples after which the running sums are
        recomputed from the stored samples (bounds round-off drift).

    """

    def __init__(self, tau_d, T_e, rho, recompute_every=1000):
        if not tau_d > 0.0:
            raise ValueError(f"tau_d must be > 0, got {tau_d}")
        if not rho > 0.0:
            raise ValueError(f"rho must be > 0, got {rho}")
        self.tau_d = float(tau_d)
        self.T_e = float(T_e)
        self.rho = float(rho)
        self._recompute_every = int(recompute_every)
        self.reset()

    def reset(self):
        """Forget every sample and unfreeze."""
        self._samples = deque()
        self._Psi = np.zeros((3, 3))
        self._Phi_y = np.zeros(3)
        self._expired = 0
        self.frozen = False
        self.t_start = 0.0
        self.t_freeze = self.T_e
        self.ie_missed = False          # T_e passed without IE: still collecting
        self.frozen_at = None
        self._set_inverse()

    def start(self, t):
        """Count T_e from t [s] (the first servoing tick); no-op once frozen."""
        if not self.frozen:
            self.t_start = float(t)
            self.t_freeze = self.t_start + self.T_e

    # -- data --------------------------------------------------------------------
    def add(self, t, Phi, y, weight):
        """Add one sample (Phi, y) captured at time t [s] that stands for ``weight`` s.

        Ignored once frozen (Psi_e no longer changes, eq. 29); a sample captured after the
        freezing time freezes the memory first (if IE holds), so it never enters Psi_e.
        """
        if self.frozen:
            return
        if t > self.t_freeze:
            self.update_time(t)
            if self.frozen:
                return
        PP = (Phi @ Phi.T) * weight
        Py = (Phi @ y) * weight
        self._samples.append((t, PP, Py))
        self._Psi += PP
        self._Phi_y += Py
        self._expire(t)
        self._set_inverse()

    def update_time(self, t):
        """Advance the clock to t [s]: expire old samples, freeze at t_freeze if IE holds.

        Returns True when this call froze the memory.
        """
        if self.frozen:
            return False
        if t >= self.t_freeze:
            if not self.ie_missed:
                self._expire(self.t_freeze)
                self._set_inverse()
                if self.eigenvalues[0] >= self.rho:
                    self.frozen = True
                    self.frozen_at = self.t_freeze
                    return True
                self.ie_missed = True     # not exciting: keep the window sliding
            if self._expire(t):
                self._set_inverse()
            if self.eigenvalues[0] >= self.rho:
                self.frozen = True
                self.frozen_at = float(t)
                return True
            return False
        if self._expire(t):
            self._set_inverse()
        return False

    def _expire(self, t):
        removed = False
        start = t - self.tau_d
        while self._samples and self._samples[0][0] <= start:
            _, PP, Py = self._samples.popleft()
            self._Psi -= PP
            self._Phi_y -= Py
            self._expired += 1
            removed = True
        if self._expired >= self._recompute_every:
            self._Psi = sum((s[1] for s in self._samples), np.zeros((3, 3)))
            self._Phi_y = sum((s[2] for s in self._samples), np.zeros(3))
            self._expired = 0
        return removed

    def _set_inverse(self):
        # eq. (31): Psi_rho^+ = U diag(1 / max(lambda_i, rho)) U^T
        lam, U = np.linalg.eigh(0.5 * (self._Psi + self._Psi.T))
        self.eigenvalues = lam
        self.Psi_rho_inv = (U / np.maximum(lam, self.rho)) @ U.T
        # Psi_rho^+ xi = inv_Psi_Psi x_hat - inv_Psi_Phi_y (one product per tick)
        self.inv_Psi_Psi = self.Psi_rho_inv @ self._Psi
        self.inv_Psi_Phi_y = self.Psi_rho_inv @ self._Phi_y

    # -- outputs -----------------------------------------------------------------
    @property
    def Psi_e(self):
        """Return the excitation matrix of eq. (29): windowed Psi_o, or frozen at T_e."""
        return self._Psi

    @property
    def Phi_y(self):
        """Integral of Phi y over the same window (equals Psi_e b_x for exact data)."""
        return self._Phi_y

    @property
    def lambda_min(self):
        """Smallest eigenvalue of Psi_e."""
        return float(self.eigenvalues[0])

    def prediction_error(self, x_hat):
        """Generalised prediction error xi = Psi_e x_hat - Psi_e b_x (eq. 28)."""
        return self._Psi @ x_hat - self._Phi_y

    def state(self):
        """Return a dict for persistence: Psi_e, Phi_y, frozen and its rho, tau_d, T_e."""
        return {"Psi_e": self._Psi.tolist(), "Phi_y": self._Phi_y.tolist(),
                "frozen": self.frozen, "rho": self.rho, "tau_d": self.tau_d, "T_e": self.T_e}

    def load_state(self, state):
        """Restore a frozen memory saved with :meth:`state` (raises ValueError if invalid).

        Only a frozen memory is restored: its sums have no samples that could expire.
        """
        if not isinstance(state, dict):
            raise ValueError(f"memory = {state!r}: expected a mapping")
        if state.get("frozen") is not True:
            raise ValueError(f"memory frozen = {state.get('frozen')!r}: only a frozen memory "
                             f"can be restored")
        Psi = np.asarray(state["Psi_e"], dtype=float).reshape(3, 3)
        Phi_y = np.asarray(state["Phi_y"], dtype=float).reshape(3)
        if not (np.all(np.isfinite(Psi)) and np.all(np.isfinite(Phi_y))):
            raise ValueError("saved learning memory contains NaN or inf")
        scale = max(1.0, float(np.abs(Psi).max()))
        if np.abs(Psi - Psi.T).max() > 1e-9 * scale:
            raise ValueError(f"Psi_e = {Psi.tolist()} is not symmetric")
        if np.linalg.eigvalsh(Psi)[0] < -1e-9 * scale:
            raise ValueError(f"Psi_e = {Psi.tolist()} is not positive semi-definite")
        for name in ("rho", "tau_d", "T_e"):      # the memory is frozen under these
            mine = getattr(self, name)
            saved = state.get(name)
            if saved is None:
                raise ValueError(f"memory has no {name}: it cannot be checked against this "
                                 f"controller's {name} = {mine:g}; not loaded")
            if not (isinstance(saved, (int, float)) and not isinstance(saved, bool) and
                    (float(saved) == mine or
                     abs(float(saved) - mine) <= 1e-9 * max(abs(mine), abs(saved)))):
                raise ValueError(f"memory {name} = {saved!r}: it was frozen under {name} = "
                                 f"{saved!r}, this controller has {name} = {mine:g}; not "
                                 f"loaded")
        self._samples = deque()
        self._Psi = 0.5 * (Psi + Psi.T)
        self._Phi_y = Phi_y
        self.frozen = True
        self._set_inverse()
