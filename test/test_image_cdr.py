"""The camera path's direct CDR (lib.cdr) against rclpy, and the bridge's grey."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image

from clhbvs_ros.lib.cdr import CdrError
from clhbvs_ros.lib.cdr import ImageSerializer, parse_image


def _image(frame_id, h, w, encoding, ch, stamp=(7, 123456789)):
    data = (np.arange(h * w * ch) % 251).astype(np.uint8)
    m = Image()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id = frame_id
    m.height, m.width, m.encoding, m.step = h, w, encoding, w * ch
    m.data = data.tobytes()
    return m, data


@pytest.mark.parametrize("frame_id", ["", "c", "camera_color_optical_frame"])
@pytest.mark.parametrize("encoding,ch", [("mono8", 1), ("rgb8", 3), ("bgra8", 4)])
def test_image_bytes_match_rclpy_both_ways(frame_id, encoding, ch):
    for h, w in ((1, 0), (1, 1), (2, 3), (3, 5), (480, 640)):
        m, data = _image(frame_id, h, w, encoding, ch)
        mine = ImageSerializer(frame_id, h, w, encoding, w * ch).serialize(7, 123456789, data)
        ref = serialize_message(m)
        assert len(mine) == len(ref)                # (padding bytes of rclpy's are not set)
        assert deserialize_message(mine, Image) == m
        v = parse_image(ref)
        assert (v.sec, v.nanosec, v.frame_id, v.height, v.width, v.encoding, v.step) == \
            (7, 123456789, frame_id, h, w, encoding, w * ch)
        assert bytes(v.data) == data.tobytes() and v.data.readonly


def test_parse_image_reads_in_place_and_rejects_bad_bytes():
    m, _ = _image("cam", 4, 6, "rgb8", 3)
    buf = serialize_message(m)
    v = parse_image(buf)
    assert np.frombuffer(v.data, np.uint8).base is not None     # a view, not a copy
    for cut in (0, 3, 10, 20, 40, len(buf) - 1):
        with pytest.raises(CdrError):
            parse_image(buf[:cut])
    with pytest.raises(CdrError, match="encapsulation"):
        parse_image(b"\x07\x07" + buf[2:])
    with pytest.raises(ValueError, match="expected 72 bytes"):
        ImageSerializer("cam", 4, 6, "rgb8", 18).serialize(0, 0, b"\x00" * 71)


def test_mono8_camera_gives_feature_nodes_grey_of_rgb8(paper):
    """The demo renders mono8: the grey must be the one feature_node makes of rgb8."""
    from clhbvs_ros.vision.tag_features import image_to_gray
    from sim_bridge.physics import BridgePhysics, CameraRenderer, grey
    phys = BridgePhysics(paper)
    W, H = paper.image_size
    cam = CameraRenderer(phys.model, W, H)
    try:
        for k in range(3):
            rgb = cam.render(paper.q0 + 0.02 * k)
            expected = image_to_gray("rgb8", H, W, 3 * W, rgb.tobytes())
            np.testing.assert_array_equal(grey(rgb), expected)
            assert 0 < np.count_nonzero(expected < 60) < expected.size     # a tag in view
    finally:
        cam.close()
