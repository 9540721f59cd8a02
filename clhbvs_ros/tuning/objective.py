"""What a tuning trial is worth: its search space, the robust plant set it runs on, its score.

A trial's gains (:data:`SPACE`: one scale per gain vector of the scenario, and the switch
ramp) run the scenario's whole schedule once per perturbed plant (:data:`PERTURBATIONS`:
camera latency, friction, rotor inertia, hand-eye error; pixel noise), each run one Dask task
(:func:`run_spec`). :func:`score` makes the runs' figures the objective (the worst time to
1 px) and the constraint violations Optuna ranks infeasible trials by. See docs/tuning.md.
"""

import math
import time

import numpy as np

from ..study.spec import scenario_from_text

#: The search space: name -> (low, high, log). Scales multiply the scenario's gains (one
#: factor per gain vector, so its shape across joints/axes is kept); the ramp is absolute.
SPACE = {
    "K_p_uv_scale": (0.5, 8.0, True),      # K_p[0:2], pixel errors
    "K_p_z_scale": (0.5, 8.0, True),       # K_p[2], -ln(alpha)
    "K_omega_scale": (0.5, 8.0, True),
    "K_d_scale": (0.4, 2.5, True),
    "Gamma_scale": (0.3, 10.0, True),
    "kappa_scale": (0.3, 10.0, True),
    "switch_ramp_s": (0.0, 1.5, False),
}
BASELINE = {"K_p_uv_scale": 1.0, "K_p_z_scale": 1.0, "K_omega_scale": 1.0, "K_d_scale": 1.0,
            "Gamma_scale": 1.0, "kappa_scale": 1.0, "switch_ramp_s": 0.0}

#: Perturbed plants: (camera latency [s], friction scale, rotor inertia scale, hand-eye
#: rotation axis, hand-eye translation direction). Latency jitter +-10 ms (at most the
#: latency), pixel noise 0.3 px, hand-eye errors 0.5 deg and 1 mm (a refined calibration,
#: docs/tuning.md) for all. The first ``--plants`` are used.
PERTURBATIONS = (
    (0.120, 1.3, 0.7, (1, 0, 0), (1, 0, 0)),
    (0.030, 0.7, 1.3, (0, -1, 0), (0, -1, 0)),
    (0.120, 0.7, 1.3, (0, 0, 1), (0, 0, 1)),
    (0.030, 1.3, 0.7, (-1, -1, -1), (-1, 1, -1)),
    (0.075, 1.0, 1.0, (1, -1, 0), (0, 1, 1)),
    (0.120, 1.3, 1.3, (0, 1, -1), (-1, 0, 1)),
    (0.030, 0.7, 0.7, (1, 1, 0), (1, -1, 0)),
    (0.075, 1.3, 0.7, (0, 0, -1), (0, 0, -1)),
)
PIXEL_NOISE_PX = 0.3
HAND_EYE_ROT_DEG = 0.5
HAND_EYE_TRANS_M = 1e-3
JITTER_S = 0.010
CONSTRAINTS = ("view_margin", "joint_limits", "saturation", "tau_peak", "depth_end",
               "pixel_end")


# --------------------------------------------------------------------------------------
# One run (on a Dask worker)
# --------------------------------------------------------------------------------------
def gains_of(scenario_gains, params):
    """Return the :class:`~clhbvs_ros.core.cl_hbvs.Gains` of trial ``params``."""
    from dataclasses import replace
    g = scenario_gains
    K_p = np.array(g.K_p, float)
    K_p[:2] *= params["K_p_uv_scale"]
    K_p[2] *= params["K_p_z_scale"]
    return replace(g, K_p=K_p, K_omega=g.K_omega * params["K_omega_scale"],
                   K_d=g.K_d * params["K_d_scale"], Gamma=g.Gamma * params["Gamma_scale"],
                   kappa=g.kappa * params["kappa_scale"])


def perturbed_plant(base, index):
    """(plant, hand-eye error) of perturbation ``index`` applied to the plant ``base``."""
    from dataclasses import replace
    from ..core.plant import GazFriction
    latency, fric, inertia, axis, direction = PERTURBATIONS[index]
    friction = base.friction
    if friction is not None:
        friction = GazFriction(phi1=friction.phi1 * fric, phi2=friction.phi2,
                               phi3=friction.phi3)
    plant = replace(base, name=f"{base.name}~{index}", rotor_inertia=base.rotor_inertia * inertia,
                    friction=friction, camera_latency_s=latency,
                    camera_latency_jitter_s=min(JITTER_S, latency))
    axis = np.asarray(axis, float)
    direction = np.asarray(direction, float)
    error = (math.radians(HAND_EYE_ROT_DEG) * axis / np.linalg.norm(axis),
             HAND_EYE_TRANS_M * direction / np.linalg.norm(direction))
    return plant, error


