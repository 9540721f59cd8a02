"""Accuracy against the truth and against the peers.

The homography decomposition under pixel noise (ours vs OpenCV's), R_tilde / alpha_1 from
the node's detector on rendered frames, and the ViSP harness (bench/visp/visp_bench.cpp).
Used by
:mod:`clhbvs_ros.bench.report` and :mod:`clhbvs_ros.bench.board`.
"""

import os
import subprocess
import tempfile

import numpy as np


def homography_accuracy(sc, n):
    """Median rotation error of ours and OpenCV's decomposition under pixel noise.

    The current views are the scenario's reference poses seen from each other (large
    motions), with the true pixels perturbed by Gaussian noise. OpenCV returns up to four
    solutions; it is credited with the closest to the truth (an oracle choice), ours
    selects with the reference's plane normal as it does at run time.
    """
    import cv2
    from clhbvs_ros.core import homography as hg
    from clhbvs_ros.core.offline_sim import OfflineSimulation
    sim = OfflineSimulation(sc, "cl")
    refs = list(sim.references.values())
    rng = np.random.default_rng(2)
    out = []
    for sigma in (0.1, 0.3, 1.0):
        ours, theirs = [], []
        for i in range(n):
            a, b = refs[i % len(refs)], refs[(i + 1) % len(refs)]
            R_true = b.c_R_b @ a.c_R_b.T
            p = b.p_r + rng.normal(0.0, sigma, b.p_r.shape)
            p_r = a.p_r + rng.normal(0.0, sigma, a.p_r.shape)
            res = hg.compute(p, p_r, sc.K, n_prior=a.n_r)
            ours.append(_angle(res.R @ R_true.T))
            G, _ = cv2.findHomography(p_r, p, 0)
            _, Rs, _, _ = cv2.decomposeHomographyMat(G, sc.K)
            theirs.append(min(_angle(R @ R_true.T) for R in Rs))
        out.append((sigma, float(np.median(ours)), float(np.median(theirs))))
    return out


def _angle(R):
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def rotation_accuracy(sc, frames):
    """R_tilde and alpha_1 errors from the node's detector on rendered frames.

    Each frame is compared with the taught reference file of the pose it is near
    (config/reference_pose_<k>.yaml), as homography_node does. Returns
    ``((rot, alpha), (rot0, alpha0))``: with the file's plane normal held fixed (the
    node's default) and with the plain decomposition, from one detection per frame.
    """
    from clhbvs_ros.core import homography as hg
    from clhbvs_ros.lib.paths import config_path
    from clhbvs_ros.vision.reference import load_reference
    from clhbvs_ros.vision.tag_features import TagFeatureExtractor
    ext = TagFeatureExtractor()
    refs = {k: load_reference(config_path(f"reference_pose_{k}.yaml")) for k in (1, 2, 3)}
    errors = {True: ([], []), False: ([], [])}
    fi = sc.feature_index
    for f in frames:
        ref = refs[f["reference"]]
        p = ext.extract(f["gray"], sc.K)
        R_true = f["c_R_b"] @ f["ref_c_R_b"].T
        for known, (rot, alpha) in errors.items():
            res = hg.compute(p, ref.pixels, sc.K, n_prior=ref.normal,
                             n_known=ref.normal if known else None)
            rot.append(_angle(res.R @ R_true.T))
            alpha.append(abs(res.alpha[fi] - f["ref_z"][fi] / f["z"][fi]))
    return tuple(tuple(np.array(v) for v in errors[k]) for k in (True, False))


def run_visp(exe, frames, sc, n_sets):
    """Write the frames and point sets for the ViSP harness, run it, parse its figures."""
    import cv2
    if not exe:
        return {"note": "skipped: the harness was not built (needs Debian's libvisp-dev: "
                        "apt-get install libvisp-dev, then bash scripts/bench.sh)"}
    with tempfile.TemporaryDirectory(prefix="clhbvs_visp_") as d:
        with open(os.path.join(d, "frames.txt"), "w", encoding="utf-8") as f:
            for i, fr in enumerate(frames):
                name = f"frame_{i:03d}.pgm"
                cv2.imwrite(os.path.join(d, name), fr["gray"])
                f.write(name + " " + " ".join(f"{v:.6f}" for v in fr["truth"].ravel()) + "\n")
        p_r = np.array([[332.9, 258.9], [304.3, 103.3], [142.7, 119.9], [175.2, 291.9]])
        rng = np.random.default_rng(1)
        with open(os.path.join(d, "homography.txt"), "w", encoding="utf-8") as f:
            f.write(" ".join(f"{v:.9g}" for v in sc.K.ravel()) + "\n")
            for _ in range(n_sets):
                p = p_r + rng.normal(0.0, 5.0, p_r.shape)
                f.write(" ".join(f"{v:.9g}" for v in np.concatenate([p_r.ravel(), p.ravel()]))
                        + "\n")
        r = subprocess.run([exe, d], capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise RuntimeError(f"{exe} exited {r.returncode}: {r.stderr.strip()[:200]}")
    out = {}
    for line in r.stdout.splitlines():
        key, *vals = line.split()
        out[key] = vals if key == "visp_version" else [float(v) for v in vals]
    return out
