"""Hand-eye calibration from a multi-tag board (config/scenarios/board.yaml).

Offline, no ROS: every seen corner of the board, with its point id, enters the per-view
pose and the joint refinement; views with some tags hidden count with the tags they see;
a board's bag (feature_node's corners with their ids in z) gives the same views.
"""

import json
import os

import numpy as np
import pytest

from conftest import ROOT

BOARD_SCENARIO = os.path.join(ROOT, "config", "scenarios", "board.yaml")


@pytest.fixture(scope="module")
def board_sc():
    from clhbvs_ros.core.scenario import load_scenario
    return load_scenario(BOARD_SCENARIO)


@pytest.fixture(scope="module")
def robot(board_sc):
    from clhbvs_ros.core.robot_model import RobotModel
    return RobotModel(board_sc.model_path, board_sc.ee_frame)


@pytest.fixture(scope="module")
def clean_views(board_sc, robot):
    from clhbvs_ros.core.hand_eye import simulate_views
    return simulate_views(board_sc, robot, 6, pixel_noise=0.0, seed=5)


def _refined_error(cal, sc):
    from clhbvs_ros.core.hand_eye import errors_against
    return errors_against(cal.methods["refined"], sc.true_e_R_c, sc.true_e_t_c)


def _hide(view, tag_indices):
    """The view without the corners of the board's tags ``tag_indices``."""
    from clhbvs_ros.core.hand_eye import View
    keep = ~np.isin(view.point_ids() // 4, tag_indices)
    return View(view.b_R_e, view.b_t_e, view.pixels[keep], view.q, view.stamp,
                ids=view.point_ids()[keep])


def test_noise_free_board_views_give_the_true_mount_and_the_board_pose(board_sc, clean_views):
    from clhbvs_ros.core.hand_eye import calibrate
    assert len(clean_views) == 6
    for v in clean_views:                  # whole tags, ids of the board's points
        assert len(v.pixels) == len(v.ids) >= 4 and len(v.ids) % 4 == 0
        assert set(v.ids.tolist()) <= set(range(board_sc.board.n_points))
    cal = calibrate(board_sc.K, board_sc.tag_side_m, clean_views, board_sc.board)
    rot, trans = _refined_error(cal, board_sc)
    assert rot < 1e-6 and trans < 1e-5
    r = cal.methods["refined"]
    # the target frame is the board's: origin and axes of tag.board
    assert np.abs(r.b_t_t - board_sc.board.b_t_board).max() < 1e-8
    assert np.abs(r.b_R_t - board_sc.board.b_R_board).max() < 1e-8


def test_a_view_with_hidden_tags_still_counts(board_sc, clean_views):
    """Tags hidden in some views: those views count with the corners they see (one tag
    is enough); a view with fewer than 4 points is rejected naming why."""
    from clhbvs_ros.core.hand_eye import View, calibrate
    views = list(clean_views)
    views[1] = _hide(views[1], [1])                 # 12 points
    views[3] = _hide(views[3], [0, 2, 3])           # tag 1 only: 4 points
    v = views[4]
    views.append(View(v.b_R_e, v.b_t_e + 0.02, v.pixels[:3], v.q, ids=v.ids[:3]))
    cal = calibrate(board_sc.K, board_sc.tag_side_m, views, board_sc.board)
    assert len(cal.views) == 6
    assert [len(u.pixels) for u in cal.views] == [16, 12, 16, 4, 16, 16]
    assert len(cal.methods["refined"].residual_px) == 6
    assert cal.rejected == [(6, "board not found (3 points, a view needs >= 4)")]
    rot, trans = _refined_error(cal, board_sc)
    assert rot < 1e-6 and trans < 1e-5


def test_cli_board_uses_every_corner_and_beats_its_own_views_with_one_tag(tmp_path, board_sc,
                                                                          robot):
    """--simulate on the board scene: report.json gives the points per view (16 for the
    whole board); 8 views of 0.3 px corners: the refined mount is several times more
    accurate than from the same views' corners of one tag (Q's, 4 per view)."""
    from clhbvs_ros.calibrate_hand_eye import main
    from clhbvs_ros.core.hand_eye import calibrate, simulate_views, tag_views
    out = tmp_path / "cal"
    assert main(["--simulate", "--scenario", BOARD_SCENARIO, "--views", "8", "--pixel-noise",
                 "0.3", "--seed", "2", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["views_used"] == 8 and rep["board_tag_ids"] == [0, 1, 2, 3]
    assert len(rep["points_per_view"]) == 8 and sum(rep["points_per_view"]) >= 8 * 12
    for m in rep["methods"].values():
        assert len(m["residual_px_per_view"]) == 8
    assert (out / "residuals.png").stat().st_size > 10000 and (out / "scenario.yaml").exists()
    board = rep["methods"]["refined"]
    assert board["residual_px_rms"] == pytest.approx(0.3 * np.sqrt(2), rel=0.25)
    views = simulate_views(board_sc, robot, 8, pixel_noise=0.3, seed=2)
    assert [len(v.pixels) for v in views] == rep["points_per_view"]
    one = tag_views(views, 0)
    assert len(one) == 8
    one_rot, one_trans = _refined_error(
        calibrate(board_sc.K, board_sc.tag_side_m, one, board_sc.board), board_sc)
    assert board["rotation_error_deg"] < 0.5 * one_rot, (board, one_rot)
    assert board["translation_error_mm"] < one_trans, (board, one_trans)
    assert board["rotation_error_deg"] < 0.1


@pytest.mark.parametrize("case,expect", [
    ("lost", "board was not found in any of the 5 views"),
    ("one-axis", "all rotations are about one axis")])
def test_degenerate_board_sets_name_what_is_missing(board_sc, robot, case, expect):
    from clhbvs_ros.core.hand_eye import CalibrationError, View, calibrate, simulate_views
    if case == "lost":
        views = [View(v.b_R_e, v.b_t_e, None) for v in simulate_views(board_sc, robot, 5)]
    else:
        views = simulate_views(board_sc, robot, 6, seed=0, motion="one-axis")
    with pytest.raises(CalibrationError, match=expect):
        calibrate(board_sc.K, board_sc.tag_side_m, views, board_sc.board)


def test_cli_board_too_few_views_is_one_line(tmp_path, capsys):
    from clhbvs_ros.calibrate_hand_eye import main
    out = tmp_path / "out"
    assert main(["--simulate", "--scenario", BOARD_SCENARIO, "--views", "2",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["calibrate_hand_eye: error: 2 usable views (of 2), at least 3 are needed: "
                   "add views with the board in sight"]
    assert not out.exists()


def test_still_points_of_a_board_keep_the_ids_seen_in_half_the_frames():
    from clhbvs_ros.core.hand_eye import still_points
    rng = np.random.default_rng(0)
    base = rng.uniform(50, 400, (16, 2))

    def frame(ids):
        return np.column_stack([base[ids] + rng.normal(0, 0.1, (len(ids), 2)), ids])
    all16, three = np.arange(16), np.arange(12)
    # tags 0-2 always, tag 3 in 2 of 6 frames, one frame with nothing found
    frames = [frame(all16), frame(three), frame(all16), frame(three), frame(three), None]
    pix, ids = still_points(frames)
    assert ids.tolist() == list(range(12)) and np.abs(pix - base[:12]).max() < 0.3
    assert still_points([frame(np.arange(3)), None]) == (None, None)
    # one tag: (4, 2) [u, v], no ids
    tag = [base[:4], base[:4] + 0.2, None]
    pix, ids = still_points(tag)
    assert ids is None and np.allclose(pix, base[:4] + 0.1)


def test_views_from_a_board_bag(board_sc, robot, clean_views, tmp_path):
    """feature_node's board corners (point ids in z), a tag hidden in one view: one view
    per still interval with the ids seen; the CLI calibrates from the bag."""
    from test_hand_eye import _write_bag
    from clhbvs_ros.calibrate_hand_eye import main, views_from_bag
    from clhbvs_ros.core.hand_eye import calibrate
    views = list(clean_views)
    views[2] = _hide(views[2], [3])
    names = [f"panda_joint{i}" for i in range(1, 8)]
    bag = str(tmp_path / "board_bag")
    _write_bag(bag, views, names)
    got = views_from_bag(bag, robot, names, board=True)
    assert len(got) == 6
    for a, b in zip(got, views):             # Point32: float32 pixels
        assert a.ids.tolist() == b.ids.tolist()
        assert np.abs(a.pixels - b.pixels).max() < 1e-4 and np.abs(a.q - b.q).max() < 1e-9
    rot, trans = _refined_error(calibrate(board_sc.K, board_sc.tag_side_m, got,
                                          board_sc.board), board_sc)
    assert rot < 1e-3 and trans < 1e-2
    out = tmp_path / "out"
    assert main(["--bag", bag, "--scenario", BOARD_SCENARIO, "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["views_used"] == 6 and rep["points_per_view"] == [16, 16, 12, 16, 16, 16]
    assert "rotation_error_deg" not in rep["methods"]["refined"]