def run_spec(task):
    """Run one closed loop of a trial on one perturbed plant; return its figures.

    ``task``: scenario_text, scenario_dir, params, plant (base name), perturbation (index,
    or None for the unperturbed plant without noise), seed, duration. Never raises for a
    failing run: it returns ``status: error`` and the message.
    """
    from dataclasses import replace
    from ..core.limits import TAU_MAX
    from ..core.offline_sim import OfflineSimulation
    wall0 = time.perf_counter()
    out = {"key": task["key"], "perturbation": task["perturbation"]}
    try:
        sc = scenario_from_text(task["scenario_text"], task["scenario_dir"])
        sc = replace(sc, gains=gains_of(sc.gains, task["params"]))
        if task.get("segment_s"):                  # a shorter schedule (--segment-s)
            sc = replace(sc, switch_period_s=float(task["segment_s"]))
        base = sc.plant(task["plant"])
        if task["perturbation"] is None:
            plant, hand_eye, noise = base, None, 0.0
        else:
            plant, hand_eye = perturbed_plant(base, task["perturbation"])
            noise = PIXEL_NOISE_PX
        sim = OfflineSimulation(sc, "cl", pixel_noise=noise, seed=task["seed"],
                                torque_limits=True, vision_delay_s=None,
                                switch_ramp_s=task["params"]["switch_ramp_s"], plant=plant,
                                latency_compensation=True,     # as controller_node
                                friction_compensation=plant.compensations()[
                                    "friction_compensation"],
                                hand_eye_error=hand_eye)
        duration = task["duration"] or sc.switch_period_s * len(sc.sequence)
        res = sim.run(duration)
        out.update(run_figures(sim, res, TAU_MAX))
    except Exception as exc:                    # a failing run is a result, not a lost study
        out.update({"status": "error", "error": f"{type(exc).__name__}: {exc}"[:400]})
    out["wall_s"] = time.perf_counter() - wall0
    return out


def run_figures(sim, res, tau_max):
    """Per-segment and whole-run figures of one finished run (JSON-ready)."""
    import mujoco
    S, t, m = res.series, res.t, res.metrics
    img = np.maximum.reduce([np.abs(S["u_err_true"]), np.abs(S["v_err_true"]),
                             100.0 * np.abs(np.log(S["alpha_true"])), 100.0 * S["rot_err_true"]])
    segments = []
    period = sim.sc.switch_period_s
    for seg in m["segments"]:
        sel = np.where(S["segment"] == seg["segment"])[0]
        last = sel[-1]
        t_conv = seg["converged_true_s"]
        span = float(t[last] - t[sel[0]])
        margins = S["view_margin"][sel]
        segments.append({
            "segment": seg["segment"], "reference": seg["reference"], "t_1px_s": t_conv,
            "score_s": t_conv if t_conv is not None else
            min(period, span) + float(min(img[last], 1e3)),
            "end_t": float(t[last]),
            "end_pixel_err_px": float(math.hypot(S["u_err_true"][last], S["v_err_true"][last])),
            "end_depth_err_mm": 1e3 * float(abs(S["z"][last] - S["z_hat"][last])),
            "min_view_margin_px": float(np.nanmin(margins)) if np.isfinite(margins).any()
            else -1e3})
    lo = sim.mj_model.jnt_range[:7, 0]
    hi = sim.mj_model.jnt_range[:7, 1]
    q = S["q"][np.isfinite(S["q"][:, 0])]
    joint_dist = float(np.minimum(q - lo, hi - q).min())
    ticks = max(1, int(round(m["sim_time_s"] / sim.dt)) + 1)
    clamps = np.asarray(m["torque_clamps"]) + np.asarray(m["rate_clamps"])
    peak = np.asarray(m["max_abs_tau_command"]) / tau_max
    out = {"status": "ok", "error": "", "segments": segments,
           "joint_limit_dist_rad": joint_dist,
           "saturated_fraction": float(min(1.0, clamps.max() / ticks)),
           "saturated_fraction_per_joint": [float(min(1.0, c / ticks)) for c in clamps],
           "tau_peak_fraction": float(peak.max()),
           "tau_peak_fraction_per_joint": [float(v) for v in peak],
           "max_abs_tau_rate": [float(v) for v in m["max_abs_tau_rate"]],
           "homography_failures": int(m["homography_failures"]), "holds": int(m["holds"])}
    bad = sim.mj_data.warning[mujoco.mjtWarning.mjWARN_BADQACC]
    if bad.number > 0:
        out.update({"status": "error", "error": f"MuJoCo: simulation unstable ({bad.number} "
                    f"times, last at DOF {bad.lastinfo})"})
    return out


