"""Monte-Carlo studies of the offline closed loop on Dask (``python -m clhbvs_ros.sweep``).

A study names what varies and how many samples to draw:

* drawn per sample (seeded: sample ``i`` of seed ``S`` is always the same draw): the initial
  joint configuration ``q0 + U(-w, w)`` (redrawn until the tag is in view with a margin) and
  the initial estimate ``b_x_hat(0)`` uniform in a box;
* a grid run for every sample (common random numbers: every grid point of one sample starts
  from the same draw and sees the same pixel-noise sequence): controller (cl, ad, 2.5d,
  ibvs), pixel noise, vision latency, camera rate, plant, gains (K_p, K_omega, Gamma, kappa,
  ...), torque limits.

Each run is one :class:`~clhbvs_ros.core.offline_sim.OfflineSimulation` on a Dask worker (a
LocalCluster on every core by default, or ``--scheduler tcp://HOST:PORT``). Rows are
appended to OUT/results.csv as runs finish, so an interrupted study keeps what it had and
``--resume`` runs only what is missing; a run that raises or goes non-finite is a row with
status ``error`` and the message. At the end results.csv is sorted by run id, and
OUT/summary.md (tables per factor) and the plots are written. See docs/studies.md.
"""

import argparse
import copy
import csv
import functools
import hashlib
import importlib
import io
import itertools
import json
import math
import os
import signal
import socket
import sys
import time
import traceback

import numpy as np
import yaml

PROG = "python -m clhbvs_ros.sweep"
CONTROLLERS = ("cl", "ad", "2.5d", "ibvs")
LABELS = {"cl": "CL-HBVS", "ad": "Ad-HBVS", "2.5d": "2.5-D VS", "ibvs": "IBVS"}
# grid / fixed keys that are OfflineSimulation keyword arguments (key -> argument)
SIM_OPTIONS = {"pixel_noise_px": "pixel_noise", "vision_delay_s": "vision_delay_s",
               "camera_rate_hz": "camera_rate_hz", "torque_limits": "torque_limits",
               "switch_ramp_s": "switch_ramp_s", "baseline_lambda": "baseline_lambda",
               "depth_scale": "depth_scale", "plant": "plant",
               "latency_compensation": "latency_compensation",
               "friction_compensation": "friction_compensation"}
GAIN_KEYS = ("K_d", "K_p", "K_omega", "Gamma", "kappa", "rho", "T_e", "tau_d")
FACTOR_KEYS = ("controller",) + tuple(SIM_OPTIONS) + GAIN_KEYS + ("calibration_error",)
# calibration_error levels: "none" or "KIND=VALUE[,KIND=VALUE]": the controller's belief is
# perturbed, the plant keeps the truth (scenario true_flange_T_camera, true_K)
CALIBRATION_KINDS = ("rotation_deg", "translation_mm", "K_pct")
#: fixed directions of the perturbations (unit vectors): the hand-eye rotation's axis in the
#: camera frame, the translation's direction in the flange frame
CALIBRATION_AXIS = np.array([1.0, -1.0, 0.5]) / 1.5
CALIBRATION_DIRECTION = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)
VIEW_MARGIN_PX = 20.0          # a drawn start keeps every tag corner this far inside the image
MAX_DRAWS = 10000
RESULT_COLUMNS = (
    "status", "error", "converged", "t_1px_s", "t_1cm_s", "final_pixel_err_px",
    "final_pos_err_cm", "final_rot_err_deg", "final_depth_err_mm", "final_x_err_m",
    "tag_in_view", "homography_failures", "max_abs_tau_nm", "wall_s", "worker")
DRAW_COLUMNS = ("init_pos_offset_cm", "init_rot_offset_deg", "init_pixel_err_px",
                "x_hat0_err_m", "draw_attempts", "x_hat0", "dq0", "noise_seed")


class StudyError(ValueError):
    """Invalid study (file or flags); the message names the field and the value."""


# --------------------------------------------------------------------------------------
# The study: parsing and expansion into runs
# --------------------------------------------------------------------------------------
def _fail_field(field, msg, value):
    raise StudyError(f"{field}: {msg}, got {value!r}")


def _num(field, raw, minimum=None, integer=False, positive=False):
    if isinstance(raw, bool):
        _fail_field(field, "expected a number", raw)
    try:
        v = int(raw) if integer else float(raw)
    except (TypeError, ValueError):
        _fail_field(field, "expected " + ("an integer" if integer else "a number"), raw)
    if integer and float(raw) != v:
        _fail_field(field, "expected an integer", raw)
    if not math.isfinite(v):
        _fail_field(field, "must be finite", raw)
    if minimum is not None and v < minimum:
        _fail_field(field, f"must be >= {minimum}", raw)
    if positive and v <= 0:
        _fail_field(field, "must be > 0", raw)
    return v


