"""The sweep's calibration_error axis: only the controller's belief is perturbed."""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import PAPER_SCENARIO, ROOT


def test_perturbation_changes_the_belief_and_keeps_the_truth(paper):
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    from clhbvs_ros.study.worker import perturb_calibration
    assert perturb_calibration(paper, "none") is paper
    wrong = perturb_calibration(paper, "rotation_deg=2,translation_mm=20,K_pct=5")
    angle = np.degrees(np.arccos((np.trace(wrong.e_R_c.T @ paper.e_R_c) - 1.0) / 2.0))
    assert abs(angle - 2.0) < 1e-6
    assert abs(np.linalg.norm(wrong.e_t_c - paper.e_t_c) - 0.020) < 1e-12
    assert np.allclose(wrong.K[:2, :2], 1.05 * paper.K[:2, :2]) and \
        np.allclose(wrong.K[:2, 2], paper.K[:2, 2])
    for a, b in ((wrong.true_e_R_c, paper.e_R_c), (wrong.true_e_t_c, paper.e_t_c),
                 (wrong.true_K, paper.K)):
        assert np.array_equal(a, b)
    # the plant images with the truth: the taught reference images are the true camera's
    right, bad = OfflineSimulation(paper), OfflineSimulation(wrong)
    for name in paper.references:
        assert np.allclose(right.references[name].p_r, bad.references[name].p_r, atol=1e-9)
    assert np.array_equal(bad.controller.K, wrong.K)      # the controller's belief


def test_a_wrong_hand_eye_biases_the_learned_depth(paper):
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    from clhbvs_ros.study.worker import perturb_calibration
    errs = []
    for level in ("none", "rotation_deg=5"):
        res = OfflineSimulation(perturb_calibration(paper, level), "cl").run(6.0)
        S = res.series
        errs.append(abs(S["z"][-1] - S["z_hat"][-1]))
    assert errs[1] > 10 * errs[0] and errs[1] > 0.005, errs


@pytest.mark.parametrize("level, message", [
    ("rotation=2", "study.grid.calibration_error[1]: expected 'none' or KIND=VALUE"),
    ("K_pct=-100", "K_pct must be > -100"),
    ("translation_mm=lots", "study.grid.calibration_error[1]: expected a number"),
])
def test_the_sweep_refuses_bad_levels_in_one_line(tmp_path, level, message):
    study = tmp_path / "s.yaml"
    study.write_text(yaml.safe_dump({"study": {
        "samples": 1, "duration_s": 0.3, "scenario": PAPER_SCENARIO,
        "grid": {"controller": ["cl"], "calibration_error": ["none", level]}}}))
    r = subprocess.run([sys.executable, "-m", "clhbvs_ros.sweep", "--study", str(study),
                        "--out", str(tmp_path / "o"), "--workers", "1", "--quiet"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, \
        r.stderr
    assert not os.path.exists(tmp_path / "o" / "results.csv")


def test_the_sweep_runs_the_axis_and_plots_it(tmp_path):
    """The study's runs (run_one, as on a worker) carry the level; sensitivity.png is drawn."""
    from clhbvs_ros.study.plots import write_sensitivity_plot
    from clhbvs_ros.study.sampling import draw_sample, expand
    from clhbvs_ros.study.spec import parse_study, Study
    from clhbvs_ros.study.worker import run_one
    study = parse_study({"study": {
        "samples": 1, "duration_s": 0.3, "scenario": PAPER_SCENARIO,
        "grid": {"controller": ["cl", "2.5d"],
                 "calibration_error": ["none", "rotation_deg=2", "K_pct=5"]}}})
    assert isinstance(study, Study) and len(study.combos) == 6
    assert draw_sample(study, 0)["dq0"] == [0.0] * 7
    rows = [run_one(spec, study.scenario_text, study.scenario_dir, study.duration, study.fixed)
            for spec in expand(study)]
    assert [r["calibration_error"] for r in rows] == ["none", "rotation_deg=2", "K_pct=5"] * 2
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    depth = {r["calibration_error"]: r["final_depth_err_mm"] for r in rows
             if r["controller"] == "cl"}
    assert len(set(depth.values())) == 3                  # each level changes the run
    as_csv = [{k: str(v).lower() if isinstance(v, bool) else str(v) for k, v in r.items()}
              for r in rows]
    write_sensitivity_plot(study, as_csv, str(tmp_path))
    assert 5000 < os.path.getsize(tmp_path / "sensitivity.png") <= 200_000
