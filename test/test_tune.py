"""Gain tuning (python -m clhbvs_ros.tune): a short study writes gains.yaml and report.md,
--resume continues the same study (an interrupted trial is re-run, no finished one lost),
the constraints reject an infeasible trial, a hand-eye error moves the camera and not the
controller, bad input is a one-line error, configure takes the gains file."""

import json
import os
import subprocess
import sys

import pytest
import yaml

from conftest import PAPER_SCENARIO, ROOT

# 2 perturbed-plant runs per trial are too many for a unit test: one plant, 0.6 s schedules
SHORT = ["--scenario", PAPER_SCENARIO, "--plants", "1", "--duration", "0.6", "--segment-s",
         "0.3", "--workers", "1", "--seed", "3", "--quiet"]


def tune(*args):
    return subprocess.run([sys.executable, "-m", "clhbvs_ros.tune", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=400,
                          env=dict(os.environ, PYTHONPATH=ROOT))


def trials(out):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    storage = JournalStorage(JournalFileBackend(os.path.join(out, "study.journal")))
    return optuna.load_study(study_name="clhbvs_tune", storage=storage).get_trials()


def test_short_study_writes_outputs_and_resumes(tmp_path):
    out = str(tmp_path / "study")
    r = tune(*SHORT, "--trials", "2", "--out", out)
    assert r.returncode == 0, r.stderr
    for name in ("gains.yaml", "report.md", "convergence.png", "runs.jsonl"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    with open(os.path.join(out, "gains.yaml")) as f:
        gains = yaml.safe_load(f)["controller_node"]["ros__parameters"]
    assert len(gains["K_d"]) == 7 and len(gains["K_p"]) == 3 and gains["kappa"] > 0
    report = open(os.path.join(out, "report.md")).read()
    assert "scenario's gains" in report and "| 1 | pose1 |" in report
    first = [t for t in trials(out) if t.state.name == "COMPLETE"]
    assert len(first) == 2
    assert first[0].user_attrs.get("baseline") and first[0].params["K_p_uv_scale"] == 1.0

    # an interrupted invocation: a trial asked (RUNNING) and never told
    from clhbvs_ros.tuning import search
    from clhbvs_ros.tuning.objective import SPACE
    study = search.open_study(out, 3, True, json.load(open(os.path.join(out, "tune.json"))))
    lost = study.ask({k: search._distribution(search.quiet_optuna(), k) for k in SPACE})
    lost_params = dict(lost.params)
    assert trials(out)[-1].state.name == "RUNNING"

    # without --resume the directory is refused; with it the study goes on
    r = tune(*SHORT, "--trials", "3", "--out", out)
    assert r.returncode == 2 and "--resume" in r.stderr and r.stderr.count("\n") == 1
    r = tune(*SHORT, "--trials", "3", "--out", out, "--resume")
    assert r.returncode == 0, r.stderr
    after = trials(out)
    # the two finished trials are kept as they were, the interrupted one re-run
    assert [t.params for t in after[:2]] == [t.params for t in first]
    assert [t.value for t in after[:2]] == [t.value for t in first]
    assert after[2].state.name == "FAIL"
    complete = [t for t in after if t.state.name == "COMPLETE"]
    assert len(complete) == 3 and complete[2].params == lost_params
    # another study's settings in the same directory are refused
    other_seed = ["4" if a == "3" else a for a in SHORT]
    r = tune(*other_seed, "--trials", "5", "--out", out, "--resume")
    assert r.returncode == 2 and "different study" in r.stderr


def test_constraints_reject_an_infeasible_trial():
    """A run over the torque-peak bound (or out of view, or failed) is infeasible; the same
    run within generous bounds is feasible."""
    from clhbvs_ros.tuning.objective import BASELINE, Limits, run_spec, score
    from clhbvs_ros.tuning.search import best_feasible
    task = {"key": "k", "scenario_text": open(PAPER_SCENARIO).read(),
            "scenario_dir": os.path.dirname(PAPER_SCENARIO), "params": BASELINE,
            "plant": "ideal", "perturbation": 0, "seed": 1, "duration": 0.4, "segment_s": None}
    run = run_spec(task)
    assert run["status"] == "ok", run
    assert 0.0 < run["tau_peak_fraction"] <= 1.0
    loose = Limits(view_margin_px=0, max_saturation=1.0, tau_peak=1.0, depth_goal_mm=1e6,
                   pixel_goal_px=1e6)
    _, ok = score([run], loose)
    assert all(v <= 0 for v in ok.values()), ok
    tight = Limits(view_margin_px=0, max_saturation=1.0, tau_peak=0.5 * run["tau_peak_fraction"],
                   depth_goal_mm=1e6, pixel_goal_px=1e6)
    _, bad = score([run], tight)
    assert bad["tau_peak"] > 0 and all(v <= 0 for k, v in bad.items() if k != "tau_peak")
    out_of_view = Limits(view_margin_px=1e4, max_saturation=1.0, tau_peak=1.0,
                         depth_goal_mm=1e6, pixel_goal_px=1e6)
    assert score([run], out_of_view)[1]["view_margin"] > 0
    assert all(v > 0 for v in score([{"status": "error"}], loose)[1].values())

    class Trial:                                   # what best_feasible reads of a trial
        def __init__(self, number, value, violations):
            self.number, self.value = number, value
            self.user_attrs = {"constraints": violations}

    class Study:
        def get_trials(self, deepcopy, states):
            return [Trial(0, 1.0, [0.5] + [0.0] * 5), Trial(1, 2.0, [0.0] * 6)]
    assert best_feasible(Study()).number == 1      # the faster trial is infeasible


def test_a_trial_stops_when_its_runs_so_far_cannot_win():
    """The objective and constraints are worst cases over the plants, so a trial's finished
    runs bound them from below: it stops once one run is infeasible or its worst time so far
    is no better than the best feasible trial's; it goes on while it could still win."""
    from clhbvs_ros.tuning.objective import Limits, stop_early
    loose = Limits(view_margin_px=0, max_saturation=1.0, tau_peak=1.0, depth_goal_mm=1e6,
                   pixel_goal_px=1e6)

    def run(score_s, tau_peak=0.1):
        seg = {"score_s": score_s, "min_view_margin_px": 50.0, "end_depth_err_mm": 0.1,
               "end_pixel_err_px": 0.1}
        return {"status": "ok", "segments": [seg], "joint_limit_dist_rad": 0.5,
                "saturated_fraction": 0.0, "tau_peak_fraction": tau_peak}
    assert stop_early([run(3.0)], loose, None) is None            # nothing to beat yet
    assert stop_early([run(3.0)], loose, 4.0) is None             # could still win
    assert stop_early([run(3.0), run(4.5)], loose, 4.0) == "dominated"
    assert stop_early([run(4.0)], loose, 4.0) == "dominated"      # a tie cannot win either
    assert stop_early([run(1.0, tau_peak=2.0)], loose, None) == "infeasible"
    assert stop_early([{"status": "error"}], loose, 9.0) == "infeasible"


def test_a_trial_stopped_early_is_never_the_best():
    """A stopped trial's value is a lower bound over the plants it ran: it is not chosen as
    the best (a tie with the best, or a lower partial value), nor as the least violating
    one while a complete trial exists."""
    from clhbvs_ros.tuning.search import best_feasible, least_violation

    class Trial:
        def __init__(self, number, value, violations, complete=True):
            self.number, self.value = number, value
            self.user_attrs = {"constraints": violations, "complete_runs": complete}

    class Study:
        def __init__(self, trials):
            self.trials = trials

        def get_trials(self, deepcopy, states):
            return self.trials
    ok = [0.0] * 6
    assert best_feasible(Study([Trial(0, 4.0, ok, complete=False),
                                Trial(1, 4.0, ok)])).number == 1
    assert best_feasible(Study([Trial(0, 1.0, ok, complete=False)])) is None
    bad = [0.5] + [0.0] * 5
    assert least_violation(Study([Trial(0, 1.0, [0.1] + [0.0] * 5, complete=False),
                                  Trial(1, 2.0, bad)])).number == 1
    assert least_violation(Study([Trial(0, 1.0, bad, complete=False)])).number == 0


def test_hand_eye_error_moves_the_camera_not_the_controller(paper):
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    exact = OfflineSimulation(paper, "cl")
    moved = OfflineSimulation(paper, "cl", hand_eye_error=([0.0087, 0, 0], [0.001, 0, 0]))
    assert moved.mount.e_t_c.tolist() == exact.mount.e_t_c.tolist()
    assert abs(moved.mount_true.e_t_c[0] - exact.mount.e_t_c[0] - 0.001) < 1e-12
    # the taught reference images come from the true camera
    ref_exact, ref_moved = exact.references["pose1"], moved.references["pose1"]
    assert 1.0 < abs(ref_moved.p_r - ref_exact.p_r).max() < 20.0


def test_bad_input_is_one_line(tmp_path):
    r = tune(*SHORT, "--plants", "99", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "--plants" in r.stderr and r.stderr.count("\n") == 1
    r = tune("--scenario", PAPER_SCENARIO, "--plant", "nope", "--out", str(tmp_path / "y"))
    assert r.returncode == 2 and "nope" in r.stderr and r.stderr.count("\n") == 1
    assert not os.path.exists(tmp_path / "x") and not os.path.exists(tmp_path / "y")


@pytest.mark.parametrize("bad, word", [({"K_x": [1.0]}, "K_x"), ({"kappa": "fast"}, "kappa")])
def test_configure_takes_a_gains_file(tmp_path, bad, word):
    gains = {"K_p": [5e-4, 5e-4, 100.0], "kappa": 20.0, "switch_ramp_s": 0.4}
    path = tmp_path / "gains.yaml"
    path.write_text(yaml.safe_dump({"controller_node": {"ros__parameters": gains}}))

    def configure(gains_file, out):
        return subprocess.run([sys.executable, "-m", "clhbvs_ros.configure", PAPER_SCENARIO,
                               "--references", os.path.join(ROOT, "config"), "--out", out,
                               "--gains", gains_file], cwd=ROOT, capture_output=True,
                              text=True, timeout=60, env=dict(os.environ, PYTHONPATH=ROOT))
    r = configure(str(path), str(tmp_path / "params"))
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "params" / "controller_node.yaml") as f:
        p = yaml.safe_load(f)["controller_node"]["ros__parameters"]
    assert p["K_p"] == gains["K_p"] and p["kappa"] == 20.0 and p["switch_ramp_s"] == 0.4
    assert p["K_omega"] == [25.0, 25.0, 25.0]          # the scenario's, not in the file
    path.write_text(yaml.safe_dump({"controller_node": {"ros__parameters": bad}}))
    r = configure(str(path), str(tmp_path / "params2"))
    assert r.returncode == 2 and word in r.stderr and r.stderr.count("\n") == 1
