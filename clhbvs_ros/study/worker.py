"""What a Dask worker runs: one closed loop of a study, returned as its results.csv row.

:func:`run_one` builds the run's scenario (the sample's draw, the grid point's gains and
options, a calibration error the controller believes), runs the offline simulator and
measures it; a run that raises, goes non-finite or makes MuJoCo unstable is a row with
status ``error`` and the message, never a lost study.
"""

import json
import math
import os
import socket
import time

import numpy as np

from .sampling import camera_pose, rotation_angle_deg
from .spec import DRAW_COLUMNS, GAIN_KEYS, parse_calibration_error, scenario_from_text, \
    SIM_OPTIONS

#: fixed directions of the perturbations (unit vectors): the hand-eye rotation's axis in the
#: camera frame, the translation's direction in the flange frame
CALIBRATION_AXIS = np.array([1.0, -1.0, 0.5]) / 1.5
CALIBRATION_DIRECTION = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)


def perturb_calibration(sc, level):
    """Return ``sc`` whose controller believes a wrong hand-eye / K; the plant keeps the truth.

    ``rotation_deg``: e_R_c of the belief is the true one turned by that angle about
    CALIBRATION_AXIS (camera frame); ``translation_mm``: e_t_c moved along
    CALIBRATION_DIRECTION (flange frame); ``K_pct``: both focal lengths scaled by
    1 + K_pct / 100.
    """
    from dataclasses import replace
    err = parse_calibration_error(level)
    if not err:
        return sc
    a = CALIBRATION_AXIS / np.linalg.norm(CALIBRATION_AXIS)
    th = math.radians(err.get("rotation_deg", 0.0))
    A = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    R = np.eye(3) + math.sin(th) * A + (1.0 - math.cos(th)) * A @ A     # Rodrigues
    K = sc.true_K.copy()
    K[0, 0] *= 1.0 + err.get("K_pct", 0.0) / 100.0
    K[1, 1] *= 1.0 + err.get("K_pct", 0.0) / 100.0
    return replace(sc, e_R_c=sc.true_e_R_c @ R,
                   e_t_c=sc.true_e_t_c + 1e-3 * err.get("translation_mm", 0.0)
                   * CALIBRATION_DIRECTION, K=K, true_e_R_c=sc.true_e_R_c,
                   true_e_t_c=sc.true_e_t_c, true_K=sc.true_K)


def _first_time_below(t, err, threshold):
    """First time after which err stays below threshold until the end (None: never)."""
    bad = np.where(~(err < threshold))[0]
    if bad.size == 0:
        return 0.0
    if bad[-1] + 1 >= t.size:
        return None
    return float(t[bad[-1] + 1])


def run_one(spec, scenario_text, scenario_dir, duration, fixed):
    """Run one closed loop; return its results row (never raises for a failing run)."""
    from dataclasses import replace
    from ..core.offline_sim import OfflineSimulation
    wall0 = time.perf_counter()
    row = {"run_id": spec["run_id"], "sample": spec["sample"], "combo": spec["combo"]}
    for key, value in spec["factors"].items():
        row[key] = json.dumps(value) if isinstance(value, list) else value
    d = spec["draw"]
    for key in DRAW_COLUMNS:
        row[key] = json.dumps(d[key]) if isinstance(d[key], list) else d[key]
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    try:
        sc = scenario_from_text(scenario_text, scenario_dir)
        opts = {**fixed, **spec["factors"]}
        gains = replace(sc.gains, **{k: (np.asarray(v, float) if isinstance(v, list) else
                                         float(v)) for k, v in opts.items() if k in GAIN_KEYS})
        sc = replace(sc, q0=sc.q0 + np.asarray(d["dq0"]), x_hat0=np.asarray(d["x_hat0"]),
                     gains=gains)
        if "calibration_error" in opts:
            sc = perturb_calibration(sc, opts["calibration_error"])
        kwargs = {SIM_OPTIONS[k]: v for k, v in opts.items() if k in SIM_OPTIONS}
        if "plant" in kwargs:                       # a name of the scenario's plants
            kwargs["plant"] = sc.plant(kwargs["plant"])
        sim = OfflineSimulation(sc, opts["controller"], seed=d["noise_seed"], **kwargs)
        res = sim.run(duration)
        row.update(_run_metrics(sim, sc, res))
    except Exception as exc:                     # a failing run is a row, not a lost study
        row.update({"status": "error", "error": f"{type(exc).__name__}: {exc}"[:500]})
    row["wall_s"] = time.perf_counter() - wall0
    return row


def _run_metrics(sim, sc, res):
    S, t, m = res.series, res.t, res.metrics
    ref = sim.references[sc.sequence[0]]
    first = t < sc.switch_period_s
    t, S = t[first], {k: v[first] for k, v in S.items()}
    # camera pose error w.r.t. the reference camera (from the recorded joint positions)
    b_R_cr = ref.c_R_b.T
    b_t_cr = -(ref.c_R_b.T @ ref.c_t_b)
    pos = np.empty(t.size)
    rot = np.empty(t.size)
    for i, q in enumerate(S["q"]):
        b_R_c, b_t_c, _, _ = camera_pose(sc, q)
        pos[i] = np.linalg.norm(b_t_c - b_t_cr)
        rot[i] = rotation_angle_deg(b_R_cr.T @ b_R_c)
    img = np.maximum.reduce([np.abs(S["u_err"]), np.abs(S["v_err"]),
                             100.0 * np.abs(np.log(S["alpha"])), 100.0 * S["rot_err"]])
    t_1px = _first_time_below(t, img, 1.0)
    t_1cm = _first_time_below(t, pos, 0.01)
    pix = float(math.hypot(S["u_err"][-1], S["v_err"][-1]))
    out = {"status": "ok", "error": "", "t_1px_s": t_1px, "t_1cm_s": t_1cm,
           "converged": t_1px is not None and t_1cm is not None,
           "final_pixel_err_px": pix, "final_pos_err_cm": 100.0 * float(pos[-1]),
           "final_rot_err_deg": float(rot[-1]),
           "final_depth_err_mm": 1000.0 * float(abs(S["z_hat"][-1] - S["z"][-1])),
           "final_x_err_m": float(S["x_err"][-1]),
           "tag_in_view": bool(np.all(S["in_view"][np.isfinite(S["in_view"])] > 0)),
           "homography_failures": int(m.get("homography_failures", 0)),
           "max_abs_tau_nm": float(max(m["max_abs_tau"]))}
    if not (math.isfinite(pix) and math.isfinite(out["final_pos_err_cm"])):
        out.update({"status": "error", "converged": False,
                    "error": f"non-finite final error (pixel {pix}, position "
                             f"{out['final_pos_err_cm']} cm)"})
    import mujoco          # MuJoCo resets an unstable simulation and carries on: a failure
    bad = sim.mj_data.warning[mujoco.mjtWarning.mjWARN_BADQACC]
    if bad.number > 0:
        out.update({"status": "error", "converged": False,
                    "error": f"MuJoCo: simulation unstable (NaN/Inf/huge acceleration, "
                             f"{bad.number} times, last at DOF {bad.lastinfo})"})
    return out