def _vec(field, raw, n, minimum=None):
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        raw = [raw] * n
    if not isinstance(raw, (list, tuple)) or len(raw) != n:
        _fail_field(field, f"expected {n} numbers (or one for all)", raw)
    return [_num(f"{field}[{i}]", x, minimum=minimum) for i, x in enumerate(raw)]


def _factor_value(key, value, field):
    """Validate one level of a grid factor (or a fixed option) and return it."""
    if key == "controller":
        if value not in CONTROLLERS:
            _fail_field(field, f"unknown controller (expected {', '.join(CONTROLLERS)})", value)
        return value
    if key in ("torque_limits", "latency_compensation", "friction_compensation"):
        if not isinstance(value, bool):
            _fail_field(field, "expected true or false", value)
        return value
    if key == "plant":
        if not isinstance(value, str) or not value:
            _fail_field(field, "expected a plant name (ideal, realistic, or one of the "
                        "scenario's plant: section)", value)
        return value
    if key in ("K_d", "K_p", "K_omega", "Gamma"):
        return _vec(field, value, 7 if key == "K_d" else 3, minimum=0.0)
    if key in ("pixel_noise_px", "vision_delay_s", "switch_ramp_s", "camera_rate_hz",
               "kappa"):
        return _num(field, value, minimum=0.0)
    if key in ("baseline_lambda", "depth_scale", "rho", "T_e", "tau_d"):
        return _num(field, value, positive=True)
    if key == "calibration_error":
        parse_calibration_error(value, field)
        return value
    raise StudyError(f"{field}: unknown factor {key!r} (expected one of "
                     f"{', '.join(FACTOR_KEYS)})")


def parse_calibration_error(level, field="calibration_error"):
    """Return {kind: value} of a calibration_error level ('none', 'rotation_deg=2', ...)."""
    if not isinstance(level, str) or not level.strip():
        _fail_field(field, "expected 'none' or KIND=VALUE[,KIND=VALUE] with KIND one of "
                    + ", ".join(CALIBRATION_KINDS), level)
    if level.strip() == "none":
        return {}
    out = {}
    for part in level.split(","):
        kind, sep, value = part.partition("=")
        kind = kind.strip()
        if not sep or kind not in CALIBRATION_KINDS or kind in out:
            _fail_field(field, "expected 'none' or KIND=VALUE[,KIND=VALUE] with KIND one of "
                        + ", ".join(CALIBRATION_KINDS), level)
        out[kind] = _num(field, value.strip())
        if kind == "K_pct" and out[kind] <= -100.0:
            _fail_field(field, "K_pct must be > -100", level)
    return out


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


class Study:
    """A validated study: what varies, how many samples, the base scenario.

    Build it with :func:`parse_study` (from a study file's dict and command-line overrides).
    """

    def __init__(self, name, scenario_text, scenario_dir, duration, samples, seed,
                 joint_half_width, x_hat0_box, grid, fixed):
        self.name = name
        self.scenario_text = scenario_text
        self.scenario_dir = scenario_dir
        self.duration = duration
        self.samples = samples
        self.seed = seed
        self.joint_half_width = joint_half_width
        self.x_hat0_box = x_hat0_box
        self.grid = grid                # {factor: [levels]} (insertion order kept)
        self.fixed = fixed              # {option: value}
        self.combos = [dict(zip(grid, levels)) for levels in itertools.product(*grid.values())]

    def identity(self):
        """Everything that decides the rows except the sample count (for --resume)."""
        return {"name": self.name, "scenario_sha256":
                hashlib.sha256(self.scenario_text.encode()).hexdigest(),
                "duration_s": self.duration, "seed": self.seed,
                "joint_perturbation_rad": self.joint_half_width,
                "x_hat0_box": self.x_hat0_box, "grid": self.grid, "fixed": self.fixed}

    @property
    def factor_columns(self):
        """Columns of the grid factors."""
        return list(self.grid)

    @property
    def columns(self):
        """Every column of results.csv, in order."""
        return ["run_id", "sample", "combo"] + self.factor_columns + list(DRAW_COLUMNS) \
            + list(RESULT_COLUMNS)

    def run_ids(self):
        """Run ids of the study in their final order (sample-major)."""
        return [run_id(s, c) for s in range(self.samples) for c in range(len(self.combos))]


def run_id(sample, combo):
    """Stable name of the run of ``sample`` at grid point ``combo``."""
    return f"s{sample:05d}-c{combo:03d}"


