"""Scenario validation and the simulate CLI: one-line errors, exit code 2, JSON output."""

import copy
import json
import os
import subprocess
import sys

import pytest
import yaml

from conftest import PAPER_SCENARIO, ROOT
from clhbvs_ros.core.scenario import parse_scenario, ScenarioError


def paper_dict():
    with open(PAPER_SCENARIO) as f:
        return yaml.safe_load(f)


def mutate(path, value):
    d = copy.deepcopy(paper_dict())
    node = d["scenario"]
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return d


BAD = [
    ("robot.q0", [0.1, 0.2, 0.3], "robot.q0"),
    ("controller.K_p", [2.6e-4, -1.0, 60], "controller.K_p"),
    ("controller.rho", 0.0, "controller.rho"),
    ("camera.flange_T_camera.R", [[1, 0, 0], [0, 1, 0.2], [0, 0, 1]], "flange_T_camera.R"),
    ("tag.corners_world", [[0.5, -0.1, 0.04], [0.6, 0.0, 0.04], [0.5, 0.05, 0.04],
                           [0.44, -0.03, 0.09]], "coplanar"),
    ("schedule.sequence", ["pose1", "pose9"], "pose9"),
]


@pytest.mark.parametrize("path, value, needle", BAD)
def test_bad_scenario_field_is_named(path, value, needle):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(mutate(path, value))
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg


def run_cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-m", "clhbvs_ros.simulate", *args],
                          capture_output=True, text=True, env=env, cwd=cwd or ROOT,
                          timeout=300)


@pytest.mark.parametrize("path, value, needle", BAD[:4])
def test_cli_bad_scenario_exits_2_with_one_line(tmp_path, path, value, needle):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(mutate(path, value)))
    r = run_cli("--scenario", str(f), "--metrics", str(tmp_path / "m.json"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


@pytest.mark.parametrize("args, needle", [
    (["--controller", "pbvs"], "pbvs"),
    (["--duration", "abc"], "--duration"),
    (["--pixel-noise", "-1"], "--pixel-noise"),
])
def test_cli_bad_arguments_exit_2(tmp_path, args, needle):
    r = run_cli(*args, "--metrics", str(tmp_path / "m.json"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]


def test_cli_unreadable_scenario(tmp_path):
    r = run_cli("--scenario", str(tmp_path / "missing.yaml"), "--metrics",
                str(tmp_path / "m.json"))
    assert r.returncode == 2 and "cannot read" in r.stderr


def test_cli_both_writes_metrics_and_plot(tmp_path):
    out, png = tmp_path / "m.json", tmp_path / "fig5.png"
    r = run_cli("--controller", "both", "--duration", "3", "--metrics", str(out),
                "--plot", str(png))
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    assert set(m) == {"cl", "ad"}
    for name, kappa in (("cl", 15.0), ("ad", 0.0)):
        run = m[name]
        assert run["controller"] == name and run["kappa"] == kappa
        for key in ("x_err_below_1cm_s", "x_err_below_3mm_s", "samples",
                    "lyapunov_max_rel_increase", "wall_time_s", "sim_time_s"):
            assert key in run
        assert len(run["max_abs_tau"]) == 7 and len(run["max_abs_tau_rate"]) == 7
        assert run["sim_time_s"] == pytest.approx(3.0)
    assert m["cl"]["x_err_below_1cm_s"] is not None and m["cl"]["x_err_below_1cm_s"] < 2.0
    assert png.stat().st_size > 20000
    assert "100%" in r.stderr                 # the progress bar reached the end
