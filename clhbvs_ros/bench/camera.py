"""What each effect of the realistic camera costs; figures printed, the ideal camera in the run.

Usage (environment of .venv/env.sh): ``python -m clhbvs_ros.bench.camera [--frames N]
[--duration S] [--speed RAD_S]``

Cameras: ``ideal`` (the paper's pinhole), then the built-in ``realistic`` camera's effects
alone (``distortion``, ``noise``, ``blur``) and together (``realistic``), core.camera_model.

* Rendered (what the bridge publishes and feature_node measures): N frames of the paper's
  scene near its three references, the arm moving at joint speeds of N(0, speed) rad/s
  during the exposure (renders at its start, middle and end averaged, as the bridge does),
  the image through the camera's lens and sensor, the tag detected and undistorted with D.
  Corner error [px]: detected vs the true pinhole projection at the capture stamp (end of
  the exposure); R_tilde error [rad]: the homography's rotation (core.homography) to the
  reference vs the truth. The sensor noise's corner-equivalent is measured here
  (``corner px per grey level``, the constant core.camera_model.CORNER_PX_PER_GREY).
* Offline closed loop (core.offline_sim, the pixel-displacement model of the same camera):
  the paper's first segment (CL-HBVS, torque limits and latency compensation off, ideal
  plant), |z - z_hat| [mm] and the true pixel error [px] of Q at the end.
"""

import argparse
import time

import numpy as np

VARIANTS = ("ideal", "distortion", "noise", "blur", "realistic")


def cameras():
    """Return name -> CameraModel: the ideal camera, each realistic effect alone, all."""
    from dataclasses import replace
    from clhbvs_ros.core.camera_model import IDEAL_CAMERA, REALISTIC_CAMERA as R
    return {"ideal": IDEAL_CAMERA,
            "distortion": replace(IDEAL_CAMERA, name="distortion", distortion=R.distortion),
            "noise": replace(IDEAL_CAMERA, name="noise", noise_sigma=R.noise_sigma),
            "blur": replace(IDEAL_CAMERA, name="blur", exposure_s=R.exposure_s),
            "realistic": R}


