"""core.view_collector: when calibrate_hand_eye --live takes a view (no ROS).

Synthetic streams: joint states at 1 kHz, corner frames at 30 Hz, an arm that holds poses
and moves between them (a smooth joint-space move), a flange pose that is a rotation vector
and a translation of the first six joints.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation


def ee_pose(q):
    return Rotation.from_rotvec(q[:3]).as_matrix(), np.asarray(q[3:6], float)


def pose(deg_x=0.0, deg_y=0.0, deg_z=0.0):
    return np.r_[np.radians([deg_x, deg_y, deg_z]), 0.4, 0.0, 0.5, 0.0]


def corners_of(q):
    """Pixels that depend on q (so the pairing can be checked)."""
    return np.array([[100, 100], [200, 100], [200, 200], [100, 200]], float) + 1000 * q[0]


def schedule(poses, hold_s=1.0, move_s=0.8):
    """[(t0, t1, q_from, q_to)]: hold each pose hold_s, move move_s to the next."""
    segs, t = [], 0.0
    for k, q in enumerate(poses):
        segs.append((t, t + hold_s, q, q))
        t += hold_s
        if k + 1 < len(poses):
            segs.append((t, t + move_s, q, poses[k + 1]))
            t += move_s
    return segs


def state_at(segs, t):
    t = min(t, segs[-1][1])
    for t0, t1, a, b in segs:
        if t0 <= t < t1 or t1 == segs[-1][1]:
            s = (t - t0) / (t1 - t0)
            w = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5          # min-jerk
            dw = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / (t1 - t0)
            return a + w * (b - a), dw * (b - a)
    raise ValueError(t)


def run(col, segs, frame_delay_s=0.0, seen=lambda t: True, velocities=True, rate_hz=30.0):
    """Feed the stream; frames arrive frame_delay_s after their stamp. Return events."""
    end = segs[-1][1]
    events = []
    frames = [(k / rate_hz) for k in range(int(end * rate_hz) + 1)]
    fi = 0
    for i in range(int(round(end * 1000)) + 1):
        t = i * 1e-3
        q, dq = state_at(segs, t)
        events += col.joint_state(t, q, dq if velocities else None)
        while fi < len(frames) and frames[fi] + frame_delay_s <= t + 1e-12:
            tf = frames[fi]
            qf, _ = state_at(segs, tf)
            events += col.corners(tf, corners_of(qf) if seen(tf) else None)
            fi += 1
    return events


def held(segs):
    return [(t0, t1) for t0, t1, a, b in segs if np.array_equal(a, b)]


@pytest.mark.parametrize("delay, velocities", [(0.0, True), (0.0, False), (0.25, True)])
def test_one_view_per_still_pose_none_while_moving(delay, velocities):
    """Four still poses, 10-20 deg apart about different axes: four views, each taken in its
    hold (after still_s of stillness) and paired with the joint state at the frame's stamp -
    also when the frames arrive 0.25 s late, after the arm has started to move on."""
    from clhbvs_ros.core.view_collector import Taken, ViewCollector
    poses = [pose(), pose(12, 0, 0), pose(12, 15, 0), pose(0, 10, 20)]
    segs = schedule(poses, hold_s=1.0, move_s=0.8)
    col = ViewCollector(ee_pose, 10)
    events = run(col, segs, frame_delay_s=delay, velocities=velocities)
    assert [type(e) for e in events] == [Taken] * 4
    holds = held(segs)
    for ev, (t0, t1), q in zip(events, holds, poses):
        assert t0 + 0.5 <= ev.stamp <= t1, (ev.stamp, t0, t1)
        assert ev.stamp < t0 + 0.5 + 0.05             # the first frame after 0.5 s still
        np.testing.assert_allclose(ev.view.q, q, atol=1e-9)   # at the stamp, not arrival
        np.testing.assert_allclose(ev.view.pixels, corners_of(q), atol=1e-6)
        assert ev.frames >= 14                         # the median of the still window
    assert events[0].nearest is None
    assert events[1].nearest == 1 and events[1].rotation_deg == pytest.approx(12.0, abs=1e-6)
    assert events[3].nearest in (1, 2, 3) and events[3].rotation_deg >= 10.0


def test_a_pose_too_close_is_refused_once_and_the_missing_advice_is_the_core_s():
    from clhbvs_ros.core.hand_eye import CalibrationError, check_views
    from clhbvs_ros.core.view_collector import Skipped, Taken, ViewCollector, \
        skipped_line, taken_line
    # rotations about x only, one pose back near the first (3 deg from it)
    poses = [pose(), pose(10, 0, 0), pose(3, 0, 0), pose(20, 0, 0)]
    col = ViewCollector(ee_pose, 10)
    events = run(col, schedule(poses, hold_s=1.5))
    assert [type(e) for e in events] == [Taken, Taken, Skipped, Taken]
    skip = events[2]
    assert skip.nearest == 1 and skip.rotation_deg == pytest.approx(3.0, abs=1e-6)
    assert "3.0 deg from view 1" in skipped_line(skip, 5.0)
    assert len(col.views) == 3
    # the advice after each view: what check_views (the offline path) says of those views
    for k, ev in enumerate([e for e in events if isinstance(e, Taken)]):
        with pytest.raises(CalibrationError) as exc:
            check_views(col.views[:k + 1])
        assert ev.missing == str(exc.value)
        assert f"still missing: {exc.value}" in taken_line(ev, 10)
    assert "rotate the camera about a second, non-parallel axis" in events[-1].missing
    assert taken_line(events[-1], 10).startswith("view 3/10 taken at t = ")
    assert "rotation 10.0 deg from the nearest view (2)" in taken_line(events[-1], 10)


def test_nothing_missing_once_the_views_can_be_solved_and_done_at_n_views():
    from clhbvs_ros.core.view_collector import Taken, ViewCollector, taken_line
    poses = [pose(), pose(12, 0, 0), pose(0, 12, 0), pose(8, 8, 8), pose(-10, 0, 5)]
    col = ViewCollector(ee_pose, 3)
    events = run(col, schedule(poses))
    assert [type(e) for e in events] == [Taken] * 3 and col.done
    assert events[-1].missing is None
    assert "nothing missing" in taken_line(events[-1], 3)


def test_short_stillness_and_an_unseen_tag_take_nothing():
    """Held 0.4 s (< still_s): no view. Held 1 s with the tag out of sight, then seen for
    the last 0.3 s of a 2 s hold: a view only once the tag is seen in most of the window."""
    from clhbvs_ros.core.view_collector import ViewCollector
    col = ViewCollector(ee_pose, 10)
    assert run(col, schedule([pose(), pose(10, 0, 0)], hold_s=0.4)) == []
    col = ViewCollector(ee_pose, 10)
    assert run(col, schedule([pose()], hold_s=1.5), seen=lambda t: False) == []
    assert col.status_kind == "no_tag"
    col = ViewCollector(ee_pose, 10)
    events = run(col, schedule([pose()], hold_s=2.0), seen=lambda t: t >= 1.7)
    assert len(events) == 1
    assert events[0].stamp >= 1.7 + 0.2                  # half the window's frames seen
    np.testing.assert_allclose(events[0].view.q, pose(), atol=1e-12)


def test_a_slow_drift_is_not_still_and_a_gap_restarts_the_still_window():
    from clhbvs_ros.core.view_collector import ViewCollector
    col = ViewCollector(ee_pose, 10)
    # 0.02 rad/s on one joint for 2 s: never still
    for i in range(2001):
        t = i * 1e-3
        q = pose() + np.r_[0.02 * t, 0, 0, 0, 0, 0, 0]
        col.joint_state(t, q, np.r_[0.02, 0, 0, 0, 0, 0, 0])
        if i % 33 == 0:
            assert col.corners(t, corners_of(q)) == []
    assert col.status_kind == "moving"
    # still, but the joint states stop for 0.3 s in the middle of the window: no view until
    # still_s after the gap
    col = ViewCollector(ee_pose, 10)
    events = []
    for i in list(range(0, 400)) + list(range(700, 2000)):
        t = i * 1e-3
        events += col.joint_state(t, pose(), np.zeros(7))
        if i % 33 == 0:
            events += col.corners(t, corners_of(pose()))
    assert len(events) == 1 and events[0].stamp >= 0.7 + 0.5


def test_frames_without_joint_states_at_their_stamp_are_left_out():
    from clhbvs_ros.core.view_collector import ViewCollector
    col = ViewCollector(ee_pose, 10)
    for i in range(1000, 3000):
        col.joint_state(i * 1e-3, pose(), np.zeros(7))
    assert col.corners(0.5, corners_of(pose())) == []        # older than the joint states
    assert col.dropped == 1
    assert col.corners(3.5, corners_of(pose())) == []        # newer: waits
    assert col.dropped == 1 and len(col.views) == 0
    events = col.joint_state(3.6, pose(), np.zeros(7))        # a gap of 0.6 s: not still
    assert events == [] and col.dropped == 2                  # in the gap: unpaired


def test_bad_options_are_refused():
    from clhbvs_ros.core.view_collector import ViewCollector
    for kw in ({"n_views": 0}, {"still_speed": 0.0}, {"still_s": -1.0}):
        with pytest.raises(ValueError):
            ViewCollector(ee_pose, **{"n_views": 3, **kw})


@pytest.mark.parametrize("args, expect", [
    (["--still-speed", "0"], "--still-speed must be > 0"),
    (["--still-s", "-1"], "--still-s must be > 0"),
    (["--min-rotation-deg", "200"], "--min-rotation-deg must be in [0, 180)"),
    (["--namespace", "a b"], "--namespace must be a ROS name"),
    (["--features-topic", "features corners"], "--features-topic must be a ROS topic name")])
def test_the_cli_refuses_bad_live_options_before_it_subscribes(tmp_path, capsys, args, expect):
    from conftest import PAPER_SCENARIO
    from clhbvs_ros.calibrate_hand_eye import main
    out = tmp_path / "cal"
    assert main(["--live", "--scenario", PAPER_SCENARIO, "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not out.exists()


def test_a_board_view_is_the_median_of_each_point_seen_in_half_the_window():
    """A board (board=True): frames of (M, 3) [u, v, point id]; tag 1 (ids 4..7) is hidden
    in most frames of the second hold. Each view holds the points seen in at least half of
    its still window's frames, with their ids, at their median pixels; a frame of one
    tag's (4, 2) corners is not a board's and counts as nothing seen."""
    from clhbvs_ros.core.view_collector import Taken, ViewCollector
    poses = [pose(), pose(12, 0, 0), pose(12, 15, 0)]
    segs = schedule(poses, hold_s=1.0, move_s=0.8)
    hold2 = held(segs)[1]

    def board_points(q, t):
        tags = [0, 1, 2] if not (hold2[0] <= t < hold2[1] and int(t * 30) % 3) else [0, 2]
        pts = [np.r_[corners_of(q)[c] + 300 * k, 4 * k + c] for k in tags for c in range(4)]
        return np.array(pts)

    col = ViewCollector(ee_pose, 10, board=True)
    events, fi = [], 0
    end = segs[-1][1]
    frames = [k / 30.0 for k in range(int(end * 30) + 1)]
    for i in range(int(round(end * 1000)) + 1):
        t = i * 1e-3
        q, dq = state_at(segs, t)
        events += col.joint_state(t, q, dq)
        while fi < len(frames) and frames[fi] <= t + 1e-12:
            qf, _ = state_at(segs, frames[fi])
            events += col.corners(frames[fi], board_points(qf, frames[fi]))
            fi += 1
    taken = [e for e in events if isinstance(e, Taken)]
    assert len(taken) == 3, [col.status]
    ids = [e.view.point_ids().tolist() for e in taken]
    assert ids[0] == ids[2] == list(range(12))
    assert ids[1] == [0, 1, 2, 3, 8, 9, 10, 11]               # tag 1 seen in 1 frame of 3
    for e, q in zip(taken, poses):
        want = np.array([corners_of(q)[c] + 300 * k for k in (0, 1, 2) for c in range(4)])
        got = dict(zip(e.view.point_ids().tolist(), e.view.pixels))
        for i, uv in got.items():
            np.testing.assert_allclose(uv, want[i], atol=1e-6)
    one_tag = ViewCollector(ee_pose, 10, board=True)     # (4, 2) frames: not a board's
    still = schedule([poses[0]], hold_s=1.5)
    assert not [e for e in run(one_tag, still) if isinstance(e, Taken)]
    assert one_tag.status == "the arm is still but the board is not seen", one_tag.status
