"""A 4-tag board next to the single tag: rotation and depth accuracy; figures printed.

Usage (environment of .venv/env.sh): ``python -m clhbvs_ros.bench.board [--frames N]
[--trials N] [--sim-s S]``

1. Rendered frames (the benchmark report's: 60 frames near the three references, joint
   offsets 0.03 rad std, seed 0): R_tilde and alpha of Q from the detected corners against
   the truth, the paper's tag (4 corners, config/reference_pose_<k>.yaml, the report's own
   frames and function) and the board of config/scenarios/board.yaml (16 corners,
   references taught from a rendered frame at each pose, normal from the board pose; the
   same draws, kept when all 16 corners are 5 px inside the image), both with the
   reference normal held fixed (homography_node's default).
2. Exact projections plus 0.3 px Gaussian noise (seeded), poses near the references:
   R_tilde and alpha errors per frame with 4 and with 16 points.
3. The offline simulator, 0.3 px noise, 30 Hz, ``--sim-s`` seconds to pose 1: |z - z_hat|
   at the end with Q measured alone (the tag) and Q through the board's homography.
"""

import argparse
import os
import sys
import time

import numpy as np


def _angle(R):
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def board_references(sc, phys, cam):
    """{pose: (pixels (N, 2), normal)} taught from one rendered frame at each reference."""
    import cv2
    from clhbvs_ros.vision.board_features import BoardFeatureExtractor, board_normal
    ext = BoardFeatureExtractor(sc.tag_family, sc.board.tag_ids)
    refs = {}
    for k in (1, 2, 3):
        q = sc.references[f"pose{k}"]
        c, ids = ext.extract(cv2.cvtColor(cam.render(q), cv2.COLOR_RGB2GRAY))
        if sorted(ids.tolist()) != list(range(sc.board.n_points)):
            raise RuntimeError(f"pose{k}: board not whole in the reference image ({ids})")
        px = c[np.argsort(ids)]
        refs[k] = (px, board_normal(px, sc.K, sc.board.points_board()))
    return refs


def rendered(n):
    """Section 1: per-frame errors of the tag and of the board on rendered frames."""
    import cv2
    from clhbvs_ros.core.board import estimate_board
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.lib.paths import config_path
    from clhbvs_ros.vision.board_features import BoardFeatureExtractor
    from sim_bridge.physics import BridgePhysics, CameraRenderer
    from .bridge import render_frames
    from .vision_accuracy import rotation_accuracy
    paper = load_scenario(config_path("scenarios", "paper.yaml"))
    frames = render_frames(n)
    (rot_tag, alpha_tag), _ = rotation_accuracy(paper, frames)
    sc = load_scenario(config_path("scenarios", "board.yaml"))
    phys = BridgePhysics(sc)
    cam = CameraRenderer(phys.model, *sc.image_size)
    refs = board_references(sc, phys, cam)
    ext = BoardFeatureExtractor(sc.tag_family, sc.board.tag_ids)
    # render_frames' draws (seed 0, 0.03 rad std), kept when all 16 corners are 5 px inside
    rng = np.random.default_rng(0)
    ref_q = [paper.references[f"pose{k}"] for k in (1, 2, 3)]
    rot, alpha, counts = [], [], []
    for k in range(n):
        while True:
            q = ref_q[k % 3] + rng.normal(0.0, 0.03, 7)
            phys.data.qpos[:] = q
            if phys.corners_in_view(margin_px=5.0):
                break
        phys.data.qpos[:] = q
        R_now = phys.camera_pose()[0].T.copy()
        z = phys.corners_in_camera()[:, 2].copy()
        phys.data.qpos[:] = ref_q[k % 3]
        R_ref = phys.camera_pose()[0].T.copy()
        z_ref = phys.corners_in_camera()[:, 2].copy()
        c, ids = ext.extract(cv2.cvtColor(cam.render(q), cv2.COLOR_RGB2GRAY))
        px, normal = refs[k % 3 + 1]
        meas = estimate_board(c, ids, px, sc.K, n_known=normal, n_prior=normal)
        rot.append(_angle(meas.result.R @ (R_now @ R_ref.T).T))
        fi = sc.feature_index
        alpha.append(abs(meas.points[fi, 2] - z_ref[fi] / z[fi]))
        counts.append(len(meas.used))
    cam.close()
    return (np.array(rot_tag), np.array(alpha_tag)), (np.array(rot), np.array(alpha)), counts


