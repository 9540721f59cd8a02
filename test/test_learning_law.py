"""Learning-law variant "ie_hold" (core/learning_law.py) and the Cramer-Rao bound."""

import numpy as np
import pytest

from clhbvs_ros.core.cramer_rao import CramerRaoBound
from clhbvs_ros.core.geometry import learning_regressor, project, rotation_from_axis_angle
from clhbvs_ros.core.learning_law import ie_reached, InformationMemory, LearningLaw
from clhbvs_ros.core.offline_sim import OfflineSimulation
from clhbvs_ros.core.scenario import load_scenario
from clhbvs_ros.lib.paths import config_path

K = np.array([[612.0, 0.0, 322.0], [0.0, 612.0, 234.0], [0.0, 0.0, 1.0]])
X = np.array([0.53, -0.11, 0.043])


def poses(n, seed=0):
    """Cameras looking at X from about 0.45 m, spread over +-0.25 rad."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c_R_b = rotation_from_axis_angle(np.array([np.pi, 0.0, 0.0]) + rng.normal(0, 0.25, 3))
        c_t_b = np.array([0.0, 0.0, 0.45]) + rng.normal(0, 0.05, 3) - c_R_b @ X
        out.append((c_R_b, c_t_b))
    return out


def test_law_checks_its_arguments():
    with pytest.raises(ValueError, match="learning_law"):
        LearningLaw("fast")
    with pytest.raises(ValueError, match="gradient_weight"):
        LearningLaw("ie_hold", gradient_weight=1.5)


def test_cramer_rao_jacobian_is_the_projection_derivative():
    crb = CramerRaoBound(K, X, 0.5)
    for c_R_b, c_t_b in poses(5):
        before = crb.fisher.copy()
        crb.add(c_R_b, c_t_b)
        J = np.empty((2, 3))
        for j in range(3):
            d = np.zeros(3)
            d[j] = 1e-6
            J[:, j] = (project(K, c_R_b @ (X + d) + c_t_b)
                       - project(K, c_R_b @ (X - d) + c_t_b)) / 2e-6
        assert np.allclose(crb.fisher - before, J.T @ J / 0.25, rtol=1e-5)
    assert crb.images == 5
    assert np.isfinite(crb.depth_std(poses(1)[0][0]))


def test_information_memory_is_the_fisher_information_and_solves_exactly():
    """After IE the memory adds Phi Phi^T / z^2: proportional to the Fisher information."""
    mem = InformationMemory(tau_d=1.0, T_e=1.0, rho=1.0)
    crb = CramerRaoBound(K, X, 1.0)
    P = poses(400)
    for k, (c_R_b, c_t_b) in enumerate(P):
        t = k * 0.01
        mem.update_time(t)
        p = np.append(project(K, c_R_b @ X + c_t_b), 1.0)
        Phi, y = learning_regressor(K, p, c_R_b, c_t_b)
        mem.add(t, Phi, y, 0.01, (c_R_b.T @ K[2], float(K[2] @ c_t_b)))
        if k == 100:
            assert mem.ie and ie_reached(mem)
            Psi_ie = mem.Psi_e.copy()
        if k > 100:
            crb.add(c_R_b, c_t_b)
    assert np.allclose(mem.solution, X, atol=1e-10)                 # exact data: xi = Psi x~
    # per image Phi Phi^T / z^2 = J^T J (rows 1-2 of K_c, the third row is 0)
    assert np.allclose(mem.Psi_e - Psi_ie, 0.01 * mem.scale * crb.fisher, rtol=1e-9)


def test_memory_without_ie_keeps_collecting():
    """Without IE at T_e the memory is not frozen (no IE): it keeps sliding."""
    mem = InformationMemory(tau_d=1.0, T_e=0.5, rho=1e12)         # rho never reached
    c_R_b, c_t_b = poses(1)[0]
    p = np.append(project(K, c_R_b @ X + c_t_b), 1.0)
    Phi, y = learning_regressor(K, p, c_R_b, c_t_b)
    for k in range(150):
        mem.update_time(k * 0.01)
        mem.add(k * 0.01, Phi, y, 0.01, (c_R_b.T @ K[2], float(K[2] @ c_t_b)))
    assert not mem.frozen and mem.ie_missed and not mem.ie and not ie_reached(mem)
    assert np.allclose(mem.Psi_e, 100 * 0.01 * Phi @ Phi.T)         # the last tau_d = 1 s


@pytest.fixture(scope="module")
def paper_runs():
    """Paper scenario, ideal features at 30 Hz, 31 s: one switch (at 25 s)."""
    sc = load_scenario(config_path("scenarios", "paper.yaml"))
    laws = {"paper": None, "hold": LearningLaw("ie_hold"),
            "hold_own": LearningLaw("ie_hold", adaptive_correction=False)}
    return {n: OfflineSimulation(sc, "cl", learning_law=law).run(31.0)
            for n, law in laws.items()}


def test_ie_hold_keeps_the_estimate_exact_across_a_switch(paper_runs):
    paper, hold = paper_runs["paper"], paper_runs["hold"]
    seg1 = paper.t >= 25.0
    assert paper.metrics["ie_reached_s"] == hold.metrics["ie_reached_s"] == 5.0
    assert paper.series["x_err"][seg1].max() > 0.1              # the paper's law: thrown off
    assert hold.series["x_err"][seg1].max() < 1e-6              # ie_hold: stays learned
    assert max(s["x_err_max_after_ie"] for s in hold.metrics["segments"]) < 1e-3
    # with the adaptive correction the torque is the paper's: same convergence
    assert np.abs(hold.series["tau"] - paper.series["tau"]).max() < 1e-6
    assert [s["converged_s"] for s in hold.metrics["segments"]] == \
        [s["converged_s"] for s in paper.metrics["segments"]]


def test_ie_hold_without_correction_never_lets_x_tilde_grow(paper_runs):
    """Stability argument: with w = 0, x~^T Gamma^-1 x~ never increases after IE."""
    r = paper_runs["hold_own"]
    after = r.t >= r.metrics["ie_reached_s"] + 0.02
    e = r.series["x_err"][after]
    assert np.all(np.diff(e) <= 1e-12 + 1e-9 * e[:-1])
    assert e[-1] < 1e-9
