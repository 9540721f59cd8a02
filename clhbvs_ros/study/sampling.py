"""The random part of a study's samples: the start q0 + dq0 and the initial estimate x_hat(0).

Sample ``i`` of seed ``S`` is drawn from ``numpy.random.SeedSequence([S, i])`` only, so it is
the same whatever the sample count, the worker count or the order runs finish in;
:func:`expand` pairs each sample's draw with every grid point (common random numbers).
"""

import functools
import math

import numpy as np

from .spec import run_id, scenario_from_text, StudyError

VIEW_MARGIN_PX = 20.0          # a drawn start keeps every tag corner this far inside the image
MAX_DRAWS = 10000


@functools.lru_cache(maxsize=4)
def _robot(model_path, ee_frame):
    from ..core.robot_model import RobotModel
    return RobotModel(model_path, ee_frame)


def camera_pose(sc, q):
    """(b_R_c, b_t_c, pixels of the corners, corners in front) of the camera at q."""
    from ..core.geometry import project
    from ..core.robot_model import CameraMount
    b_R_e, b_t_e = _robot(sc.model_path, sc.ee_frame).ee_pose(np.asarray(q, float))
    mount = CameraMount(sc.true_e_R_c, sc.true_e_t_c)     # the real camera's view
    b_R_c, b_t_c = mount.camera_in_world(b_R_e, b_t_e)
    c_x = (sc.corners_world - b_t_c) @ b_R_c          # rows: b_R_c^T (x - b_t_c)
    front = bool(np.all(c_x[:, 2] > 0.0))
    return b_R_c, b_t_c, project(sc.K, c_x) if front else None, front


def _in_view(sc, pixels, margin):
    W, H = sc.image_size
    return pixels is not None and bool(np.all(pixels >= margin) and
                                       np.all(pixels[:, 0] <= W - 1 - margin) and
                                       np.all(pixels[:, 1] <= H - 1 - margin))


def rotation_angle_deg(R):
    """Return the angle of the rotation matrix ``R`` [deg]."""
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))))


def draw_sample(study, sample):
    """Return the random part of sample ``sample``: dq0, x_hat0, noise seed and start metrics.

    Deterministic in (study.seed, sample) only (numpy SeedSequence), so a sample is the same
    whatever the sample count, the worker count or the order runs finish in.
    """
    sc = scenario_from_text(study.scenario_text, study.scenario_dir)
    ss = np.random.SeedSequence([study.seed, sample])
    rng = np.random.default_rng(ss)
    w = np.asarray(study.joint_half_width)
    _, _, p0, _ = camera_pose(sc, sc.q0)
    b_R_c0, b_t_c0, _, _ = camera_pose(sc, sc.q0)
    for attempt in range(1, MAX_DRAWS + 1):
        dq = rng.uniform(-w, w) if np.any(w > 0) else np.zeros(7)
        b_R_c, b_t_c, pix, _ = camera_pose(sc, sc.q0 + dq)
        if _in_view(sc, pix, VIEW_MARGIN_PX):
            break
    else:
        raise StudyError(f"study.draw.joint_perturbation_rad: no start with the tag in view "
                         f"in {MAX_DRAWS} draws of sample {sample} (width {w.tolist()})")
    if study.x_hat0_box is not None:
        lo, hi = (np.asarray(v) for v in study.x_hat0_box)
        x_hat0 = rng.uniform(lo, hi)
    else:
        x_hat0 = np.asarray(sc.x_hat0, float)
    return {"dq0": [float(v) for v in dq], "x_hat0": [float(v) for v in x_hat0],
            "noise_seed": int(ss.generate_state(1)[0]),
            "draw_attempts": attempt,
            "init_pos_offset_cm": float(100.0 * np.linalg.norm(b_t_c - b_t_c0)),
            "init_rot_offset_deg": rotation_angle_deg(b_R_c0.T @ b_R_c),
            "init_pixel_err_px": float(np.linalg.norm(pix - p0, axis=1).mean()),
            "x_hat0_err_m": float(np.linalg.norm(x_hat0 - sc.x_true))}


def expand(study, skip=()):
    """Return the run specs of ``study`` (sample-major), leaving out run ids in ``skip``."""
    specs = []
    for sample in range(study.samples):
        ids = [run_id(sample, c) for c in range(len(study.combos))]
        if all(i in skip for i in ids):
            continue
        draw = draw_sample(study, sample)
        for combo, (rid, factors) in enumerate(zip(ids, study.combos)):
            if rid not in skip:
                specs.append({"run_id": rid, "sample": sample, "combo": combo,
                              "factors": factors, "draw": draw})
    return specs