def parse_study(data, scenario_path=None, overrides=None, base_dir="."):
    """Validate a study dict (``{'study': {...}}``, may be empty) plus CLI overrides."""
    from .lib.paths import config_path
    if data is None:
        data = {}
    if not isinstance(data, dict) or not isinstance(data.get("study", {}), dict):
        raise StudyError(f"study file: expected a top-level mapping 'study:', got {data!r}")
    s = copy.deepcopy(data.get("study", {}))
    known = {"name", "scenario", "duration_s", "samples", "seed", "draw", "grid", "fixed"}
    for key in s:
        if key not in known:
            raise StudyError(f"study.{key}: unknown field (expected {', '.join(sorted(known))})")
    o = overrides or {}
    for key in ("duration_s", "samples", "seed"):
        if o.get(key) is not None:
            s[key] = o[key]
    draw = s.get("draw") or {}
    if not isinstance(draw, dict):
        _fail_field("study.draw", "expected a mapping", draw)
    for key in draw:
        if key not in ("joint_perturbation_rad", "x_hat0_box"):
            raise StudyError(f"study.draw.{key}: unknown field (expected "
                             f"joint_perturbation_rad, x_hat0_box)")
    for key in ("joint_perturbation_rad", "x_hat0_box"):
        if o.get(key) is not None:
            draw[key] = o[key]
    grid = s.get("grid") or {}
    if not isinstance(grid, dict):
        _fail_field("study.grid", "expected a mapping of factor -> list of levels", grid)
    grid = dict(grid)
    for key in ("controller", "pixel_noise_px", "vision_delay_s", "plant"):
        if o.get(key) is not None:
            grid[key] = o[key]
    grid.setdefault("controller", ["cl"])
    grid = {"controller": grid.pop("controller"), **grid}
    fixed = s.get("fixed") or {}
    if not isinstance(fixed, dict):
        _fail_field("study.fixed", "expected a mapping of option -> value", fixed)

    # the scenario: --scenario, else study.scenario (relative to the study file), else paper
    scen = scenario_path or s.get("scenario")
    if scen is None:
        scen = config_path("scenarios", "paper.yaml")
    elif not os.path.isabs(scen) and not os.path.isfile(scen) and scenario_path is None:
        for cand in (os.path.join(base_dir, scen), config_path("scenarios", scen)):
            if os.path.isfile(cand):
                scen = cand
                break
    try:
        with open(scen, encoding="utf-8") as f:
            scenario_text = f.read()
    except OSError as exc:
        raise StudyError(f"scenario: cannot read {scen!r}: {exc.strerror}") from None
    from .core.scenario import ScenarioError
    try:
        _scenario_from_text(scenario_text, os.path.dirname(os.path.abspath(scen)))
    except ScenarioError as exc:
        raise StudyError(f"scenario {scen}: {exc}") from None

    duration = _num("study.duration_s", s.get("duration_s", 25.0), positive=True)
    samples = _num("study.samples", s.get("samples", 10), minimum=1, integer=True)
    seed = _num("study.seed", s.get("seed", 0), minimum=0, integer=True)
    jw = draw.get("joint_perturbation_rad", 0.0)
    jw = _vec("study.draw.joint_perturbation_rad", jw, 7, minimum=0.0)
    box = draw.get("x_hat0_box")
    if box is not None:
        if not isinstance(box, (list, tuple)) or len(box) != 2:
            _fail_field("study.draw.x_hat0_box", "expected [[x, y, z] low, [x, y, z] high]", box)
        lo = _vec("study.draw.x_hat0_box[0]", box[0], 3)
        hi = _vec("study.draw.x_hat0_box[1]", box[1], 3)
        if any(a > b for a, b in zip(lo, hi)):
            _fail_field("study.draw.x_hat0_box", "low corner above high corner", box)
        box = [lo, hi]
    checked = {}
    for key, levels in grid.items():
        field = f"study.grid.{key}"
        if not isinstance(levels, list) or not levels:
            levels = [levels]
        vals = [_factor_value(key, v, f"{field}[{i}]") for i, v in enumerate(levels)]
        if len({json.dumps(v) for v in vals}) != len(vals):
            _fail_field(field, "levels repeat", levels)
        checked[key] = vals
    fixed_checked = {}
    for key, value in fixed.items():
        if key == "controller" or key in checked:
            raise StudyError(f"study.fixed.{key}: also a grid factor (name it in one place)")
        fixed_checked[key] = _factor_value(key, value, f"study.fixed.{key}")
    plants = checked.get("plant", []) + [fixed_checked.get("plant", "ideal")]
    sc = _scenario_from_text(scenario_text, os.path.dirname(os.path.abspath(scen)))
    for i, plant in enumerate(plants):
        field = "study.fixed.plant" if i == len(plants) - 1 else f"study.grid.plant[{i}]"
        try:
            sc.plant(plant)
        except ScenarioError as exc:
            raise StudyError(f"{field}: {exc}") from None
    name = str(s.get("name", os.path.splitext(os.path.basename(scen))[0]))
    return Study(name, scenario_text, os.path.dirname(os.path.abspath(scen)), duration,
                 samples, seed, jw, box, checked, fixed_checked)


@functools.lru_cache(maxsize=4)
def _scenario_from_text(text, base_dir):
    from .core.scenario import parse_scenario
    return parse_scenario(yaml.safe_load(text), base_dir)


