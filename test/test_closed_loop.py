"""Offline closed loop on the paper scenario: the claims of Section IV (Fig. 5).

The two ideal runs (CL-HBVS and Ad-HBVS, features every tick) run in parallel worker
processes, once for the whole module, over the first two segments of the paper's schedule
(pose 1, then pose 2: a reference switch at 25 s). Features every tick cost a homography
per 1 ms tick; the whole 100 s schedule: ``python -m clhbvs_ros.simulate --camera-rate 0
--metrics m.json`` (docs/offline_simulator.md).
"""

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from conftest import PAPER_SCENARIO

#: simulated time of the ideal and the noisy runs [s]: two segments, 1 s before each
#: switch is a sample (24 and 49 s)
SECONDS = 50.0


def _run(controller, duration, camera_rate_hz, pixel_noise=0.0, seed=0, record_every=1,
         flip=None):
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    from clhbvs_ros.core.scenario import load_scenario
    sim = OfflineSimulation(load_scenario(PAPER_SCENARIO), controller,
                            camera_rate_hz=camera_rate_hz, pixel_noise=pixel_noise, seed=seed,
                            record_every=record_every)
    if flip:
        setattr(sim.controller, flip, -1.0)
    res = sim.run(duration)
    return res.metrics


@pytest.fixture(scope="module")
def ideal_runs():
    with ProcessPoolExecutor(max_workers=2) as pool:
        cl = pool.submit(_run, "cl", SECONDS, 0.0)
        ad = pool.submit(_run, "ad", SECONDS, 0.0)
        return {"cl": cl.result(), "ad": ad.result()}


def test_lyapunov_is_non_increasing_in_every_segment(ideal_runs):
    """V of eq. (32), sampled every tick, never rises within a constant reference."""
    for name in ("cl", "ad"):
        assert ideal_runs[name]["lyapunov_max_rel_increase"] <= 1e-6, name


@pytest.mark.parametrize("flip, controller, duration", [
    ("translation_sign", "cl", 1.0),     # the e_v term of (25)
    ("rotation_sign", "cl", 1.0),        # the e_omega term of (25)
    ("prediction_sign", "cl", 1.0),      # the kappa term of (30)
    # the Y dq term of (30), alone (kappa = 0): with kappa = 15 the prediction term
    # dominates it and V does not rise in the first seconds (measured).
    ("adaptation_sign", "ad", 0.3),
])
def test_lyapunov_check_detects_a_flipped_sign(flip, controller, duration):
    """Flipping a term of (25) or (30) makes V rise: the check has teeth."""
    m = _run(controller, duration, 0.0, flip=flip)
    assert m["lyapunov_max_rel_increase"] > 1e-3, flip


def test_cl_hbvs_reaches_exact_depth(ideal_runs):
    m = ideal_runs["cl"]
    assert m["x_err_below_1cm_s"] is not None and m["x_err_below_1cm_s"] < 2.0
    assert m["x_err_below_3mm_s"] is not None and m["x_err_below_3mm_s"] < 3.0
    assert [s["t"] for s in m["samples"]] == [24.0, 49.0]
    for s in m["samples"]:
        assert abs(s["z"] - s["z_hat"]) < 1e-5, s
        assert abs(s["u_err"]) < 0.5 and abs(s["v_err"]) < 0.5, s
        assert abs(1.0 - s["alpha"]) < 1e-3, s
        assert s["rot_err"] < 2e-3, s


def test_ad_hbvs_servos_but_does_not_learn_the_point(ideal_runs):
    m = ideal_runs["ad"]
    assert m["kappa"] == 0.0
    for s in m["samples"]:
        assert abs(s["u_err"]) < 0.5 and abs(s["v_err"]) < 0.5, s
        assert abs(1.0 - s["alpha"]) < 1e-3, s
        assert s["rot_err"] < 2e-3, s
    assert m["samples"][-1]["x_err"] > 0.1


def test_cl_hbvs_with_30hz_camera_and_pixel_noise(capsys):
    """The paper's 30 Hz camera with 0.3 px noise, over 8 seeds.

    The estimate freezes with the noisy data of the first T_e = 5 s, so its error depends
    on the seed (docs/offline_simulator.md gives the figures). Checked: the median over
    seeds of the worst |z - z_hat| at 24 and 49 s is below 1 mm and every seed stays below
    2 mm (the paper's experiment: below 4 mm, Table II).
    """
    with ProcessPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(_run, ["cl"] * 8, [SECONDS] * 8, [30.0] * 8, [0.3] * 8,
                             range(8), [10] * 8))
    worst = []
    for m in runs:
        assert len(m["samples"]) == 2
        assert np.all(np.isfinite(m["max_abs_tau"]))
        worst.append(max(abs(s["z"] - s["z_hat"]) for s in m["samples"]))
    with capsys.disabled():
        print("\nworst |z - z_hat| [mm] per seed, 30 Hz + 0.3 px:",
              " ".join(f"{1e3 * w:.2f}" for w in worst))
    assert np.median(worst) < 1e-3
    assert max(worst) < 2e-3
