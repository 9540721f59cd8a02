"""What a study is: the study file's fields, their validation, the expansion into grid points.

:func:`parse_study` turns a study file (``{'study': {...}}``) and the command line's
overrides into a :class:`Study`; anything invalid is a :class:`StudyError` whose one-line
message names the field and the value. See docs/studies.md.
"""

import copy
import functools
import hashlib
import itertools
import json
import math
import os

import yaml

CONTROLLERS = ("cl", "ad", "2.5d", "ibvs")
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
RESULT_COLUMNS = (
    "status", "error", "converged", "t_1px_s", "t_1cm_s", "final_pixel_err_px",
    "final_pos_err_cm", "final_rot_err_deg", "final_depth_err_mm", "final_x_err_m",
    "tag_in_view", "homography_failures", "max_abs_tau_nm", "wall_s", "worker")
DRAW_COLUMNS = ("init_pos_offset_cm", "init_rot_offset_deg", "init_pixel_err_px",
                "x_hat0_err_m", "draw_attempts", "x_hat0", "dq0", "noise_seed")


class StudyError(ValueError):
    """Invalid study (file or flags); the message names the field and the value."""


def _fail_field(field, msg, value):
    raise StudyError(f"{field}: {msg}, got {value!r}")


def check_number(field, raw, minimum=None, integer=False, positive=False):
    """Return ``raw`` as a number (an int with ``integer``); a StudyError names ``field``."""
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
    return [check_number(f"{field}[{i}]", x, minimum=minimum) for i, x in enumerate(raw)]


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
        return check_number(field, value, minimum=0.0)
    if key in ("baseline_lambda", "depth_scale", "rho", "T_e", "tau_d"):
        return check_number(field, value, positive=True)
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
        out[kind] = check_number(field, value.strip())
        if kind == "K_pct" and out[kind] <= -100.0:
            _fail_field(field, "K_pct must be > -100", level)
    return out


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
    from ..lib.paths import config_path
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
    from ..core.scenario import ScenarioError
    try:
        scenario_from_text(scenario_text, os.path.dirname(os.path.abspath(scen)))
    except ScenarioError as exc:
        raise StudyError(f"scenario {scen}: {exc}") from None

    duration = check_number("study.duration_s", s.get("duration_s", 25.0), positive=True)
    samples = check_number("study.samples", s.get("samples", 10), minimum=1, integer=True)
    seed = check_number("study.seed", s.get("seed", 0), minimum=0, integer=True)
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
    sc = scenario_from_text(scenario_text, os.path.dirname(os.path.abspath(scen)))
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
def scenario_from_text(text, base_dir):
    """Parse a scenario file's text (cached: the runs of a study share the scenario)."""
    from ..core.scenario import parse_scenario
    return parse_scenario(yaml.safe_load(text), base_dir)
