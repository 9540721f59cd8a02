"""demo_sim.sh --scenario FILE end to end on the gallery (teach, configure, run, report).

The tilted-tag scene (tag id 3, Q3) runs its first segment (25 s, lockstep) through ROS:
its references are taught into the run folder, every node is configured from the one file,
and the Table II analog comes from the run's own ground truth. The other gallery scenes run
a short form (teach + 6 s).
"""

import hashlib
import os
import subprocess

import numpy as np
import pytest

from conftest import ROOT
from ros_helpers import domain_id, our_processes

SCENARIOS = os.path.join(ROOT, "config", "scenarios")
TAU_MAX = np.array([87, 87, 87, 87, 12, 12, 12])


def _demo(out, scenario, duration):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
    return subprocess.run(["bash", os.path.join(ROOT, "scripts", "demo_sim.sh"), "--scenario",
                           os.path.join(SCENARIOS, f"{scenario}.yaml"), "--duration",
                           str(duration), "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=1800)


def _config_digest():
    h = hashlib.sha256()
    for f in sorted(os.listdir(os.path.join(ROOT, "config"))):
        p = os.path.join(ROOT, "config", f)
        if os.path.isfile(p):
            h.update(open(p, "rb").read())
    return h.hexdigest()


@pytest.fixture(scope="module")
def tilted_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tilted") / "run"
    before = _config_digest()
    r = _demo(out, "tilted", 25)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert _config_digest() == before                  # the package's config/ untouched
    assert our_processes() == []
    from clhbvs_ros import bag_plot
    return out, r.stdout, bag_plot.read_bag(str(out / "bag"))      # read once


def test_tilted_scene_teaches_its_tag_id_into_the_run_folder(tilted_run):
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.core.robot_model import CameraMount, RobotModel
    from clhbvs_ros.vision.reference import load_reference
    out, _, _ = tilted_run
    s = load_scenario(os.path.join(SCENARIOS, "tilted.yaml"))
    assert s.tag_id == 3
    robot, mount = RobotModel(s.model_path, s.ee_frame), CameraMount(s.e_R_c, s.e_t_c)
    Q = s.corners_world
    n_b = np.cross(Q[1] - Q[0], Q[3] - Q[0])
    n_b /= np.linalg.norm(n_b)
    for name, q in s.references.items():                 # left, right, close: no digit
        ref = load_reference(str(out / "references" / f"reference_{name}.yaml"))
        assert ref.name == name
        b_R_c, _ = mount.camera_in_world(*robot.ee_pose(q))
        n_c = b_R_c.T @ n_b
        n_c = n_c if n_c[2] > 0 else -n_c
        assert np.degrees(np.arccos(min(1.0, ref.normal @ n_c))) < 0.5, name
    import yaml
    with open(out / "params" / "feature_node.yaml") as f:
        assert yaml.safe_load(f)["feature_node"]["ros__parameters"]["tag_id"] == 3


def test_tilted_scene_converges_through_ros(tilted_run):
    """|z - z_hat| < 1 mm at 24 s (lockstep), from the run's own table (Q3's truth)."""
    out, stdout, _ = tilted_run
    table = (out / "table.md").read_text()
    assert "scenario tilted, Q3" in table and "paper:" not in table
    row = [ln for ln in table.splitlines() if ln.startswith("| 24 |")][0].split("|")
    z, z_hat, dz_mm, u, v = (float(c) for c in row[2:7])
    print(f"\ntilted scene through ROS at 24 s: z {z:.4f} m, |z - z_hat| {dz_mm:.3f} mm, "
          f"u~ {u:+.3f} px, v~ {v:+.3f} px")
    # the README's figures (lockstep: the same run every time): |z - z_hat| 0.04 mm,
    # |u~|, |v~| <= 0.99 px at 24 s
    assert dz_mm < 0.05
    assert abs(u) < 0.995 and abs(v) < 0.995
    assert "real-time factor" in stdout


def test_bag_plot_takes_feature_and_truth_from_the_run(tilted_run):
    """bag_plot's z and x~ on this Q3 scene equal what the ground-truth topics give."""
    from clhbvs_ros import bag_plot
    from clhbvs_ros.core.scenario import load_scenario
    out, _, bag = tilted_run
    s = load_scenario(os.path.join(SCENARIOS, "tilted.yaml"))
    S = bag_plot.series(bag, "CL-HBVS")
    assert S["feature_index"] == 2 and np.allclose(S["x_true"], s.corners_world[2])
    # true depth of Q3 from the camera pose and the scenario's corners
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    with AnyReader([Path(out / "bag")],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == "/ground_truth/camera_pose"]
        poses = [(t, reader.deserialize(raw, c.msgtype))
                 for c, t, raw in reader.messages(connections=conns)]
    assert len(poses) > 600
    t_gt, z_gt = [], []
    for _, m in poses:
        p, o = m.pose.position, m.pose.orientation
        w, x, y, z = o.w, o.x, o.y, o.z
        b_R_c = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        t_gt.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
        z_gt.append((b_R_c.T @ (s.corners_world[2] - [p.x, p.y, p.z]))[2])
    for ts in (5.0, 12.0, 24.0):
        i = int(np.argmin(np.abs(S["t"] - ts)))
        assert S["z"][i] == pytest.approx(np.interp(S["t"][i], t_gt, z_gt), abs=1e-6)
    # x~ against the scenario's Q3, from the controller's own x_hat topic at 24 s
    xs = [m for _, m in bag["/clhbvs/x_hat"]]
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in xs])
    k = int(np.argmin(np.abs(stamps - 24.0)))
    m = xs[k]
    i = int(np.argmin(np.abs(S["t"] - stamps[k])))
    x_err = np.linalg.norm(np.array([m.point.x, m.point.y, m.point.z]) - s.corners_world[2])
    assert S["x_err"][i] == pytest.approx(x_err, rel=1e-3, abs=1e-7)
    assert x_err < 1e-3
    assert S["x_err"][i] == pytest.approx(np.linalg.norm(
        np.array([m.point.x, m.point.y, m.point.z]) - bag_plot.run_info(bag)["x_true"]))