@functools.lru_cache(maxsize=4)
def _robot(model_path, ee_frame):
    from .core.robot_model import RobotModel
    return RobotModel(model_path, ee_frame)


def _camera_pose(sc, q):
    """(b_R_c, b_t_c, pixels of the corners, corners in front) of the camera at q."""
    from .core.geometry import project
    from .core.robot_model import CameraMount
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


def _rot_deg(R):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))))


def draw_sample(study, sample):
    """Return the random part of sample ``sample``: dq0, x_hat0, noise seed and start metrics.

    Deterministic in (study.seed, sample) only (numpy SeedSequence), so a sample is the same
    whatever the sample count, the worker count or the order runs finish in.
    """
    sc = _scenario_from_text(study.scenario_text, study.scenario_dir)
    ss = np.random.SeedSequence([study.seed, sample])
    rng = np.random.default_rng(ss)
    w = np.asarray(study.joint_half_width)
    _, _, p0, _ = _camera_pose(sc, sc.q0)
    b_R_c0, b_t_c0, _, _ = _camera_pose(sc, sc.q0)
    for attempt in range(1, MAX_DRAWS + 1):
        dq = rng.uniform(-w, w) if np.any(w > 0) else np.zeros(7)
        b_R_c, b_t_c, pix, _ = _camera_pose(sc, sc.q0 + dq)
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
            "init_rot_offset_deg": _rot_deg(b_R_c0.T @ b_R_c),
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


# --------------------------------------------------------------------------------------
# One run (on a worker)
# --------------------------------------------------------------------------------------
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
    from .core.offline_sim import OfflineSimulation
    wall0 = time.perf_counter()
    row = {"run_id": spec["run_id"], "sample": spec["sample"], "combo": spec["combo"]}
    for key, value in spec["factors"].items():
        row[key] = json.dumps(value) if isinstance(value, list) else value
    d = spec["draw"]
    for key in DRAW_COLUMNS:
        row[key] = json.dumps(d[key]) if isinstance(d[key], list) else d[key]
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    try:
        sc = _scenario_from_text(scenario_text, scenario_dir)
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
        b_R_c, b_t_c, _, _ = _camera_pose(sc, q)
        pos[i] = np.linalg.norm(b_t_c - b_t_cr)
        rot[i] = _rot_deg(b_R_cr.T @ b_R_c)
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


# --------------------------------------------------------------------------------------
# Streaming the results
# --------------------------------------------------------------------------------------
def read_complete_lines(path):
    """Return the bytes of ``path`` up to its last newline, cutting a torn last line off."""
    with open(path, "rb") as f:
        raw = f.read()
    if raw and not raw.endswith(b"\n"):        # killed mid-line: keep the complete lines
        raw = raw[:raw.rfind(b"\n") + 1]
        with open(path, "wb") as f:
            f.write(raw)
    return raw


class ResultsFile:
    """results.csv, appended one flushed row at a time; a torn last line is dropped."""

    def __init__(self, path, columns, resume):
        self.path, self.columns = path, list(columns)
        self.done = {}
        if os.path.exists(path):
            if not resume:
                raise StudyError(f"--out: {path} exists (pass --resume to continue that "
                                 f"study, or choose another --out)")
            self._load()
        self.f = open(path, "a", encoding="utf-8", newline="")
        self.w = csv.DictWriter(self.f, self.columns, extrasaction="raise")
        if not self.done and self.f.tell() == 0:
            self.w.writeheader()
            self.f.flush()

    def _load(self):
        raw = read_complete_lines(self.path)
        if not raw:
            return
        reader = csv.DictReader(io.StringIO(raw.decode("utf-8")))
        if reader.fieldnames != self.columns:
            raise StudyError(f"--resume: {self.path} has columns {reader.fieldnames}, this "
                             f"study writes {self.columns}")
        for row in reader:
            self.done[row["run_id"]] = row

    def write(self, row):
        """Append one row and flush it."""
        self.w.writerow({k: _cell(row.get(k)) for k in self.columns})
        self.f.flush()
        self.done[row["run_id"]] = row

    def close(self):
        """Close the file (the rows are already flushed)."""
        self.f.close()

    def finalize(self, order):
        """Rewrite the file sorted by run id (atomic rename)."""
        with open(self.path, encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(f))
        rank = {rid: i for i, rid in enumerate(order)}
        rows.sort(key=lambda r: (rank.get(r["run_id"], len(rank)), r["run_id"]))
        tmp = self.path + ".tmp"
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)
        return rows


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return v


# --------------------------------------------------------------------------------------
# Summary and plots
# --------------------------------------------------------------------------------------
def _f(row, key):
    v = row.get(key, "")
    try:
        return float(v) if v not in ("", None) else math.nan
    except ValueError:
        return math.nan


def _pct(vals, q):
    vals = [v for v in vals if math.isfinite(v)]
    return float(np.percentile(vals, q)) if vals else math.nan


