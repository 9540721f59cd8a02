"""Boards of many coplanar points (core.board, vision.board_features): offline.

Geometry of config/scenarios/board.yaml, the robust homography of any subset of its 16
points (one wrong or misplaced tag left out), Q's pixel through H when Q's tag is hidden,
fewer than 4 points refused with one line, the occlusion schedule, and the bridge's
rendered board (every corner where the projection puts it; a hidden tag gone).
"""

import numpy as np
import pytest

from clhbvs_ros.core import homography as hg
from clhbvs_ros.core.board import (BoardError, estimate_board, hidden_tags, parse_board,
                                   parse_occlusion, parse_occlusions, TooFewPoints)
from clhbvs_ros.core.geometry import project
from clhbvs_ros.core.scenario import load_scenario, parse_scenario, ScenarioError
from clhbvs_ros.core.yaml_io import read_yaml
from clhbvs_ros.lib.paths import config_path


@pytest.fixture(scope="module")
def sc():
    return load_scenario(config_path("scenarios", "board.yaml"))


def _views(sc, dq=(0.02, -0.03, 0.01, 0.04, -0.02, 0.03, 0.05)):
    """(p_r, n_r, p, R_true, z_r, z) of the board: reference pose1 and a pose near it."""
    import mujoco
    m = mujoco.MjModel.from_xml_path(sc.model_path)
    d = mujoco.MjData(m)
    ee = m.body(sc.ee_frame).id

    def cam(q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        b_R_e = d.xmat[ee].reshape(3, 3)
        b_R_c = b_R_e @ sc.e_R_c
        return b_R_c, d.xpos[ee] + b_R_e @ sc.e_t_c

    R_r, t_r = cam(sc.references["pose1"])
    R_c, t_c = cam(sc.references["pose1"] + np.asarray(dq))
    c_r = (sc.corners_world - t_r) @ R_r
    c_x = (sc.corners_world - t_c) @ R_c
    n = R_r.T @ sc.board.b_R_board[:, 2]
    n = n if n @ c_r[0] > 0 else -n
    return project(sc.K, c_r), n, project(sc.K, c_x), R_c.T @ R_r, c_r[:, 2], c_x[:, 2]


def _angle(R):
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def test_board_geometry(sc):
    b = sc.board
    assert b.tag_ids == (0, 1, 2, 3) and b.n_points == 16 and sc.feature_index == 0
    pw = b.points_world()
    np.testing.assert_allclose(sc.corners_world, pw)
    for i in range(4):               # each tag: lb, rb, rt, lt, a square of side_m
        lb, rb, rt, lt = pw[4 * i:4 * i + 4]
        np.testing.assert_allclose(np.linalg.norm(rb - lb), b.side_m, atol=1e-12)
        np.testing.assert_allclose(rt - rb, lt - lb, atol=1e-12)
        np.testing.assert_allclose((rb - lb) / b.side_m, b.b_R_board[:, 0], atol=1e-9)
        np.testing.assert_allclose((lt - lb) / b.side_m, b.b_R_board[:, 1], atol=1e-9)
    assert b.point_id(2, 3) == 11 and b.tag_of(11) == 2
    np.testing.assert_allclose(sc.x_true, pw[0])


def test_board_errors_name_the_field():
    raw = read_yaml(config_path("scenarios", "board.yaml"), "scenario", ScenarioError)
    raw["scenario"]["tag"]["board"]["tags"][1]["centre"] = [-0.05, -0.05]
    with pytest.raises(ScenarioError, match=r"tag.board.tags.*tags 0 and 1 overlap"):
        parse_scenario(raw)
    with pytest.raises(BoardError, match=r"tag.board.R' is not a rotation"):
        parse_board({"origin": [0, 0, 0], "R": [[1, 0, 0], [0, 2, 0], [0, 0, 1]],
                     "tags": [{"id": 0, "centre": [0, 0]}]}, 0.05)
    raw = read_yaml(config_path("scenarios", "board.yaml"), "scenario", ScenarioError)
    raw["scenario"]["tag"]["translation_feature"] = {"tag": 7, "corner": 0}
    with pytest.raises(ScenarioError, match=r"translation_feature.*not on the board"):
        parse_scenario(raw)


def test_occlusion_schedule(sc):
    o = parse_occlusion("Q_TAG:8:2", sc.board.tag_ids, sc.board.tag_of(sc.feature_index))
    assert (o.tag_id, o.start_s, o.duration_s) == (0, 8.0, 2.0)
    assert hidden_tags([o], 7.99) == set() and hidden_tags([o], 8.0) == {0}
    assert hidden_tags([o], 9.99) == {0} and hidden_tags([o], 10.0) == set()
    occ = parse_occlusions([{"tag": 2, "start_s": 1, "duration_s": 0.5}], (0, 1, 2, 3), 0)
    assert hidden_tags(occ, 1.2) == {2}
    for bad, why in (("5:1:1", "tag 5 is not in the scene"), ("0:1", "ID:T0:DURATION"),
                     ("0:-1:1", "T0 must be >= 0"), ("x:1:1", "ID a tag id or Q_TAG")):
        with pytest.raises(BoardError, match=why):
            parse_occlusion(bad, (0, 1, 2, 3), 0)


def test_all_points_exact_and_q_through_h_when_its_tag_is_hidden(sc):
    p_r, n, p, R_true, z_r, z = _views(sc)
    ids = np.arange(16)
    meas = estimate_board(p, ids, p_r, sc.K, n_known=n, n_prior=n)
    assert _angle(meas.result.R @ R_true.T) < 1e-9
    assert meas.used.tolist() == list(range(16)) and not meas.outliers.size
    # tag 0 (Q = point 0) hidden: Q's pixel and alpha from the 12 other points
    seen = ids[4:]
    meas = estimate_board(p[seen], seen, p_r, sc.K, n_known=n, n_prior=n)
    assert meas.unseen.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(meas.points[:, :2], p, atol=1e-6)
    np.testing.assert_allclose(meas.points[0, 2], z_r[0] / z[0], rtol=1e-9)


@pytest.mark.parametrize("fault", ["misplaced", "wrong id"])
def test_one_wrong_tag_is_left_out(sc, fault):
    p_r, n, p, R_true, z_r, z = _views(sc)
    rng = np.random.default_rng(3)
    p = p + rng.normal(0.0, 0.05, p.shape)               # detector-like noise
    ids = np.arange(16)
    if fault == "misplaced":         # tag 2 detected 12 px off (moved on the board)
        p[8:12] += (12.0, -7.0)
        bad = [8, 9, 10, 11]
        good = np.r_[0:8, 12:16]
    else:                            # tag 3's corners carry tag 1's ids (a wrong id)
        ids = ids.copy()
        ids[12:16] = ids[4:8]
        bad = []
        good = np.r_[0:12]
    try:                             # everything in one least squares, no vote
        plain = hg.compute(p, p_r[ids], sc.K, n_prior=n, n_known=n).R
    except hg.HomographyError:       # (the wrong ids put a point behind the camera)
        plain = np.diag([1.0, -1.0, -1.0]) @ R_true
    meas = estimate_board(p, ids, p_r, sc.K, n_known=n, n_prior=n)
    clean = hg.compute(p[good], p_r[ids[good]], sc.K, n_prior=n, n_known=n)   # without it
    err, err_plain = _angle(meas.result.R @ R_true.T), _angle(plain @ R_true.T)
    err_clean = _angle(clean.R @ R_true.T)
    print(f"\n{fault}: R_tilde error robust {err:.1e} rad, without the wrong tag "
          f"{err_clean:.1e} rad, all points least squares {err_plain:.1e} rad; used "
          f"{meas.used.tolist()}, outliers {meas.outliers.tolist()}")
    assert abs(err - err_clean) < 1e-9 and err < 2e-3 and err_plain > 10 * err
    assert sorted(meas.used.tolist()) == sorted(ids[good].tolist())
    if bad:
        assert meas.outliers.tolist() == bad
    assert abs(meas.points[0, 2] - z_r[0] / z[0]) < 1e-3
    assert np.linalg.norm(meas.points[0, :2] - p[0]) < 0.2


def test_fewer_than_four_points_is_one_line(sc):
    p_r, n, p, *_ = _views(sc)
    with pytest.raises(TooFewPoints) as exc:
        estimate_board(p[[5, 6, 9]], [5, 6, 9], p_r, sc.K, n_known=n)
    text = str(exc.value)
    assert "\n" not in text and "3 point(s) seen (ids [5, 6, 9])" in text and ">= 4" in text
    with pytest.raises(hg.HomographyError, match="not ids of the 16"):
        estimate_board(p[:4], [0, 1, 2, 16], p_r, sc.K)


def test_rendered_board_and_hidden_tag(sc):
    import cv2
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    from sim_bridge.scene import tag_geoms
    from clhbvs_ros.vision.board_features import BoardFeatureExtractor, board_normal
    phys = BridgePhysics(sc)
    cam = CameraRenderer(phys.model, *sc.image_size)
    try:
        ext = BoardFeatureExtractor(sc.tag_family, sc.board.tag_ids)
        q = sc.references["pose2"]
        phys.data.qpos[:] = q
        truth = project(sc.K, phys.corners_in_camera())
        c, ids = ext.extract(cv2.cvtColor(cam.render(q), cv2.COLOR_RGB2GRAY))
        assert sorted(ids.tolist()) == list(range(16))
        assert np.abs(c - truth[ids]).max() < 0.2
        n_true = phys.camera_pose()[0].T @ sc.board.b_R_board[:, 2]
        n = board_normal(c[np.argsort(ids)], sc.K, sc.board.points_board())
        assert abs(n @ n_true) > 1 - 1e-5
        geoms = tag_geoms(phys.model, sc)
        c, ids = ext.extract(cv2.cvtColor(cam.render(q, hidden=[geoms[0], geoms[2]]),
                                          cv2.COLOR_RGB2GRAY))
        assert sorted(ids.tolist()) == [4, 5, 6, 7, 12, 13, 14, 15]
    finally:
        cam.close()
