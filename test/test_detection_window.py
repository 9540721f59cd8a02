"""feature_node's detection window (vision.tag_features): the corners of the whole
image, and what the whole image reports, on rendered frames."""

import os

import numpy as np
import pytest


@pytest.fixture(scope="module")
def frames():
    os.environ.setdefault("MUJOCO_GL", "egl")
    from clhbvs_ros.bench.bridge import render_frames
    return [f["gray"] for f in render_frames(6)]


def _extractors(**kw):
    from clhbvs_ros.vision.tag_features import TagFeatureExtractor
    return TagFeatureExtractor(window=False), TagFeatureExtractor(window=True, **kw)


def test_the_window_gives_the_whole_images_corners(frames):
    """A sequence: each rendered view, then moved by a few pixels and back (the tag's
    motion between frames); a new view is a jump, found in the whole image."""
    whole, win = _extractors()
    for gray in frames:
        for shift in ((0, 0), (5, 3), (-2, 6), (0, 0)):
            g = np.roll(gray, shift, axis=(0, 1))
            c, cw = whole.extract(g), win.extract(g)
            assert np.abs(cw - c).max() < 2e-3, shift
    assert win.counts["window"] >= 2 * len(frames), win.counts     # 17 of 24 here
    assert win.counts["full"] >= 1


def test_a_tag_that_left_the_window_is_found_in_the_whole_image(frames):
    whole, win = _extractors()
    gray = frames[0]
    win.extract(gray)
    moved = np.roll(gray, 150, axis=1)                  # 150 px: out of the window
    before = dict(win.counts)
    assert np.abs(win.extract(moved) - whole.extract(moved)).max() < 2e-3
    assert win.counts["full"] == before["full"] + 1     # the window was tried, then all


def test_a_second_tag_with_the_same_id_is_reported_within_full_frame_every(frames):
    from clhbvs_ros.vision.tag_features import FeatureError
    whole, win = _extractors(full_frame_every=3)
    gray = frames[0]
    one = np.hstack([gray, np.full_like(gray, 255)])
    two = np.hstack([gray, gray])
    with pytest.raises(FeatureError, match="2 candidates for tag id 0"):
        whole.extract(two)
    win.extract(one)
    failed_at = None
    for k in range(1, 6):
        try:
            win.extract(two)
        except FeatureError as exc:
            assert "2 candidates for tag id 0" in str(exc)
            failed_at = k
            break
    # frames 1 and 2 in the window around the first tag, frame 3 in the whole image
    assert failed_at == 3, failed_at
    # after the failure: the whole image until a tag is accepted again
    with pytest.raises(FeatureError, match="2 candidates"):
        win.extract(two)


def test_without_the_window_every_frame_is_searched_whole(frames):
    _, win = _extractors(full_frame_every=1)
    for gray in frames[:3]:
        win.extract(gray)
        win.extract(gray)
    assert win.counts == {"window": 0, "full": 6}
