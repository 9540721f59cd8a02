"""The simulated camera (core.camera_model): lens distortion, noise, blur; bridge and offline."""

import numpy as np
import pytest

from conftest import PAPER_SCENARIO
from ros_helpers import Proc

K = np.array([[612.0, 0.0, 322.0], [0.0, 612.0, 234.0], [0.0, 0.0, 1.0]])


def _grid(n=41):
    return np.array([(u, v) for u in np.linspace(0, 639, n) for v in np.linspace(0, 479, n)])


@pytest.mark.parametrize("D", [(-0.12, 0.08, 0.0005, -0.0003, -0.02),
                               (0.05, -0.02, -0.001, 0.002, 0.0),
                               (-0.25, 0.1, 0.0, 0.0, -0.02)])
def test_distort_then_undistort_returns_the_pixel(D):
    from clhbvs_ros.core.camera_model import distort, undistort
    p = _grid()
    assert np.abs(undistort(K, D, distort(K, D, p)) - p).max() < 1e-6
    assert np.abs(distort(K, D, undistort(K, D, p)) - p).max() < 1e-6
    assert np.abs(distort(K, D, p) - p).max() > 1.0            # the lens does move them


def test_the_model_is_opencvs_plumb_bob():
    """distort = cv2.projectPoints with D; undistort = cv2.undistortPoints (its precision)."""
    import cv2
    from clhbvs_ros.core.camera_model import distort, REALISTIC_DISTORTION, undistort
    D = np.array(REALISTIC_DISTORTION)
    p = _grid(21)
    rays = np.column_stack([np.linalg.solve(K, np.vstack([p.T, np.ones(len(p))])).T])
    cv_d, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(distort(K, D, p) - cv_d.reshape(-1, 2)).max() < 1e-9
    cv_u = cv2.undistortPoints(p.reshape(-1, 1, 2), K, D, P=K).reshape(-1, 2)
    assert np.abs(undistort(K, D, p) - cv_u).max() < 1e-3


def test_remapped_render_puts_a_point_where_the_lens_images_it():
    """A bright dot at ideal pixel p appears at distort(p) in the image pipeline's output."""
    from clhbvs_ros.core.camera_model import CameraModel, distort, REALISTIC_DISTORTION
    cam = CameraModel(name="lens", distortion=np.array(REALISTIC_DISTORTION))
    apply = cam.image_pipeline(K, (640, 480))
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    for p in ([40.0, 30.0], [600.0, 450.0], [322.0, 234.0], [100.0, 400.0]):
        ideal = (250.0 * np.exp(-((u - p[0]) ** 2 + (v - p[1]) ** 2) / (2 * 2.0 ** 2)))
        out = apply(ideal.round().astype(np.uint8)).astype(float)
        w = out * (out > 20)
        c = np.array([(w * u).sum(), (w * v).sum()]) / w.sum()
        assert np.linalg.norm(c - distort(K, REALISTIC_DISTORTION, [p])[0]) < 0.15, (p, c)


def test_noise_has_its_sigma_and_the_ideal_camera_changes_nothing():
    from clhbvs_ros.core.camera_model import CameraModel, IDEAL_CAMERA
    img = np.full((480, 640), 128, np.uint8)
    noisy = CameraModel(name="n", noise_sigma=3.0).image_pipeline(K, (640, 480))(img)
    assert abs(float(noisy.astype(float).std()) - 3.0) < 0.1
    assert IDEAL_CAMERA.image_pipeline(K, (640, 480))(img) is img
    p = np.array([[10.0, 20.0]])
    assert IDEAL_CAMERA.measure_corners(K, p, np.random.default_rng(0)) is p


def test_offline_corners_are_distorted_noisy_and_undistorted():
    from clhbvs_ros.core.camera_model import distort, REALISTIC_CAMERA, undistort
    p = _grid(5)
    got = REALISTIC_CAMERA.measure_corners(K, p, np.random.default_rng(3))
    noise = np.random.default_rng(3).normal(0.0, REALISTIC_CAMERA.corner_noise_px, p.shape)
    D = REALISTIC_CAMERA.distortion
    assert np.abs(got - undistort(K, D, distort(K, D, p) + noise)).max() < 1e-9


