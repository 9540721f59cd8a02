"""Benchmarks of the bridge; prints figures next to their goals.

Usage (environment of .venv/env.sh): ``python -m clhbvs_ros.bench.bridge [--seconds S]``

* render time of one 640x480 frame (no shadows, no MSAA);
* free-run real-time factor of the bridge process with the camera at 30 Hz: physics,
  /joint_states, /clock and images published as fast as the machine allows (goal >= 1.0,
  i.e. the realtime mode can keep the wall clock);
* lockstep steps per second with a trivial controller in another process (answers each
  joint state with zero torques).
"""

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from clhbvs_ros.lib.procs import stop_process

# <repository>/install/clhbvs_ros/lib/clhbvs_ros (this file is <repository>/clhbvs_ros/bench/)
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
_LIB = os.path.join(_ROOT, "install", "clhbvs_ros", "lib", "clhbvs_ros")


def bench_render(n=60):
    """Median and p99 render time [ms] of the eye-in-hand camera."""
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.lib.paths import config_path
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    sc = load_scenario(config_path("scenarios", "paper.yaml"))
    phys = BridgePhysics(sc)
    cam = CameraRenderer(phys.model, *sc.image_size)
    cam.render(sc.q0)
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        cam.render(sc.q0 + 0.001 * k)
        times.append(time.perf_counter() - t0)
    cam.close()
    return float(np.median(times) * 1e3), float(np.percentile(times, 99) * 1e3)


def render_frames(n=40, seed=0):
    """Render frames near the three reference poses, with their ground truth.

    Returns a list of dicts: ``gray`` (H, W) uint8, ``truth`` (4, 2) true pixels of
    Q1..Q4, ``c_R_b`` (3, 3) true camera orientation, ``z`` (4,) true corner depths [m],
    ``reference`` (1..3) the pose the frame is near (joint offsets of 0.03 rad std, drawn
    again until the tag is 5 px inside the image), and
    ``ref_c_R_b``, ``ref_z`` the same truth at that reference pose.
    """
    import cv2
    from clhbvs_ros.core.geometry import project
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.lib.paths import config_path
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    sc = load_scenario(config_path("scenarios", "paper.yaml"))
    phys = BridgePhysics(sc)
    cam = CameraRenderer(phys.model, *sc.image_size)
    rng = np.random.default_rng(seed)
    refs = [sc.references[f"pose{k}"] for k in (1, 2, 3)]

    def truth_at(q):
        phys.data.qpos[:] = q
        c_x = phys.corners_in_camera()
        return project(sc.K, c_x), phys.camera_pose()[0].T.copy(), c_x[:, 2].copy()

    ref_truth = [truth_at(q) for q in refs]
    frames = []
    for k in range(n):
        while True:                       # the whole tag in view, 5 px from the border
            q = refs[k % 3] + rng.normal(0.0, 0.03, 7)
            phys.data.qpos[:] = q
            if phys.corners_in_view(margin_px=5.0):
                break
        truth, c_R_b, z = truth_at(q)
        gray = cv2.cvtColor(cam.render(q), cv2.COLOR_RGB2GRAY)
        frames.append({"gray": gray, "truth": truth, "c_R_b": c_R_b, "z": z,
                       "reference": k % 3 + 1, "ref_c_R_b": ref_truth[k % 3][1],
                       "ref_z": ref_truth[k % 3][2]})
    cam.close()
    return frames


def bench_detection(n=40, frames=None):
    """Time the tag detectors and measure their corner error on rendered frames.

    Returns ``({name: (ms p50, mean corner error px, frames found, ms p99)}, n)``.
    """
    import apriltag
    import cv2
    if frames is None:
        frames = render_frames(n)
    n = len(frames)
    det = apriltag.apriltag("tag36h11")
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)

    def aruco(method):
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = method
        d = cv2.aruco.ArucoDetector(dictionary, params)

        def run(gray):
            corners, ids, _ = d.detectMarkers(gray)
            if ids is None or len(ids) != 1:
                return None
            c = corners[0].reshape(4, 2)
            return c[[1, 0, 3, 2]]                 # Q1..Q4 in cv2's order on this texture
        return run

    def apriltag_run(gray):
        found = [d for d in det.detect(gray) if d["hamming"] == 0]
        return np.array(found[0]["lb-rb-rt-lt"]) - 0.5 if len(found) == 1 else None

    results = {}
    for name, fn in (("apriltag-python (AprilTag 3)", apriltag_run),
                     ("cv2.aruco SUBPIX", aruco(cv2.aruco.CORNER_REFINE_SUBPIX)),
                     ("cv2.aruco APRILTAG", aruco(cv2.aruco.CORNER_REFINE_APRILTAG))):
        times, errors, found = [], [], 0
        for f in frames:
            gray, truth = f["gray"], f["truth"]
            t0 = time.perf_counter()
            c = fn(gray)
            times.append(time.perf_counter() - t0)
            if c is not None:
                found += 1
                errors.append(np.linalg.norm(c - truth, axis=1).mean())
        results[name] = (float(np.median(times) * 1e3), float(np.mean(errors)) if errors else
                         float("nan"), found, float(np.percentile(times, 99) * 1e3))
    return results, n