def _fmt(v, digits=2):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) \
        else f"{v:.{digits}f}"


def _group_table(rows, key_fn, key_names):
    groups = {}
    for r in rows:
        groups.setdefault(key_fn(r), []).append(r)
    head = key_names + ["runs", "errors", "converged", "t 1 px p50 [s]", "t 1 cm p50 [s]",
                        "t 1 cm p90 [s]", "depth err p50 / p90 / p99 [mm]",
                        "final px err p90", "tag in view"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(groups, key=lambda k: [str(x) for x in k]):
        g = groups[key]
        ok = [r for r in g if r["status"] == "ok"]
        conv = [r for r in ok if r["converged"] == "true"]
        t1 = [_f(r, "t_1px_s") for r in conv]
        tc = [_f(r, "t_1cm_s") for r in conv]
        de = [_f(r, "final_depth_err_mm") for r in ok]
        depth = "n/a (no estimate)" if not any(math.isfinite(v) for v in de) else \
            " / ".join(f"{_pct(de, q):.3g}" for q in (50, 90, 99))
        view = sum(r["tag_in_view"] == "true" for r in ok)
        lines.append("| " + " | ".join(
            [str(k) for k in key] +
            [str(len(g)), str(len(g) - len(ok)), f"{100.0 * len(conv) / len(g):.1f} %",
             _fmt(_pct(t1, 50)), _fmt(_pct(tc, 50)), _fmt(_pct(tc, 90)), depth,
             _fmt(_pct([_f(r, "final_pixel_err_px") for r in ok], 90)),
             f"{100.0 * view / len(g):.1f} %"]) + " |")
    return lines


def _bins(rows, key, n=3):
    vals = sorted(_f(r, key) for r in rows)
    if not vals:
        return lambda r: "-"
    edges = [vals[min(len(vals) - 1, int(len(vals) * i / n))] for i in range(1, n)]

    def label(r):
        v = _f(r, key)
        lo = vals[0]
        for e in edges:
            if v < e:
                return f"[{lo:.3g}, {e:.3g})"
            lo = e
        return f"[{lo:.3g}, {vals[-1]:.3g}]"
    return label


def label_of(controller):
    """Human name of a controller id (CL-HBVS, Ad-HBVS, 2.5-D VS, IBVS)."""
    return LABELS.get(controller, controller)


def write_summary(study, rows, out_dir, wall_s, workers, command):
    """Write OUT/summary.md (tables per factor) and return its text."""
    n = len(rows)
    errors = [r for r in rows if r["status"] != "ok"]
    ctl = lambda r: label_of(r["controller"])  # noqa: E731
    lines = [f"# Study {study.name}", "",
             f"`{command}`", "",
             f"{n} runs ({study.samples} samples x {len(study.combos)} grid points), "
             f"{study.duration:g} s of simulated time each, seed {study.seed}; "
             f"{len(errors)} failed; wall time of this invocation {wall_s:.1f} s on {workers} "
             f"worker(s).", "",
             "Converged: image error < 1 px (|u~|, |v~| < 1 px, |ln alpha| < 0.01, "
             "||e_omega|| < 0.01 rad) and camera within 1 cm of the reference pose, both "
             "holding until the end of the first segment. Times are those of converged runs; "
             "depth error = |z_hat - z| at the end (CL/Ad only). In the plots, values "
             "<= 1e-6 are drawn at 1e-6.", "",
             "## Per controller", ""]
    lines += _group_table(rows, lambda r: (ctl(r),), ["controller"])
    for key in study.factor_columns[1:]:
        if len(study.grid[key]) > 1:
            lines += ["", f"## Per {key}", ""]
            lines += _group_table(rows, lambda r, k=key: (ctl(r), r[k]), ["controller", key])
    if any(w > 0 for w in study.joint_half_width):
        lines += ["", "## Per initial camera offset (tertiles of the drawn starts)", ""]
        b = _bins(rows, "init_pos_offset_cm")
        lines += _group_table(rows, lambda r: (ctl(r), b(r)), ["controller", "offset [cm]"])
    if study.x_hat0_box is not None:
        lines += ["", "## Per initial estimate error ||x_hat0 - x|| (tertiles)", ""]
        b = _bins(rows, "x_hat0_err_m")
        lines += _group_table(rows, lambda r: (ctl(r), b(r)), ["controller", "error [m]"])
    if errors:
        lines += ["", "## Failed runs", ""]
        for r in errors[:20]:
            lines.append(f"- {r['run_id']} ({r['controller']}): {r['error']}")
        if len(errors) > 20:
            lines.append(f"- ... and {len(errors) - 20} more (results.csv)")
    lines += ["", "Plots: convergence_map.png, errors.png."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out_dir, "summary.md"), "w", encoding="utf-8") as f:
        f.write(text)
    return text