def noisy(trials, sigma=0.3, seed=1):
    """Section 2: exact projections + noise, 4 vs 16 points, the reference normal known."""
    from clhbvs_ros.core import homography as hg
    from clhbvs_ros.core.board import estimate_board
    from clhbvs_ros.core.geometry import project
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.lib.paths import config_path
    from sim_bridge.physics import BridgePhysics
    out = {}
    rng = np.random.default_rng(seed)
    for name in ("paper", "board"):
        sc = load_scenario(config_path("scenarios", f"{name}.yaml"))
        phys = BridgePhysics(sc)
        qrng = np.random.default_rng(0)
        rot, alpha = [], []
        for k in range(trials):
            ref_q = sc.references[f"pose{k % 3 + 1}"]
            q = ref_q + qrng.normal(0.0, 0.03, 7)
            phys.data.qpos[:] = ref_q
            c_r = phys.corners_in_camera()
            p_r, R_ref = project(sc.K, c_r), phys.camera_pose()[0].T.copy()
            nrm = np.cross(c_r[1] - c_r[0], c_r[3] - c_r[0])
            nrm /= np.linalg.norm(nrm)
            nrm = nrm if nrm @ c_r[0] > 0 else -nrm
            phys.data.qpos[:] = q
            c_x = phys.corners_in_camera()
            p = project(sc.K, c_x) + rng.normal(0.0, sigma, (len(c_x), 2))
            R_true = phys.camera_pose()[0].T @ R_ref.T
            fi = sc.feature_index
            if sc.board is None:
                res = hg.compute(p, p_r, sc.K, n_prior=nrm, n_known=nrm)
                a = res.alpha[fi]
            else:
                meas = estimate_board(p, np.arange(len(p)), p_r, sc.K, n_known=nrm,
                                      n_prior=nrm)
                res, a = meas.result, meas.points[fi, 2]
            rot.append(_angle(res.R @ R_true.T))
            alpha.append(abs(a - c_r[fi, 2] / c_x[fi, 2]))
        out[name] = (np.array(rot), np.array(alpha))
    return out


def depth(sim_s, sigma=0.3, seed=0):
    """Section 3: |z - z_hat| at the end of an offline run to pose 1 with pixel noise."""
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    from clhbvs_ros.core.scenario import load_scenario
    from clhbvs_ros.lib.paths import config_path
    out = {}
    for name in ("paper", "board"):
        sc = load_scenario(config_path("scenarios", f"{name}.yaml"))
        res = OfflineSimulation(sc, pixel_noise=sigma, seed=seed).run(sim_s)
        S = res.series
        last = np.flatnonzero(np.isfinite(S["z"]))[-1]
        out[name] = (abs(S["z"][last] - S["z_hat"][last]), float(S["z_crb"][last])
                     if "z_crb" in S else float("nan"))
    return out


def main(argv=None):
    """Run the three sections; print the figures."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.board")
    ap.add_argument("--frames", type=int, default=60, help="rendered frames")
    ap.add_argument("--trials", type=int, default=600, help="noisy synthetic frames")
    ap.add_argument("--sim-s", type=float, default=24.0, help="offline run length [s]")
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    (rt, at), (rb, ab), counts = rendered(args.frames)
    print(f"rendered frames ({args.frames}, detected corners vs truth, reference normal "
          f"held fixed):")
    print(f"  R_tilde  single tag (4 corners):  median {np.median(rt):.2e}, max "
          f"{rt.max():.2e} rad")
    print(f"  R_tilde  4-tag board ({min(counts)}-{max(counts)} corners): median "
          f"{np.median(rb):.2e}, max {rb.max():.2e} rad")
    print(f"  alpha_Q  single tag: median {np.median(at):.2e}, max {at.max():.2e}; board: "
          f"median {np.median(ab):.2e}, max {ab.max():.2e}")
    nz = noisy(args.trials)
    print(f"exact projections + 0.3 px noise ({args.trials} frames, seeded):")
    for name, label in (("paper", "single tag, 4 points"), ("board", "board, 16 points")):
        r, a = nz[name]
        print(f"  {label:22s} R_tilde RMS {np.sqrt(np.mean(r ** 2)):.2e}, max {r.max():.2e} "
              f"rad; alpha_Q RMS {np.sqrt(np.mean(a ** 2)):.2e}")
    if args.sim_s > 0:
        dz = depth(args.sim_s)
        print(f"offline simulator, 0.3 px noise, 30 Hz, {args.sim_s:g} s to pose 1: "
              f"|z - z_hat| single tag {dz['paper'][0] * 1e3:.3f} mm (Cramer-Rao bound of Q "
              f"alone {dz['paper'][1] * 1e3:.3f} mm), board {dz['board'][0] * 1e3:.3f} mm")
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}, "
          f"{time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
