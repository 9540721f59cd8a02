"""Composite learning memory (eqs. 28, 29, 31) and Lemma 1."""

import numpy as np

from clhbvs_ros.core.learning import CompositeLearningMemory


def samples(n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.array([0.5, -0.1, 0.04])
    out = []
    for _ in range(n):
        Phi = rng.normal(size=(3, 3))
        out.append((Phi, Phi.T @ x))
    return out, x


def test_sliding_window_matches_brute_force_and_freezes_at_T_e():
    data, x = samples(3000)
    dt = 0.01
    mem = CompositeLearningMemory(tau_d=5.0, T_e=25.0, rho=1.0, recompute_every=97)
    for k, (Phi, y) in enumerate(data):
        t = k * dt
        mem.update_time(t)
        mem.add(t, Phi, y, dt)
        if t < 25.0 and k % 250 == 0:
            inside = [(P, yy) for j, (P, yy) in enumerate(data[:k + 1]) if j * dt > t - 5.0]
            Psi = sum(P @ P.T for P, _ in inside) * dt
            Py = sum(P @ yy for P, yy in inside) * dt
            assert np.allclose(mem.Psi_e, Psi, rtol=1e-10, atol=1e-10)
            assert np.allclose(mem.Phi_y, Py, rtol=1e-10, atol=1e-10)
    assert mem.frozen
    frozen = mem.Psi_e.copy()
    mem.add(40.0, data[0][0] * 100, data[0][1], 1.0)      # ignored once frozen
    assert np.array_equal(mem.Psi_e, frozen)
    # exact data: the prediction error vanishes at the true parameter only (eq. 28)
    assert np.allclose(mem.prediction_error(x), 0.0, atol=1e-9)
    assert np.linalg.norm(mem.prediction_error(x + 0.01)) > 1e-3


def test_regularised_inverse_lemma_1():
    mem = CompositeLearningMemory(tau_d=1.0, T_e=10.0, rho=2.0)
    U, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    for lam in ([5.0, 3.0, 2.5], [5.0, 0.5, 0.0], [0.0, 0.0, 0.0]):
        mem.reset()
        Psi = U @ np.diag(lam) @ U.T
        # one sample whose Phi Phi^T is Psi
        w, V = np.linalg.eigh(Psi)
        Phi = V @ np.diag(np.sqrt(np.maximum(w, 0.0)))
        mem.add(0.0, Phi, np.zeros(3), 1.0)
        P = mem.Psi_rho_inv @ mem.Psi_e
        ev = np.linalg.eigvalsh(0.5 * (P + P.T))
        assert np.all(ev >= -1e-12) and np.all(ev <= 1 + 1e-12)        # 0 <= P <= I
        assert np.all(np.linalg.eigvalsh(mem.Psi_rho_inv) > 0)          # positive definite
        if min(lam) >= 2.0:
            assert np.allclose(P, np.eye(3), atol=1e-12)
        if max(lam) == 0.0:
            assert np.allclose(P, 0.0)
        assert np.allclose(mem.inv_Psi_Psi, P)


def test_freeze_needs_interval_excitation():
    """At T_e a window without IE (lambda_min < rho) is not frozen; the memory keeps
    sliding and freezes at the first time it is exciting."""
    mem = CompositeLearningMemory(tau_d=1.0, T_e=2.0, rho=1.0)
    flat = np.diag([10.0, 10.0, 0.0])                  # rank 2: one direction never seen
    for k in range(300):
        t = 0.01 * k
        mem.update_time(t)
        mem.add(t, flat, np.zeros(3), 0.01)
    assert not mem.frozen and mem.ie_missed and mem.lambda_min < 1.0
    full = np.eye(3) * 10.0
    for k in range(300, 500):
        t = 0.01 * k
        mem.update_time(t)
        mem.add(t, full, np.zeros(3), 0.01)
    assert mem.frozen and mem.lambda_min >= 1.0 and 3.0 < mem.frozen_at < 5.0


def test_no_sample_after_the_freezing_time_enters_psi_e():
    """A sample captured after T_e (no tick in between, e.g. a hold) freezes first."""
    mem = CompositeLearningMemory(tau_d=5.0, T_e=1.0, rho=1.0)
    for k in range(100):
        mem.add(0.01 * k, np.eye(3) * 10.0, np.ones(3), 0.01)
    Psi = mem.Psi_e.copy()
    mem.add(1.5, np.eye(3) * 1e3, np.ones(3), 1.0)
    assert mem.frozen and np.array_equal(mem.Psi_e, Psi)