def test_scenario_camera_section(tmp_path):
    import yaml
    from clhbvs_ros.core.scenario import load_scenario, ScenarioError
    with open(PAPER_SCENARIO) as f:
        data = yaml.safe_load(f)
    assert load_scenario(PAPER_SCENARIO).camera().is_ideal
    data["scenario"]["camera"]["model"] = "mine"
    data["scenario"]["camera"]["models"] = {"mine": {"noise_sigma": 1.5},
                                            "realistic": {"exposure_s": 0.02}}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load_scenario(str(path))
    assert sc.camera().noise_sigma == 1.5 and not sc.camera().distorted
    assert sc.camera("realistic").exposure_s == 0.02 and sc.camera("realistic").distorted
    for models, needle in (({"mine": {"noise": 1}}, "camera.models.mine.noise' is not a"),
                           ({"mine": {"noise_sigma": -1}}, "camera.models.mine.noise_sigma' "
                                                           "must be >= 0"),
                           ({"mine": {"distortion": [0.1]}}, "must be 5 finite"),
                           ({"mine": {"distortion": [-1.0, 0, 0, 0, 0]}}, "does not invert"),
                           ({"other": {}}, "camera model 'mine' is not defined")):
        data["scenario"]["camera"]["models"] = models
        path.write_text(yaml.safe_dump(data))
        with pytest.raises(ScenarioError, match=needle) as exc:
            load_scenario(str(path))
        assert "\n" not in str(exc.value)


def test_offline_simulator_cli_takes_the_camera(tmp_path):
    import json
    import subprocess
    import sys
    out = tmp_path / "m.json"
    bad = subprocess.run([sys.executable, "-m", "clhbvs_ros.simulate", "--duration", "0.1",
                          "--camera", "fisheye", "--metrics", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--camera: camera model 'fisheye' is not defined" in \
        bad.stderr and not out.exists()
    ok = subprocess.run([sys.executable, "-m", "clhbvs_ros.simulate", "--duration", "0.5",
                         "--camera", "realistic", "--metrics", str(out), "--quiet"],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(out.read_text())["controller"] == "cl"


def test_bridge_publishes_the_lens_in_camera_info_and_features_undistort(ros_node, tmp_path):
    """camera_model:=realistic: CameraInfo D is the lens; the distorted image's corners,
    undistorted with it (feature pipeline), sit on the true pinhole projections."""
    from geometry_msgs.msg import PolygonStamped
    from sensor_msgs.msg import CameraInfo, Image
    from clhbvs_ros.core.camera_model import REALISTIC_DISTORTION
    from clhbvs_ros.core.geometry import project
    from clhbvs_ros.vision.tag_features import TagFeatureExtractor
    bridge = Proc("sim_bridge", "-p", "mode:=realtime", "-p", "image_encoding:=mono8",
                  "-p", "camera_model:=realistic", log_path=tmp_path / "bridge.log")
    try:
        got = {"img": [], "info": [], "corners": []}
        ros_node.create_subscription(Image, "/camera/color/image_raw",
                                     lambda m: got["img"].append(m), 5)
        ros_node.create_subscription(CameraInfo, "/camera/color/camera_info",
                                     lambda m: got["info"].append(m), 5)
        ros_node.create_subscription(PolygonStamped, "/ground_truth/tag_corners",
                                     lambda m: got["corners"].append(m), 5)
        assert ros_node.spin(lambda: all(len(v) >= 2 for v in got.values()), 60.0), \
            bridge.output()
        info = got["info"][-1]
        assert info.distortion_model == "plumb_bob"
        assert np.allclose(info.d, REALISTIC_DISTORTION)
        truth = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in got["corners"]}
        img = next(m for m in reversed(got["img"])
                   if (m.header.stamp.sec, m.header.stamp.nanosec) in truth)
        gt = truth[(img.header.stamp.sec, img.header.stamp.nanosec)]
        c_x = np.array([[p.x, p.y, p.z] for p in gt.polygon.points])
        gray = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width)
        ex = TagFeatureExtractor()
        undistorted = ex.extract(gray, np.array(info.k).reshape(3, 3), np.array(info.d))
        raw = ex.extract(gray)
        err = np.linalg.norm(undistorted - project(K, c_x), axis=1).max()
        raw_err = np.linalg.norm(raw - project(K, c_x), axis=1).max()
        assert err < 0.5 < raw_err, (err, raw_err)
    finally:
        assert bridge.stop() == 0
