"""Hand-eye calibration from the servoing tag (core.hand_eye, calibrate_hand_eye).

Offline, no ROS: simulated views of the scenario's tag with its true mount, the five OpenCV
closed forms and the joint reprojection refinement; degenerate view sets; the written
scenario (the controller's calibrated mount, the camera's true one).
"""

import json
import os

import numpy as np
import pytest

from conftest import PAPER_SCENARIO, ROOT


@pytest.fixture(scope="module")
def robot(paper):
    from clhbvs_ros.core.robot_model import RobotModel
    return RobotModel(paper.model_path, paper.ee_frame)


def _errors(cal, sc):
    from clhbvs_ros.core.hand_eye import errors_against
    return {n: errors_against(r, sc.true_e_R_c, sc.true_e_t_c) for n, r in cal.methods.items()}


def test_noise_free_views_give_the_true_mount(paper, robot):
    from clhbvs_ros.core.hand_eye import calibrate, simulate_views
    views = simulate_views(paper, robot, 8, pixel_noise=0.0, seed=3)
    assert len(views) == 8
    cal = calibrate(paper.K, paper.tag_side_m, views)
    rot, trans = _errors(cal, paper)["refined"]
    # the scenario's corners are a square to its printed 6 digits (1e-6 m)
    assert rot < 1e-3 and trans < 1e-2
    assert cal.methods["refined"].rms_px < 1e-3
    # the tag's pose in the base: its corners are the scenario's
    from clhbvs_ros.core.hand_eye import tag_model
    r = cal.methods["refined"]
    assert np.abs(tag_model(paper.tag_side_m) @ r.b_R_t.T + r.b_t_t
                  - paper.corners_world).max() < 1e-5


def test_refinement_beats_the_closed_forms_with_noise(paper, robot):
    """0.3 px noise, 15 views: the refined mount's error is well below the best OpenCV one."""
    from clhbvs_ros.core.hand_eye import OPENCV_METHODS, calibrate, simulate_views
    rot, trans = {}, {}
    for seed in range(3):
        cal = calibrate(paper.K, paper.tag_side_m,
                        simulate_views(paper, robot, 15, pixel_noise=0.3, seed=seed))
        assert set(cal.methods) == set(OPENCV_METHODS) | {"refined"}
        for name, (r, t) in _errors(cal, paper).items():
            rot.setdefault(name, []).append(r)
            trans.setdefault(name, []).append(t)
        # the refinement minimises the residual every method is scored on
        assert cal.methods["refined"].rms_px <= min(m.rms_px for m in cal.methods.values())
    med = {n: (np.median(rot[n]), np.median(trans[n])) for n in rot}
    best_rot = min(v[0] for n, v in med.items() if n != "refined")
    best_trans = min(v[1] for n, v in med.items() if n != "refined")
    assert med["refined"][0] <= 0.5 * best_rot and med["refined"][1] <= 0.2 * best_trans, med
    assert med["refined"][0] <= 0.5 and med["refined"][1] <= 1.0, med


def test_views_that_add_nothing_are_rejected(paper, robot):
    from clhbvs_ros.core.hand_eye import View, select_views, simulate_views
    views = simulate_views(paper, robot, 4, seed=1)
    again = View(views[1].b_R_e, views[1].b_t_e + 1e-3, views[1].pixels)
    lost = View(views[2].b_R_e, views[2].b_t_e, None)
    accepted, rejected = select_views(views + [again, lost])
    assert len(accepted) == 4
    assert [i for i, _ in rejected] == [4, 5]
    assert "adds no motion" in rejected[0][1] and "not found" in rejected[1][1]


@pytest.mark.parametrize("case,expect", [
    ("one-axis", "all rotations are about one axis"),
    ("two", "2 usable views"),
    ("lost", "tag was not found in any of the 5 views")])
def test_degenerate_view_sets_name_what_is_missing(paper, robot, case, expect):
    from clhbvs_ros.core.hand_eye import CalibrationError, View, calibrate, simulate_views
    if case == "one-axis":
        views = simulate_views(paper, robot, 6, seed=0, motion="one-axis")
    elif case == "two":
        views = simulate_views(paper, robot, 2, seed=0)
    else:
        views = [View(v.b_R_e, v.b_t_e, None) for v in simulate_views(paper, robot, 5, seed=0)]
    with pytest.raises(CalibrationError, match=expect):
        calibrate(paper.K, paper.tag_side_m, views)


@pytest.mark.parametrize("args,expect", [
    (["--views", "2"], "2 usable views (of 2), at least 3 are needed"),
    (["--views", "6", "--motion", "one-axis"], "all rotations are about one axis")])