def write_plots(study, rows, out_dir):
    """convergence_map.png (initial offset vs outcome) and errors.png (distributions)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(1, len(ctls), figsize=(4.2 * len(ctls), 3.8), squeeze=False,
                             sharex=True, sharey=True)
    for ax, c in zip(axes[0], ctls):
        g = [r for r in rows if r["controller"] == c]
        for kind, color, marker in (("converged", "tab:green", "o"),
                                    ("not converged", "tab:red", "x"),
                                    ("error", "black", "s")):
            sel = [r for r in g if (r["status"] != "ok") == (kind == "error") and
                   (kind == "error" or (r["converged"] == "true") == (kind == "converged"))]
            ax.scatter([_f(r, "init_pos_offset_cm") for r in sel],
                       [_f(r, "init_rot_offset_deg") for r in sel], s=14, c=color,
                       marker=marker, label=f"{kind} ({len(sel)})")
        ax.set_title(label_of(c))
        ax.set_xlabel("initial camera offset [cm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("initial camera rotation [deg]")
    fig.suptitle(f"{study.name}: convergence over the initial perturbation")
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "convergence_map.png"), dpi=90)
    plt.close(fig)

    panels = (("final_pixel_err_px", "final pixel error [px]"),
              ("final_pos_err_cm", "final camera position error [cm]"),
              ("t_1px_s", "time to 1 px [s] (converged runs)"),
              ("final_depth_err_mm", "final depth error |z_hat - z| [mm]"))
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    for ax, (key, title) in zip(axes, panels):
        span = []
        for c in ctls:
            v = np.sort([_f(r, key) for r in rows if r["controller"] == c
                         and r["status"] == "ok"])
            v = np.maximum(v[np.isfinite(v)], 1e-6)
            if v.size:
                ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=label_of(c))
                span += [v[0], v[-1]]
        ax.set_xscale("log")
        if span:             # at least two decades (a one-value axis makes the locator crawl)
            lo, hi = min(span), max(span)
            mid = math.sqrt(lo * hi)
            ax.set_xlim(min(lo, mid / 10.0) / 1.5, max(hi, mid * 10.0) * 1.5)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("fraction of runs")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"{study.name}: error distributions (empirical CDFs)")
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "errors.png"), dpi=90)
    plt.close(fig)
    if len(study.grid.get("calibration_error", ())) > 1:
        write_sensitivity_plot(study, rows, out_dir)


def write_sensitivity_plot(study, rows, out_dir):
    """sensitivity.png: median final |z_hat - z| and pose error per calibration error."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    kinds = [k for k in CALIBRATION_KINDS
             if any(k in parse_calibration_error(v) for v in study.grid["calibration_error"])]
    units = {"rotation_deg": "hand-eye rotation error [deg]",
             "translation_mm": "hand-eye translation error [mm]",
             "K_pct": "focal length error [%]"}
    metrics = (("final_depth_err_mm", "final |z_hat - z| [mm]"),
               ("final_pos_err_cm", "final camera position error [cm]"))
    fig, axes = plt.subplots(len(metrics), len(kinds), figsize=(4.2 * len(kinds), 6.4),
                             squeeze=False)
    for j, kind in enumerate(kinds):
        for i, (key, title) in enumerate(metrics):
            ax = axes[i][j]
            for c in ctls:
                pts = []
                for r in rows:
                    err = parse_calibration_error(r["calibration_error"])
                    if r["controller"] != c or r["status"] != "ok" or set(err) - {kind}:
                        continue
                    pts.append((err.get(kind, 0.0), _f(r, key)))
                xs = sorted({x for x, _ in pts})
                ys = [np.nanmedian([y for x2, y in pts if x2 == x]) for x in xs]
                if xs and np.any(np.isfinite(ys)):
                    ax.plot(xs, np.maximum(ys, 1e-4), "o-", label=label_of(c))
            ax.set_yscale("log")
            ax.set_xlabel(units[kind])
            ax.set_ylabel(title)
            ax.grid(True, alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.suptitle(f"{study.name}: what calibration errors cost (median over samples; "
                 f"values <= 1e-4 drawn at 1e-4)", fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "sensitivity.png"), dpi=80)
    plt.close(fig)


# --------------------------------------------------------------------------------------
# Running on Dask
# --------------------------------------------------------------------------------------
class Progress:
    """One-line progress bar on stderr: runs done, failures, runs/min, ETA."""

    def __init__(self, total, done=0, stream=sys.stderr, quiet=False):
        self.total, self.done0, self.done, self.failed = total, done, done, 0
        self.stream, self.quiet = stream, quiet
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, failed):
        """Count one finished run and redraw."""
        self.done += 1
        self.failed += bool(failed)
        now = time.perf_counter()
        if self.quiet or (now - self.last < (0.2 if self.tty else 5.0)
                          and self.done < self.total):
            return
        self.last = now
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        rate = (self.done - self.done0) / max(now - self.t0, 1e-9) * 60.0
        eta = (self.total - self.done) / rate * 60.0 if rate > 0 else math.inf
        end = "\r" if self.tty and self.done < self.total else "\n"
        self.stream.write(f"sweep [{bar}] {self.done}/{self.total} runs, {self.failed} failed, "
                          f"{rate:.1f} runs/min, ETA {_fmt(eta, 0)} s   {end}")
        self.stream.flush()


