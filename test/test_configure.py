"""clhbvs_ros.configure: the nodes' parameter files from one scenario file."""

import os
import subprocess
import sys

import pytest
import yaml

from conftest import PAPER_SCENARIO, ROOT

CONFIG = os.path.join(ROOT, "config")


def _params(path, node):
    with open(path) as f:
        return yaml.safe_load(f)[node]["ros__parameters"]


def _configure(*args):
    return subprocess.run([sys.executable, "-m", "clhbvs_ros.configure", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, PYTHONPATH=ROOT))


def test_paper_scenario_gives_the_package_config(tmp_path):
    """The shipped config/*.yaml are what the generator writes for the paper's scenario
    (so demo_sim.sh without --scenario runs exactly what it ran from those files)."""
    r = _configure(PAPER_SCENARIO, "--references", CONFIG, "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    for node, shipped in (("controller_node", "controller_node.yaml"),
                          ("feature_node", "feature_node.yaml"),
                          ("homography_node", "homography_node.yaml"),
                          ("sim_bridge", "sim_bridge.yaml")):
        got = _params(tmp_path / f"{node}.yaml", node)
        want = _params(os.path.join(CONFIG, shipped), node)
        for key in ("reference_files",):          # absolute paths of the same files
            if key in got:
                got[key] = [os.path.basename(f) for f in got[key]]
        if node == "sim_bridge":                  # the same file / rate, spelled explicitly
            assert got.pop("scenario") == os.path.realpath(PAPER_SCENARIO)
            want.pop("scenario")
            assert "camera_rate_hz" not in got and want.pop("camera_rate_hz") == 0.0
        if node == "homography_node":
            want["reference_files"] = [os.path.basename(f) for f in want["reference_files"]]
        assert got == want, node


def test_scenario_fields_reach_every_node(tmp_path):
    """Another tag id, feature, mount, x_hat0 and schedule land in the right parameters."""
    with open(PAPER_SCENARIO) as f:
        data = yaml.safe_load(f)
    s = data["scenario"]
    s["name"] = "mine"
    s["tag"]["id"] = 7
    s["tag"]["translation_feature"] = 2
    s["camera"]["flange_T_camera"]["t"] = [0.01, -0.05, 0.09]
    s["controller"]["x_hat0"] = [0.8, 0.1, 0.3]
    s["references"] = {"near": s["references"]["pose1"], "far": s["references"]["pose3"]}
    s["schedule"] = {"switch_period_s": 12.0, "sequence": ["near", "far"]}
    scen = tmp_path / "mine.yaml"
    scen.write_text(yaml.safe_dump(data))
    refs = tmp_path / "refs"
    refs.mkdir()
    from clhbvs_ros.vision.reference import load_reference
    for name, src in (("near", "reference_pose_1.yaml"), ("far", "reference_pose_3.yaml")):
        ref = load_reference(os.path.join(CONFIG, src))
        ref.name = name
        (refs / f"reference_{name}.yaml").write_text(ref.to_yaml())
    out = tmp_path / "params"
    r = _configure(str(scen), "--references", str(refs), "--out", str(out),
                   "--set", "controller_node.joint_states_topic=/franka/joint_states")
    assert r.returncode == 0, r.stderr
    c = _params(out / "controller_node.yaml", "controller_node")
    assert c["feature_index"] == 2 and c["x_hat0"] == [0.8, 0.1, 0.3]
    assert c["flange_T_camera.t"] == [0.01, -0.05, 0.09]
    assert c["reference_sequence"] == ["near", "far"] and c["switch_period_s"] == 12.0
    assert c["reference_files"] == [str(refs / "reference_near.yaml"),
                                    str(refs / "reference_far.yaml")]
    assert c["joint_states_topic"] == "/franka/joint_states"
    assert _params(out / "feature_node.yaml", "feature_node")["tag_id"] == 7
    h = _params(out / "homography_node.yaml", "homography_node")
    assert h["reference"] == "near" and h["reference_files"] == c["reference_files"]
    assert _params(out / "sim_bridge.yaml", "sim_bridge")["scenario"] == str(scen)
    assert _params(out / "teach_reference.yaml", "teach_reference")["tag_side_m"] == \
        s["tag"]["side_m"]


@pytest.mark.parametrize("args, needle", [
    (["--references", "/nonexistent"], "no reference file for pose1, pose2, pose3"),
    (["--references", CONFIG, "--set", "controller_node"], "expected NODE.PARAM=VALUE"),
    (["--references", CONFIG, "--set", "nobody.x=1"], "unknown node 'nobody'"),
])
def test_bad_input_is_one_line(tmp_path, args, needle):
    r = _configure(PAPER_SCENARIO, "--out", str(tmp_path), *args)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