def rendered(sc, cams, n_frames, speed, seed=0):
    """Per camera: (median, max) corner error [px], median R_tilde error [rad]."""
    import cv2
    from clhbvs_ros.core.geometry import project, rotation_error
    from clhbvs_ros.core.homography import HomographyError, HomographyTracker
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    from clhbvs_ros.vision.tag_features import FeatureError, TagFeatureExtractor
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    phys = BridgePhysics(sc)
    render = CameraRenderer(phys.model, *sc.image_size)
    sim = OfflineSimulation(sc)
    refs = [sim.teach(name, sc.references[name]) for name in sorted(sc.references)[:3]]
    rng = np.random.default_rng(seed)
    shots = []                                     # (ref, q at the end, dq)
    while len(shots) < n_frames:
        ref = refs[len(shots) % len(refs)]
        q = ref.q + rng.normal(0.0, 0.03, 7)
        phys.data.qpos[:] = q
        if phys.corners_in_view(margin_px=30.0):
            shots.append((ref, q, rng.normal(0.0, speed, 7)))
    truth = []
    for ref, q, _ in shots:
        phys.data.qpos[:] = q
        b_R_c = phys.camera_pose()[0]
        truth.append((project(sc.K, phys.corners_in_camera()), b_R_c.T @ ref.c_R_b.T))
    out = {}
    for name, cam in cams.items():
        apply = cam.image_pipeline(sc.K, sc.image_size, seed=seed)
        ex = TagFeatureExtractor(sc.tag_family, sc.tag_id)
        D = cam.distortion if cam.distorted else None
        c_err, r_err, missed = [], [], 0
        for (ref, q, dq), (p_true, R_true) in zip(shots, truth):
            instants = [q - dq * cam.exposure_s * f for f in (1.0, 0.5, 0.0)] \
                if cam.exposure_s else [q]
            acc = sum(render.render(qi).astype(np.float32) for qi in instants)
            img = (acc / len(instants)).round().astype(np.uint8)
            gray = apply(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
            try:
                p = ex.extract(gray, sc.K, D)
                R = HomographyTracker(sc.K, ref.p_r, ref.n_r).update(p, R_prior=R_true).R
            except (FeatureError, HomographyError):
                missed += 1
                continue
            c_err.append(np.linalg.norm(p - p_true, axis=1).max())
            r_err.append(np.linalg.norm(rotation_error(R @ R_true.T)))
        out[name] = (float(np.median(c_err)), float(np.max(c_err)), float(np.median(r_err)),
                     missed)
    render.close()
    return out


def noise_gain(sc, sigma=4.0, n=30, seed=1):
    """Corner standard deviation [px] per grey level of sensor noise (static frames)."""
    import cv2
    from clhbvs_ros.core.camera_model import CameraModel
    from clhbvs_ros.vision.tag_features import TagFeatureExtractor
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    phys = BridgePhysics(sc)
    render = CameraRenderer(phys.model, *sc.image_size)
    ex = TagFeatureExtractor(sc.tag_family, sc.tag_id)
    rng = np.random.default_rng(seed)
    dev = []
    for name in sorted(sc.references)[:3]:
        q = sc.references[name] + rng.normal(0.0, 0.02, 7)
        gray = cv2.cvtColor(render.render(q), cv2.COLOR_RGB2GRAY)
        clean = ex.extract(gray)
        noisy = CameraModel(name="n", noise_sigma=sigma)
        apply = noisy.image_pipeline(sc.K, sc.image_size, seed=seed)
        dev += [ex.extract(apply(gray)) - clean for _ in range(n)]
    render.close()
    return float(np.std(np.array(dev))) / sigma


def closed_loop(sc, cams, duration):
    """Per camera: |z - z_hat| [mm] and the true pixel error of Q [px] at the end."""
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    out = {}
    for name, cam in cams.items():
        res = OfflineSimulation(sc, "cl", camera=cam, seed=0).run(duration)
        S = res.series
        i = int(np.flatnonzero(np.isfinite(S["z_hat"]))[-1])
        out[name] = (1e3 * abs(float(S["z"][i] - S["z_hat"][i])),
                     float(np.hypot(S["u_err_true"][i], S["v_err_true"][i])))
    return out


def main(argv=None):
    """Run the measurements; print the figures."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.camera")
    ap.add_argument("--frames", type=int, default=30, help="rendered frames per camera")
    ap.add_argument("--duration", type=float, default=24.0,
                    help="offline closed-loop run [s] (the paper's first segment: 24)")
    ap.add_argument("--speed", type=float, default=0.1,
                    help="joint speed std during the exposure [rad/s]")
    ap.add_argument("--skip-closed-loop", action="store_true")
    args = ap.parse_args(argv)
    from clhbvs_ros.core.camera_model import CORNER_PX_PER_GREY, REALISTIC_CAMERA
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.lib.paths import config_path
    sc = load_scenario(config_path("scenarios", "paper.yaml"))
    cams = cameras()
    R = REALISTIC_CAMERA
    print(f"realistic camera: D = {R.distortion.tolist()}, noise {R.noise_sigma} grey levels, "
          f"exposure {1e3 * R.exposure_s:g} ms; paper's scene")
    t0 = time.perf_counter()
    gain = noise_gain(sc)
    print(f"sensor noise -> corners: {gain:.4f} px per grey level (core.camera_model uses "
          f"{CORNER_PX_PER_GREY})")
    rend = rendered(sc, cams, args.frames, args.speed)
    loop = {} if args.skip_closed_loop else closed_loop(sc, cams, args.duration)
    print(f"\nrendered: {args.frames} frames near poses 1-3, joint speed N(0, {args.speed}) "
          f"rad/s; offline closed loop: CL-HBVS, {args.duration:g} s")
    print(f"{'camera':<11} {'corner px med':>13} {'corner px max':>13} {'R_tilde rad':>11} "
          f"{'missed':>6} {'|z-z_hat| mm':>12} {'pixel err px':>12}")
    for name in cams:
        med, mx, rot, missed = rend[name]
        z, px = loop.get(name, (np.nan, np.nan))
        print(f"{name:<11} {med:13.3f} {mx:13.3f} {rot:11.2e} {missed:6d} {z:12.4f} {px:12.4f}")
    print(f"\n{time.perf_counter() - t0:.0f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