def bench_window(frames=None, n=40, shift_px=6):
    """feature_node's detection window against the whole image, on rendered frames.

    Each frame is detected in the whole image, then in the window that the previous frame's
    corners give - the frame's own corners moved by ``shift_px`` (the tag's motion between
    frames). Returns ``(whole ms p50, window ms p50, max corner difference px, frames
    detected in the window, n)``.
    """
    from clhbvs_ros.vision.tag_features import TagFeatureExtractor
    if frames is None:
        frames = render_frames(n)
    whole, window = TagFeatureExtractor(window=False), TagFeatureExtractor(window=True)
    t_whole, t_window, diff = [], [], 0.0
    for f in frames:
        t0 = time.perf_counter()
        c = whole.extract(f["gray"])
        t_whole.append(time.perf_counter() - t0)
        window.last_corners, window._windowed = c + shift_px, 0
        t0 = time.perf_counter()
        cw = window.extract(f["gray"])
        t_window.append(time.perf_counter() - t0)
        diff = max(diff, float(np.abs(cw - c).max()))
    return (float(np.median(t_whole) * 1e3), float(np.median(t_window) * 1e3), diff,
            window.counts["window"], len(frames))


def _bridge(mode, log):
    exe = os.environ.get("CLHBVS_SIM_BRIDGE", os.path.join(_LIB, "sim_bridge"))
    return subprocess.Popen([exe, "--ros-args", "-p", f"mode:={mode}"], stdout=log,
                            stderr=subprocess.STDOUT)


def _measure(mode, seconds, answer):
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = Node("bridge_bench")
    state = {"js": [], "img": 0}
    pub = node.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
    zero = Float64MultiArray(data=[0.0] * 7)

    def on_js(msg):
        state["js"].append((time.monotonic(), msg.header.stamp.sec
                            + 1e-9 * msg.header.stamp.nanosec))
        if answer:
            pub.publish(zero)

    node.create_subscription(JointState, "/joint_states", on_js, 1000)
    node.create_subscription(Image, "/camera/color/image_raw",
                             lambda m: state.__setitem__("img", state["img"] + 1), 5)
    with open(os.devnull, "w") as log:
        proc = _bridge(mode, log)
        try:
            end = time.monotonic() + 30.0
            while not state["js"] and time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
            t_start = time.monotonic()
            n0, img0 = len(state["js"]), state["img"]
            while time.monotonic() - t_start < seconds:
                rclpy.spin_once(node, timeout_sec=0.01)
        finally:
            stop_process(proc)
    js = state["js"][n0:]
    node.destroy_node()
    rclpy.shutdown()
    if len(js) < 2:
        return None
    wall = js[-1][0] - js[0][0]
    sim = js[-1][1] - js[0][1]
    return {"rtf": sim / wall, "steps_per_s": (len(js) - 1) / wall,
            "images_per_s": (state["img"] - img0) / seconds}


def main(argv=None):
    """Run the three benchmarks and print one line each."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.bridge")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each ROS run")
    args = ap.parse_args(argv)
    p50, p99 = bench_render()
    print(f"render 640x480: p50 {p50:.1f} ms, p99 {p99:.1f} ms")
    det, n = bench_detection()
    for name, (ms, err, found, _) in det.items():
        print(f"tag detection, {name}: {ms:.2f} ms/frame, mean corner error {err:.3f} px, "
              f"found in {found}/{n} rendered frames")
    whole, win, diff, in_window, n = bench_window()
    print(f"feature_node's detection window: {win:.2f} ms/frame vs {whole:.2f} in the whole "
          f"image ({win / whole:.2f}x), corners within {diff:.1e} px of the whole image's, "
          f"{in_window}/{n} frames found in the window (tag moved 6 px)")
    free = _measure("freerun", args.seconds, answer=False)
    if free is None:
        print("free-run: no joint states received")
        return 1
    print(f"free-run with 30 Hz camera: real-time factor {free['rtf']:.2f} "
          f"({free['steps_per_s']:.0f} steps/s received, {free['images_per_s']:.0f} images per "
          f"wall s)   [goal >= 1.0]")
    lock = _measure("lockstep", args.seconds, answer=True)
    if lock is None:
        print("lockstep: no joint states received")
        return 1
    print(f"lockstep with a trivial controller process: {lock['steps_per_s']:.0f} steps/s "
          f"(real-time factor {lock['rtf']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