def test_tilted_run_commands_stay_within_the_limits(tilted_run):
    _, _, bag = tilted_run
    cmd = bag["/effort_controller/commands"]
    tau = np.array([list(m.data) for _, m in cmd])
    assert len(tau) > 20000
    assert np.all(np.abs(tau) <= TAU_MAX + 1e-9)
    assert np.all(np.abs(np.diff(tau, axis=0)) <= 1.0 + 1e-9)       # 1000 N m/s at 1 kHz


@pytest.mark.parametrize("scenario", ["wide_camera", "small_far"])
def test_gallery_scene_short_form(tmp_path, scenario):
    """Teach, configure and run 6 s: the point is learned (x~ < 3 mm) and the pixel error
    falls, with the scene's camera rate (15 Hz on wide_camera)."""
    from clhbvs_ros import bag_plot
    from clhbvs_ros.core.scenario import load_scenario
    s = load_scenario(os.path.join(SCENARIOS, f"{scenario}.yaml"))
    r = _demo(tmp_path / "run", scenario, 6)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    bag = bag_plot.read_bag(str(tmp_path / "run" / "bag"))
    S = bag_plot.series(bag, scenario)
    assert S["feature_index"] == s.feature_index
    err = np.hypot(S["u_err"], S["v_err"])
    ok = np.isfinite(err)
    # the last grid instant with an x_hat: the recorder may take the final tick's e_v but
    # not its x_hat before it closes, and the resampling does not extrapolate
    x_err = S["x_err"][np.isfinite(S["x_err"])]
    print(f"\n{scenario} through ROS at {S['t'][-1]:.1f} s: x~ {x_err[-1] * 1e3:.3f} mm, "
          f"pixel error {err[ok][0]:.1f} -> {err[ok][-1]:.2f} px")
    assert x_err.size > 0.9 * S["x_err"].size
    assert x_err[-1] < 3e-3
    assert err[ok][-1] < 0.2 * err[ok][0]
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
              for _, m in bag["/ground_truth/tag_corners"]]
    assert np.median(np.diff(stamps)) == pytest.approx(1.0 / s.camera_rate_hz, abs=1e-3)
    tau = np.array([list(m.data) for _, m in bag["/effort_controller/commands"]])
    assert np.all(np.abs(tau) <= TAU_MAX + 1e-9)


def test_teaching_refuses_the_package_config(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "teach_references.sh"),
                        "--out", os.path.join(ROOT, "config")], capture_output=True,
                       text=True, env=env, timeout=120)
    assert r.returncode == 2 and "the package's config/" in r.stderr, r.stderr


def test_demo_help_is_the_usage_only():
    script = os.path.join(ROOT, "scripts", "demo_sim.sh")
    r = subprocess.run(["bash", script, "--help"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and r.stdout.startswith("Usage: bash scripts/demo_sim.sh")
    assert "--scenario FILE" in r.stdout and "set -" not in r.stdout
    r = subprocess.run(["bash", script, "--scenario"], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and "--scenario needs a file" in r.stderr