def test_cli_degenerate_sets_write_no_file(tmp_path, capsys, args, expect):
    from clhbvs_ros.calibrate_hand_eye import main
    out = tmp_path / "out"
    rc = main(["--simulate", "--scenario", PAPER_SCENARIO, "--out", str(out)] + args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and expect in err[0] and err[0].startswith("calibrate_hand_eye: error")
    assert not out.exists()


def test_cli_writes_report_plot_and_a_scenario_keeping_the_true_mount(tmp_path):
    from clhbvs_ros.calibrate_hand_eye import main
    from clhbvs_ros.core.hand_eye import rotation_angle_deg
    from clhbvs_ros.core.scenario import load_scenario
    out = tmp_path / "cal"
    scenario = os.path.join(ROOT, "config", "scenarios", "tilted.yaml")
    assert main(["--simulate", "--scenario", scenario, "--views", "10", "--pixel-noise",
                 "0.3", "--seed", "4", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["methods"]) == {"tsai", "park", "horaud", "andreff", "daniilidis",
                                   "refined"}
    for m in rep["methods"].values():
        assert {"rotation_error_deg", "translation_error_mm", "residual_px_rms"} <= set(m)
        assert len(m["residual_px_per_view"]) == rep["views_used"] == 10
    assert (out / "residuals.png").stat().st_size > 10000
    orig, cal = load_scenario(scenario), load_scenario(str(out / "scenario.yaml"))
    ref = rep["methods"]["refined"]
    assert np.allclose(cal.e_R_c, ref["flange_T_camera"]["R"], atol=1e-8)
    assert np.allclose(cal.e_t_c, ref["flange_T_camera"]["t"], atol=1e-8)
    assert np.allclose(cal.true_e_R_c, orig.e_R_c) and np.allclose(cal.true_e_t_c, orig.e_t_c)
    assert rotation_angle_deg(cal.e_R_c.T @ orig.e_R_c) == pytest.approx(
        ref["rotation_error_deg"], abs=1e-5)


def test_offline_sim_images_with_the_true_mount_and_servos_with_the_believed_one(paper):
    """A scenario whose controller's mount is wrong: the true depth z comes from the
    camera's mount, the taught reference images are the true camera's."""
    import dataclasses
    from clhbvs_ros.core.geometry import rotation_from_axis_angle
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    wrong = dataclasses.replace(paper, e_R_c=paper.e_R_c @ rotation_from_axis_angle(
        np.radians([2.0, 0.0, 0.0])), true_e_R_c=paper.e_R_c, true_e_t_c=paper.e_t_c)
    a, b = OfflineSimulation(paper), OfflineSimulation(wrong)
    for name in paper.references:
        assert np.allclose(a.references[name].p_r, b.references[name].p_r, atol=1e-12)
    assert not np.allclose(b.mount.e_R_c, b.mount_true.e_R_c)


def _write_bag(path, views, names, still_s=1.0, move_s=0.5, rate=100.0, cam_rate=30.0):
    """A bag like a guided calibration: the arm still at each view (corners at 30 Hz) and
    moving between views (corners of a moving arm: not a view). Views with ids (a board)
    publish them in z, as feature_node does."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    JS, Poly = T["sensor_msgs/msg/JointState"], T["geometry_msgs/msg/PolygonStamped"]
    P32, Polygon = T["geometry_msgs/msg/Point32"], T["geometry_msgs/msg/Polygon"]
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    c_js = w.add_connection("/joint_states", JS.__msgtype__, typestore=ts)
    c_px = w.add_connection("/features/corners", Poly.__msgtype__, typestore=ts)

    def header(t):
        return Header(stamp=Time(sec=int(t), nanosec=int(round((t % 1) * 1e9))), frame_id="")
    t, qs = 1.0, [v.q for v in views]
    out = []
    for k, v in enumerate(views):
        segs = [(still_s, qs[k], qs[k])]
        if k + 1 < len(views):
            segs.append((move_s, qs[k], qs[k + 1]))
        for dur, qa, qb in segs:
            n = int(round(dur * rate))
            for i in range(n):
                q = qa + (qb - qa) * i / n
                out.append((t, c_js, JS(header=header(t), name=names, position=q,
                                        velocity=np.zeros(7), effort=np.zeros(7)),
                            JS.__msgtype__))
                if i % int(rate / cam_rate) == 0:
                    pts = v.pixels if qa is qb else v.pixels + 5.0 * i / n
                    z = np.zeros(len(pts)) if v.ids is None else v.ids   # a board: point ids
                    out.append((t + 1e-4, c_px, Poly(header=header(t), polygon=Polygon(
                        points=[P32(x=float(a), y=float(b), z=float(c))
                                for (a, b), c in zip(pts, z)])), Poly.__msgtype__))
                t += 1.0 / rate
    for tt, conn, msg, kind in sorted(out, key=lambda m: m[0]):
        w.write(conn, int(tt * 1e9), ts.serialize_cdr(msg, kind))
    w.close()


def test_views_from_a_recorded_bag(paper, robot, tmp_path):
    """Joint states + feature_node's corners: one view per still interval, the motion
    between views is no view; the calibration is the simulated views' one."""
    from clhbvs_ros.calibrate_hand_eye import main, views_from_bag
    from clhbvs_ros.core.hand_eye import calibrate, simulate_views
    views = simulate_views(paper, robot, 6, pixel_noise=0.0, seed=5)
    names = [f"panda_joint{i}" for i in range(1, 8)]
    bag = str(tmp_path / "cal_bag")
    _write_bag(bag, views, names)
    got = views_from_bag(bag, robot, names)
    assert len(got) == 6
    for a, b in zip(got, views):            # Point32: float32 pixels
        assert np.abs(a.pixels - b.pixels).max() < 1e-4 and np.abs(a.q - b.q).max() < 1e-9
    rot, trans = _errors(calibrate(paper.K, paper.tag_side_m, got), paper)["refined"]
    assert rot < 1e-3 and trans < 1e-2
    out = tmp_path / "out"
    assert main(["--bag", bag, "--scenario", PAPER_SCENARIO, "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["views_used"] == 6 and "rotation_error_deg" not in rep["methods"]["refined"]


# -- calibration health while servoing ---------------------------------------------------
def test_tag_shape_of_a_scaled_and_a_sheared_tag():
    from clhbvs_ros.core.hand_eye import tag_model
    from clhbvs_ros.core.health import tag_shape
    sq = tag_model(0.1)
    s = tag_shape(sq, 0.1)
    assert abs(s.scale_error) < 1e-12 and s.angle_error_deg < 1e-9 and s.diagonal_ratio < 1e-12
    assert tag_shape(1.05 * sq, 0.1).scale_error == pytest.approx(0.05)
    sheared = sq + np.outer(sq[:, 1], [0.2, 0.0, 0.0])
    assert tag_shape(sheared, 0.1).angle_error_deg > 5.0


def test_health_flags_a_depth_scale_error_of_the_reconstruction_not_the_true_one(paper):
    """Remark 4 with b_x_hat where a wrong depth puts it (z_hat = 1.05 z along Q's ray):
    the tag comes out 5 % larger and the check names the hand-eye; with the true point OK."""
    from clhbvs_ros.core.geometry import project
    from clhbvs_ros.core.health import CalibrationHealth
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    from clhbvs_ros.core.reconstruction import reconstruct
    sim = OfflineSimulation(paper)
    ref = sim.references["pose1"]
    fi = paper.feature_index
    c_x = paper.corners_world @ ref.c_R_b.T + ref.c_t_b
    pixels = project(paper.K, c_x)
    verdicts = []
    for scale in (1.0, 1.05):
        x_hat = ref.c_R_b.T @ (scale * c_x[fi] - ref.c_t_b)
        scene = reconstruct(paper.K, pixels, fi, x_hat, np.eye(3), ref.n_r, ref.c_R_b, ref.c_t_b)
        h = CalibrationHealth(paper.tag_side_m)
        h.add("pose1", scene.b_x, x_hat)
        verdicts.append(h.problems())
    assert verdicts[0] == []
    assert len(verdicts[1]) == 1 and "+5.0 %" in verdicts[1][0] and "hand-eye" in verdicts[1][0]


def test_health_learned_point_drift_across_reference_switches():
    from clhbvs_ros.core.hand_eye import tag_model
    from clhbvs_ros.core.health import CalibrationHealth
    h = CalibrationHealth(0.1, drift_tolerance_m=0.002)
    sq = tag_model(0.1)
    x = np.array([0.5, 0.0, 0.05])
    for ref, dx in (("a", 0.0), ("a", 0.0), ("b", 0.0005), ("c", 0.004), ("d", 0.004)):
        h.add(ref, sq, x + np.array([dx, 0.0, 0.0]))
    assert len(h.x_end) == 3 and h.drift_m == pytest.approx(0.0035)
    assert any("moved 3.50 mm" in p for p in h.problems())