# --------------------------------------------------------------------------------------
# Scoring a trial from its runs
# --------------------------------------------------------------------------------------
class Limits:
    """The hard constraints of a study (bounds of the CLI options)."""

    def __init__(self, view_margin_px=2.0, max_saturation=0.05, tau_peak=0.5,
                 depth_goal_mm=10.0, pixel_goal_px=0.5):
        self.view_margin_px = float(view_margin_px)
        self.max_saturation = float(max_saturation)
        self.tau_peak = float(tau_peak)
        self.depth_goal_mm = float(depth_goal_mm)
        self.pixel_goal_px = float(pixel_goal_px)

    def as_dict(self):
        """Return the bounds by option name."""
        return dict(vars(self))


def score(runs, limits):
    """Return (objective [s], {constraint: violation}) of a trial's runs (worst case).

    A violation <= 0 is satisfied; each is relative to its bound (unitless), so their sum
    ranks infeasible trials. A failed run violates everything by 10.
    """
    worst = {c: -math.inf for c in CONSTRAINTS}
    value = 0.0
    for r in runs:
        if r["status"] != "ok":
            return 1e3, {c: 10.0 for c in CONSTRAINTS}
        segs = r["segments"]
        value = max(value, max(s["score_s"] for s in segs))
        v = {"view_margin": (limits.view_margin_px - min(s["min_view_margin_px"] for s in segs))
             / max(limits.view_margin_px, 1.0),
             "joint_limits": -r["joint_limit_dist_rad"] / 0.1,
             "saturation": (r["saturated_fraction"] - limits.max_saturation)
             / max(limits.max_saturation, 1e-3),
             "tau_peak": (r["tau_peak_fraction"] - limits.tau_peak) / limits.tau_peak,
             "depth_end": (max(s["end_depth_err_mm"] for s in segs) - limits.depth_goal_mm)
             / limits.depth_goal_mm,
             "pixel_end": (max(s["end_pixel_err_px"] for s in segs) - limits.pixel_goal_px)
             / limits.pixel_goal_px}
        for c in CONSTRAINTS:
            worst[c] = max(worst[c], float(min(v[c], 1e3)))
    return float(value), worst


def stop_early(runs, limits, best_value):
    """Return why a trial's other plants need not run ("infeasible", "dominated") or None.

    The objective and every constraint of :func:`score` are worst cases over the plants, so
    the runs so far bound them from below: one infeasible run makes the trial infeasible,
    and a value already at least ``best_value`` (the best feasible trial's; None: none yet)
    cannot win. The bound is exact: no trial that could become the best is stopped.
    """
    value, violations = score(runs, limits)
    if any(v > 0 for v in violations.values()):
        return "infeasible"
    if best_value is not None and value >= best_value:
        return "dominated"
    return None


def worst_segments(runs):
    """Per segment, the worst over the runs of each figure (for the report)."""
    ok = [r for r in runs if r["status"] == "ok"]
    if not ok:
        return []
    out = []
    for j, s0 in enumerate(ok[0]["segments"]):
        segs = [r["segments"][j] for r in ok]
        t = [s["t_1px_s"] for s in segs]
        out.append({"segment": s0["segment"], "reference": s0["reference"],
                    "t_1px_s": None if any(v is None for v in t) else max(t),
                    "score_s": max(s["score_s"] for s in segs),
                    "end_pixel_err_px": max(s["end_pixel_err_px"] for s in segs),
                    "end_depth_err_mm": max(s["end_depth_err_mm"] for s in segs),
                    "min_view_margin_px": min(s["min_view_margin_px"] for s in segs)})
    return out
