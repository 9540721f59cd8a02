"""teach_reference writes the plane normal of a tilted tag right and refuses a bad pose."""

import os

import numpy as np
import pytest

from ros_helpers import Proc
from test_reference_normal import K, random_view


def _publish_until_exit(ros_node, proc, px, timeout=30.0):
    from geometry_msgs.msg import Point32, PolygonStamped
    from sensor_msgs.msg import CameraInfo
    from clhbvs_ros.nodes.qos import reliable
    from clhbvs_ros.nodes.stamps import seconds_stamp
    pub = ros_node.create_publisher(PolygonStamped, "/features/corners", reliable(10))
    info_pub = ros_node.create_publisher(CameraInfo, "/camera/color/camera_info", reliable(5))
    info = CameraInfo(width=640, height=480)
    info.k = K.ravel().tolist()
    k = 0
    import time
    end = time.monotonic() + timeout
    while proc.alive() and time.monotonic() < end:
        msg = PolygonStamped()
        msg.header.stamp = seconds_stamp(0.033 * k)
        msg.polygon.points = [Point32(x=float(u), y=float(v)) for u, v in px]
        info.header.stamp = msg.header.stamp
        info_pub.publish(info)
        pub.publish(msg)
        k += 1
        ros_node.spin(lambda: False, 0.03)
    return proc.p.wait(timeout=10)


@pytest.mark.parametrize("bad", [False, True])
def test_teach_reference_normal_of_a_tilted_tag(ros_node, tmp_path, bad):
    from clhbvs_ros.vision.reference import load_reference
    rng = np.random.default_rng(22)      # corners in a wrong order: 55 deg off here
    px, n_true = random_view(rng, 0.08, 30.0)
    if bad:
        px[2] += [8.0, -3.0]                 # a corner off: no square's pose fits
    out = tmp_path / "ref.yaml"
    proc = Proc("teach_reference", "-p", f"output:={out}", "-p", "tag_side_m:=0.08",
                "-p", "frames:=5", "-p", "name:=near", log_path=tmp_path / "teach.log")
    try:
        code = _publish_until_exit(ros_node, proc, px)
    finally:
        proc.stop()
    if bad:
        assert code == 1, proc.output()
        assert "reprojects" in proc.output() and not os.path.exists(out)
    else:
        assert code == 0, proc.output()
        ref = load_reference(str(out))
        assert ref.name == "near"
        assert np.degrees(np.arccos(ref.normal @ n_true)) < 0.01