def make_client(workers=None, scheduler=None):
    """Return (client, cluster or None) on ``scheduler`` or a LocalCluster of ``workers``."""
    import logging
    from distributed import Client, LocalCluster
    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        return Client(scheduler, timeout="10s"), None
    # one single-threaded process per core: the simulator is single-threaded Python
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    # the workers ignore Ctrl-C (it reaches the whole process group): this process stops them
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        cluster = _local_cluster(workers, LocalCluster)
    finally:
        signal.signal(signal.SIGINT, previous)
    return Client(cluster), cluster


def _local_cluster(workers, LocalCluster):
    import logging
    return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                        processes=True, silence_logs=logging.ERROR,
                        # no dashboard (the scheduler's HTTP routes on a free port)
                        dashboard_address=":0", scheduler_kwargs={"dashboard": False},
                        worker_dashboard_address=None)


def run_study(study, out_dir, workers=None, scheduler=None, resume=False, quiet=False,
              command=""):
    """Run (or continue) ``study`` into ``out_dir``; return (rows, wall time [s])."""
    from distributed import as_completed
    os.makedirs(out_dir, exist_ok=True)
    ident_path = os.path.join(out_dir, "study.json")
    ident = study.identity()
    if resume and os.path.exists(ident_path):
        with open(ident_path, encoding="utf-8") as f:
            old = json.load(f)
        for key in ident:
            if old.get(key) != json.loads(json.dumps(ident[key])):
                raise StudyError(f"--resume: {out_dir} holds a different study ({key}: "
                                 f"{old.get(key)!r} there, {ident[key]!r} now)")
    results = ResultsFile(os.path.join(out_dir, "results.csv"), study.columns, resume)
    with open(ident_path, "w", encoding="utf-8") as f:
        json.dump({**ident, "samples": study.samples}, f, indent=1)
    specs = expand(study, skip=set(results.done))
    total = len(study.run_ids())
    progress = Progress(total, total - len(specs), quiet=quiet)
    wall0 = time.perf_counter()
    # submit the importable module's function (``python -m`` runs this file as __main__)
    runner = importlib.import_module("clhbvs_ros.sweep").run_one
    client = cluster = None
    try:
        if specs:
            client, cluster = make_client(workers, scheduler)
            n_workers = len(client.scheduler_info()["workers"])
            progress.t0 = time.perf_counter()          # rates without the cluster start-up
            if not quiet:
                print(f"sweep: {len(specs)} runs to go ({total - len(specs)} done) on "
                      f"{n_workers} worker(s) -> {results.path}", file=sys.stderr)
            by_key = {}
            futures = []
            for spec in specs:
                fut = client.submit(runner, spec, study.scenario_text, study.scenario_dir,
                                    study.duration, study.fixed, key=f"run-{spec['run_id']}-"
                                    f"{ident['scenario_sha256'][:8]}", pure=False)
                by_key[fut.key] = spec
                futures.append(fut)
            lost = []
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:     # the worker died (KilledWorker, ...): written
                    lost.append((by_key[fut.key], exc))   # at the end, unless interrupted
                    progress.update(True)
                    continue
                results.write(row)
                progress.update(row["status"] != "ok")
                fut.release()
            for spec, exc in lost:
                row = {"run_id": spec["run_id"], "sample": spec["sample"],
                       "combo": spec["combo"], **spec["factors"],
                       **{k: spec["draw"][k] for k in DRAW_COLUMNS},
                       "status": "error", "error": f"{type(exc).__name__}: {exc}"[:500]}
                results.write({k: json.dumps(v) if isinstance(v, list) else v
                               for k, v in row.items()})
    finally:
        results.close()
        for closable in (client, cluster):
            try:
                if closable is not None:
                    closable.close()
            except Exception:                       # shutting down after an interrupt
                pass
    wall = time.perf_counter() - wall0
    rows = results.finalize(study.run_ids())
    return rows, wall


def _csv_list(name, raw, conv):
    try:
        return [conv(x) for x in raw.split(",") if x.strip()]
    except ValueError:
        raise StudyError(f"{name}: expected a comma-separated list, got {raw!r}") from None


