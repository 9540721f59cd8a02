"""Remark 4 scene and markers through ROS: a short lockstep demo with learning_law ie_hold."""

import json
import os
import subprocess

import numpy as np

from conftest import ROOT
from ros_helpers import domain_id, our_processes
from test_recorder_and_demo import _read


def test_demo_publishes_the_scene_and_markers_in_the_base_frame(tmp_path):
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import PolygonStamped, PoseStamped, Vector3Stamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray, String
    from visualization_msgs.msg import MarkerArray
    out = tmp_path / "demo"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()))
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "demo_sim.sh"), "--duration", "7",
                        "--learning-law", "ie_hold", "--out", str(out)], capture_output=True,
                       text=True, env=env, timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    msgs = _read(out / "bag")

    def des(topic, cls):
        return [deserialize_message(raw, cls) for _, _, raw in msgs.get(topic, [])]

    def t(m):
        return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
    truth = np.array(json.loads(des("/ground_truth/scenario", String)[0].data)["corners_world"])
    ie = [t(m) for m in des("/clhbvs/scalars", JointState)
          if dict(zip(m.name, m.position))["psi_frozen"] > 0.5]
    assert ie, "IE never reached"
    corners = des("/clhbvs/scene/corners", PolygonStamped)
    assert corners and all(m.header.frame_id == "panda_link0" for m in corners)
    after = [m for m in corners if t(m) >= ie[0]]
    assert len(after) > 30                                       # 30 Hz for ~3 s
    err = [np.linalg.norm(np.array([[p.x, p.y, p.z] for p in m.polygon.points]) - truth,
                          axis=1).max() for m in after]
    assert max(err) < 1e-3, max(err)                             # every corner within 1 mm
    normals = des("/clhbvs/scene/plane_normal", Vector3Stamped)
    offsets = des("/clhbvs/scene/plane_offset", Float64)
    assert len(normals) == len(offsets) == len(corners)
    n = np.array([normals[-1].vector.x, normals[-1].vector.y, normals[-1].vector.z])
    assert abs(abs(n[2]) - 1.0) < 1e-3                           # the table is horizontal
    assert np.allclose(truth @ n, offsets[-1].data, atol=1e-3)
    # markers: base frame, the estimated and the true tag, the camera at its true pose
    arrays = des("/clhbvs/markers", MarkerArray)
    assert 8 <= len(arrays) <= 7 * 5 + 1                         # <= 5 Hz of sim time
    last = arrays[-1]
    assert all(m.header.frame_id == "panda_link0" for m in last.markers)
    by = {(m.ns, m.id): m for m in last.markers}
    assert {"estimated_tag", "b_x_hat", "b_x_hat_uncertainty", "true_tag", "camera"} <= \
        {ns for ns, _ in by}
    true_quad = np.array([[p.x, p.y, p.z] for p in by["true_tag", 0].points])
    assert np.allclose(true_quad[:4], truth)
    poses = des("/ground_truth/camera_pose", PoseStamped)
    i = int(np.argmin([abs(t(p) - t(by["camera", 0])) for p in poses]))
    cam = by["camera", 0].points[0]
    gt = poses[i].pose.position
    assert abs(t(poses[i]) - t(by["camera", 0])) < 0.002
    assert np.linalg.norm([cam.x - gt.x, cam.y - gt.y, cam.z - gt.z]) < 2e-3
    # the demo's table has the corners
    assert "Remark 4 reconstruction of the tag's corners" in (out / "table.md").read_text()
    tau = np.array([deserialize_message(raw, Float64MultiArray).data
                    for _, _, raw in msgs["/effort_controller/commands"]])
    assert np.all(np.abs(tau) <= np.array([87, 87, 87, 87, 12, 12, 12]) + 1e-9)
    assert our_processes() == []