def build_parser():
    """Return the argument parser of the CLI."""
    ap = argparse.ArgumentParser(
        prog=PROG, description="Monte-Carlo study of the offline closed loop on Dask: "
        "random starts, x_hat0, noise, latency, plant, gains, controllers (docs/studies.md).")
    ap.add_argument("--study", help="study YAML (what varies; see config/studies/)")
    ap.add_argument("--scenario", help="scenario YAML (default: the study's, else paper.yaml)")
    ap.add_argument("--samples", help="random samples (each runs every grid point)")
    ap.add_argument("--seed", help="seed of the draws and noise (integer)")
    ap.add_argument("--duration", help="simulated time per run [s] (default 25)")
    ap.add_argument("--controllers", help="comma list of cl, ad, 2.5d, ibvs (grid)")
    ap.add_argument("--joint-perturbation", help="half-width of the uniform q0 perturbation "
                    "[rad] (one or 7 comma values)")
    ap.add_argument("--x-hat0-box", help="x_hat0 uniform in this box: x0,y0,z0,x1,y1,z1 [m]")
    ap.add_argument("--pixel-noise", help="comma list of pixel noise std [px] (grid)")
    ap.add_argument("--vision-delay", help="comma list of vision latencies [s] (grid)")
    ap.add_argument("--plant", help="comma list of plants (grid; ideal = the paper's)")
    ap.add_argument("--workers", help="LocalCluster worker processes (default: every core)")
    ap.add_argument("--scheduler", help="an existing Dask scheduler, tcp://HOST:PORT "
                    "(its workers need only this package installed)")
    ap.add_argument("--out", required=True, help="output directory (results.csv, "
                    "summary.md, convergence_map.png, errors.png, study.json)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the study in --out (runs only the missing rows)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _overrides(args):
    o = {}
    if args.samples is not None:
        o["samples"] = _num("--samples", args.samples, minimum=1, integer=True)
    if args.seed is not None:
        o["seed"] = _num("--seed", args.seed, minimum=0, integer=True)
    if args.duration is not None:
        o["duration_s"] = _num("--duration", args.duration, positive=True)
    if args.controllers is not None:
        o["controller"] = _csv_list("--controllers", args.controllers, str.strip)
    if args.joint_perturbation is not None:
        v = _csv_list("--joint-perturbation", args.joint_perturbation, float)
        o["joint_perturbation_rad"] = v[0] if len(v) == 1 else v
    if args.x_hat0_box is not None:
        v = _csv_list("--x-hat0-box", args.x_hat0_box, float)
        if len(v) != 6:
            raise StudyError(f"--x-hat0-box: expected 6 numbers x0,y0,z0,x1,y1,z1, "
                             f"got {args.x_hat0_box!r}")
        o["x_hat0_box"] = [v[:3], v[3:]]
    if args.pixel_noise is not None:
        o["pixel_noise_px"] = _csv_list("--pixel-noise", args.pixel_noise, float)
    if args.vision_delay is not None:
        o["vision_delay_s"] = _csv_list("--vision-delay", args.vision_delay, float)
    if args.plant is not None:
        o["plant"] = _csv_list("--plant", args.plant, str.strip)
    return o


def main(argv=None):
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    command = "python -m clhbvs_ros.sweep " + " ".join(
        argv if argv is not None else sys.argv[1:])
    try:
        workers = None if args.workers is None else \
            _num("--workers", args.workers, minimum=1, integer=True)
        if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
            raise StudyError(f"--scheduler: expected tcp://HOST:PORT, got {args.scheduler!r}")
        data, base = {}, "."
        if args.study:
            try:
                with open(args.study, encoding="utf-8") as f:
                    data = yaml.safe_load(f)
            except OSError as exc:
                raise StudyError(f"--study: cannot read {args.study!r}: {exc.strerror}") \
                    from None
            except yaml.YAMLError as exc:
                raise StudyError(f"--study: {args.study!r} is not valid YAML: "
                                 f"{str(exc).splitlines()[0]}") from None
            base = os.path.dirname(os.path.abspath(args.study))
        study = parse_study(data, args.scenario, _overrides(args), base)
        rows, wall = run_study(study, args.out, workers, args.scheduler, args.resume,
                               args.quiet, command)
    except StudyError as exc:
        print(f"sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nsweep: interrupted; the finished runs are in {args.out}/results.csv, "
              f"continue with --resume", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"sweep: error: {exc}", file=sys.stderr)
        return 1
    n_workers = "the scheduler's" if args.scheduler else (workers or os.cpu_count())
    text = write_summary(study, rows, args.out, wall, n_workers, command)
    try:
        write_plots(study, rows, args.out)
    except Exception:                                # plots never lose the results
        traceback.print_exc()
    if not args.quiet:
        print(text.split("## Per controller", 1)[1].split("\n\n")[1], file=sys.stderr)
    print(f"sweep: {len(rows)} rows in {os.path.join(args.out, 'results.csv')}; "
          f"{os.path.join(args.out, 'summary.md')}")
    return 0


def main_cli():
    """Console-script entry point (``ros2 run clhbvs_ros sweep``)."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    sys.exit(main())


if __name__ == "__main__":
    main_cli()
