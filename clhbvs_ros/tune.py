"""Robust gain tuning of CL-HBVS with Optuna on Dask (``python -m clhbvs_ros.tune``).

Searches the gains of control law (25) and learning law (30) (K_p, K_omega, K_d, Gamma,
kappa) and the switch ramp of the runtime for one scenario. A trial is a set of offline
closed-loop runs (:class:`~clhbvs_ros.core.offline_sim.OfflineSimulation`) of the scenario's
whole schedule, one per perturbed plant (camera latency 30-120 ms, friction and rotor
inertia +-30 %, 0.3 px pixel noise, hand-eye errors of 0.5 deg and 1 mm), all with the
robot's torque and torque-rate limits and latency compensation on. Each run is one task on
the Dask machinery of :mod:`clhbvs_ros.sweep` (a LocalCluster by default, ``--scheduler`` for
an existing one).

Objective (minimised): the worst, over the perturbed plants and the schedule's segments, of
the time after which the true image error stays below 1 px (|u~|, |v~| < 1 px,
|ln alpha| < 0.01, ||e_omega|| < 0.01 rad) until the segment ends; a segment that never gets
there counts its length plus its final image error [px]. Hard constraints (Optuna
constraints, worst over the plants; a trial violating one is infeasible): the tag corners
stay ``--view-margin`` px inside the image, no joint reaches its limit, the limiter clamps
each joint's command in at most ``--max-saturation`` of the ticks, ``|tau - g(q)|`` peaks
below ``--tau-peak`` times the limits, and at each segment's end |z - z_hat| < ``--depth-goal``
and the pixel error < ``--pixel-goal`` (Table II's rows). Trial 0 is the scenario's gains
(the paper's for paper.yaml): the report compares against it.

Writes into ``--out``: ``study.journal`` (Optuna journal storage: ``--resume`` continues the
same study, an interrupted trial is re-run with the same parameters), ``runs.jsonl`` (every
finished run, so a resumed study re-uses the runs of interrupted trials), ``gains.yaml`` (a
controller_node parameter file; ``configure --gains``, ``demo_sim.sh --gains``),
``report.md`` and ``convergence.png``. See docs/tuning.md.
"""

import argparse
import hashlib
import importlib
import json
import math
import os
import signal
import sys
import time

import numpy as np
import yaml

PROG = "python -m clhbvs_ros.tune"
STUDY_NAME = "clhbvs_tune"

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
#: After the scenario's gains, the first guesses: its gains stiffer, with a switch ramp that
#: keeps the step of a switch from saturating the wrist (then the sampler's own trials).
FIRST_GUESSES = (
    {**BASELINE, "K_p_uv_scale": 2.0, "K_p_z_scale": 2.0, "K_omega_scale": 2.0,
     "switch_ramp_s": 0.5},
    {**BASELINE, "K_p_uv_scale": 3.0, "K_p_z_scale": 3.0, "K_omega_scale": 3.0,
     "K_d_scale": 1.3, "switch_ramp_s": 0.8},
)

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


class TuneError(ValueError):
    """Invalid input (flags, scenario, --out); the message names the field and the value."""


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
    from .core.plant import GazFriction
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
    from .core.limits import TAU_MAX
    from .core.offline_sim import OfflineSimulation
    from .sweep import _scenario_from_text
    wall0 = time.perf_counter()
    out = {"key": task["key"], "perturbation": task["perturbation"]}
    try:
        sc = _scenario_from_text(task["scenario_text"], task["scenario_dir"])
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


# --------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------
def _optuna():
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _constraints_of(frozen_trial):
    return frozen_trial.user_attrs.get("constraints", [10.0] * len(CONSTRAINTS))


def open_study(out_dir, seed, resume, identity):
    """Create (or, with ``resume``, load) the study in ``out_dir``'s journal."""
    optuna = _optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    journal = os.path.join(out_dir, "study.journal")
    ident_path = os.path.join(out_dir, "tune.json")
    if os.path.exists(journal) and not resume:
        raise TuneError(f"--out: {out_dir} holds a study (pass --resume to continue it, or "
                        f"choose another --out)")
    if resume and os.path.exists(ident_path):
        with open(ident_path, encoding="utf-8") as f:
            old = json.load(f)
        for key, value in identity.items():
            if old.get(key) != json.loads(json.dumps(value)):
                raise TuneError(f"--resume: {out_dir} holds a different study ({key}: "
                                f"{old.get(key)!r} there, {value!r} now)")
    os.makedirs(out_dir, exist_ok=True)
    with open(ident_path, "w", encoding="utf-8") as f:
        json.dump(identity, f, indent=1)
    storage = JournalStorage(JournalFileBackend(journal))
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                         n_startup_trials=6)
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    return study


class RunCache:
    """runs.jsonl: every finished run by key (a resumed study re-uses them)."""

    def __init__(self, path):
        self.path = path
        self.runs = {}
        if os.path.exists(path):
            from .sweep import read_complete_lines
            for line in read_complete_lines(path).decode("utf-8").splitlines():
                if line.strip():
                    r = json.loads(line)
                    self.runs[r["key"]] = r
        self.f = open(path, "a", encoding="utf-8")

    def add(self, run):
        """Append one run and flush it."""
        self.f.write(json.dumps(run) + "\n")
        self.f.flush()
        self.runs[run["key"]] = run

    def close(self):
        """Close the file."""
        self.f.close()


def run_key(scenario_sha, plant, duration, params, perturbation, seed):
    """Stable name of one run (scenario, plant, schedule, gains, perturbation, seed)."""
    text = json.dumps([scenario_sha, plant, duration, [params[k] for k in SPACE],
                       perturbation, seed])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class Progress:
    """One line per finished trial on stderr: trials, best feasible, trials/min, ETA."""

    def __init__(self, total, done, quiet=False, stream=sys.stderr):
        self.total, self.done0, self.done = total, done, done
        self.quiet, self.stream = quiet, stream
        self.t0 = time.perf_counter()

    def update(self, number, value, feasible, best):
        """Count one finished trial and print its line."""
        self.done += 1
        if self.quiet:
            return
        now = time.perf_counter()
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        rate = (self.done - self.done0) / max(now - self.t0, 1e-9) * 60.0
        eta = (self.total - self.done) / rate * 60.0 if rate > 0 else math.inf
        best_s = "none feasible yet" if best is None else f"best {best:.2f} s"
        self.stream.write(f"tune [{bar}] {self.done}/{self.total} trials, trial {number}: "
                          f"{value:.2f} s{'' if feasible else ' (infeasible)'}, {best_s}, "
                          f"{rate:.2f} trials/min, ETA {eta:.0f} s\n")
        self.stream.flush()


def best_feasible(study):
    """Return the feasible finished trial of least value (None if there is none)."""
    optuna = _optuna()
    done = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if all(c <= 0.0 for c in _constraints_of(t))]
    return min(done, key=lambda t: (t.value, t.number)) if done else None


def run_tuning(cfg, quiet=False):
    """Run (or continue) the study of ``cfg`` (a dict of the CLI's values); return the study."""
    optuna = _optuna()
    from distributed import wait
    from .sweep import make_client
    TrialState = optuna.trial.TrialState
    out_dir = cfg["out"]
    identity = {k: cfg[k] for k in ("scenario_sha256", "plant", "seed", "plants", "duration",
                                    "segment_s", "limits")}
    study = open_study(out_dir, cfg["seed"], cfg["resume"], identity)
    # trials a killed run left RUNNING: fail them and ask for their parameters again
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.WAITING)):
        if t.state == TrialState.RUNNING:
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            study.enqueue_trial(t.params, user_attrs=dict(t.user_attrs), skip_if_exists=False)
    if not study.trials:
        study.enqueue_trial(BASELINE, user_attrs={"baseline": True})
        for guess in FIRST_GUESSES:
            study.enqueue_trial(guess)
    cache = RunCache(os.path.join(out_dir, "runs.jsonl"))
    limits = Limits(**cfg["limits"])
    perturbations = list(range(cfg["plants"]))

    def n_done():
        return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    total = cfg["trials"]
    progress = Progress(total, n_done(), quiet)
    runner = importlib.import_module("clhbvs_ros.tune").run_spec
    client = cluster = None
    in_flight = {}          # trial number -> {"trial", "runs": {perturbation: run}, "futures"}
    try:
        if n_done() >= total:
            return study
        client, cluster = make_client(cfg["workers"], cfg["scheduler"])
        n_workers = len(client.scheduler_info()["workers"])
        parallel = max(2, math.ceil(2 * n_workers / len(perturbations)))
        if not quiet:
            print(f"tune: {total - n_done()} trials to go ({n_done()} done), "
                  f"{len(perturbations)} perturbed plants each, on {n_workers} worker(s) "
                  f"-> {out_dir}", file=sys.stderr)
        progress.t0 = time.perf_counter()

        def launch():
            trial = study.ask({k: _distribution(optuna, k) for k in SPACE})
            params = {k: trial.params[k] for k in SPACE}
            entry = {"trial": trial, "runs": {}, "futures": {}, "params": params}
            in_flight[trial.number] = entry
            for p in perturbations:
                seed = cfg["seed"] * 1000 + p
                key = run_key(cfg["scenario_sha256"], cfg["plant"],
                              [cfg["duration"], cfg["segment_s"]], params, p, seed)
                if key in cache.runs:
                    entry["runs"][p] = cache.runs[key]
                    continue
                task = {"key": key, "scenario_text": cfg["scenario_text"],
                        "scenario_dir": cfg["scenario_dir"], "params": params,
                        "plant": cfg["plant"], "perturbation": p, "seed": seed,
                        "duration": cfg["duration"], "segment_s": cfg["segment_s"]}
                fut = client.submit(runner, task, key=f"tune-{trial.number}-{p}-{key[:8]}",
                                    pure=False)
                entry["futures"][p] = fut
            if not entry["futures"]:
                finish(trial.number)

        def finish(number, early=False):
            entry = in_flight.pop(number)
            for fut in entry["futures"].values():
                fut.cancel()
            runs = [entry["runs"][p] for p in sorted(entry["runs"])]
            value, violations = score(runs, limits)
            trial = entry["trial"]
            trial.set_user_attr("constraints", [violations[c] for c in CONSTRAINTS])
            for c in CONSTRAINTS:                    # what the sampler's constraints read
                trial.set_constraint(c, violations[c])
            trial.set_user_attr("runs", [r["key"] for r in runs])
            trial.set_user_attr("complete_runs", not early)
            study.tell(trial, value)
            best = best_feasible(study)
            progress.update(number, value, all(v <= 0 for v in violations.values()),
                            None if best is None else best.value)

        def top_up():
            while len(in_flight) < parallel and \
                    n_done() + len(in_flight) < total:
                launch()

        top_up()
        while in_flight:
            pending = [f for e in in_flight.values() for f in e["futures"].values()]
            try:            # a timeout, so that Ctrl-C / SIGTERM gets through
                done, _ = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for fut in done:
                number, p = next((n, k) for n, e in in_flight.items()
                                 for k, f in e["futures"].items() if f is fut)
                entry = in_flight[number]
                try:
                    run = fut.result()
                except Exception as exc:                 # the worker died (KilledWorker...)
                    run = {"key": None, "status": "error",
                           "error": f"{type(exc).__name__}: {exc}"[:400]}
                del entry["futures"][p]
                fut.release()
                if run["key"] is not None:
                    cache.add(run)
                entry["runs"][p] = run
                baseline = entry["trial"].user_attrs.get("baseline", False)
                _, violations = score([run], limits)
                infeasible = any(v > 0 for v in violations.values())
                if not entry["futures"]:
                    finish(number)
                elif infeasible and not baseline:         # no need for the other plants
                    finish(number, early=True)
                break           # the others of ``done`` may belong to a finished trial
            top_up()
    finally:
        cache.close()
        for closable in (client, cluster):
            try:
                if closable is not None:
                    closable.close()
            except Exception:                       # shutting down after an interrupt
                pass
    return study


def _distribution(optuna, name):
    lo, hi, log = SPACE[name]
    return optuna.distributions.FloatDistribution(lo, hi, log=log)


# --------------------------------------------------------------------------------------
# Outputs: gains.yaml, report.md, convergence.png
# --------------------------------------------------------------------------------------
def trial_runs(trial, cache_runs):
    """Return the runs of a finished trial, from runs.jsonl."""
    return [cache_runs[k] for k in trial.user_attrs.get("runs", []) if k in cache_runs]


def controller_parameters(sc, params):
    """controller_node parameters of trial ``params`` on scenario ``sc``."""
    g = gains_of(sc.gains, params)
    return {"K_d": [round(float(v), 6) for v in g.K_d],
            "K_p": [float(f"{v:.6g}") for v in g.K_p],
            "K_omega": [round(float(v), 6) for v in g.K_omega],
            "Gamma": [round(float(v), 6) for v in g.Gamma],
            "kappa": round(float(g.kappa), 6), "rho": float(g.rho), "T_e": float(g.T_e),
            "tau_d": float(g.tau_d), "switch_ramp_s": round(float(params["switch_ramp_s"]), 4)}


def write_gains(path, sc, params, command, value):
    """Write the controller_node parameter file of the tuned gains."""
    with open(path, "w", encoding="utf-8") as f:
        f.write(f"# controller_node gains tuned by {command}\n"
                f"# scenario {sc.name}: worst-case time to 1 px {value:.2f} s over the perturbed "
                f"plants (report.md).\n# Use: --ros-args --params-file THIS (after the node's "
                f"file), python -m clhbvs_ros.configure ... --gains THIS,\n"
                f"# bash scripts/demo_sim.sh --gains THIS\n")
        yaml.safe_dump({"controller_node": {"ros__parameters": controller_parameters(sc, params)}},
                       f, sort_keys=False, default_flow_style=None, width=100)


def _fmt(v, digits=2):
    return "never" if v is None else f"{v:.{digits}f}"


def write_report(path, cfg, sc, study, cache_runs, wall_s, command):
    """Write report.md: the study, the scenario's gains and the tuned ones per segment."""
    optuna = _optuna()
    done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    base = next((t for t in done if t.user_attrs.get("baseline")), None)
    best = best_feasible(study)
    lim = cfg["limits"]
    n_feasible = sum(all(c <= 0 for c in _constraints_of(t)) for t in done)
    lines = [f"# Gain tuning: scenario {sc.name}, {cfg['plant']} plant", "",
             f"`{command}`", "",
             f"{len(done)} trials ({n_feasible} feasible), {cfg['plants']} perturbed plants "
             f"each; wall time of this invocation {wall_s:.0f} s on {cfg['workers_label']} "
             f"worker(s), {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the "
             f"end.", "",
             "Perturbed plants: camera latency 30-120 ms (+-10 ms jitter), friction and rotor "
             f"inertia x0.7-1.3 of the {cfg['plant']} plant's, {PIXEL_NOISE_PX} px pixel noise, "
             f"hand-eye errors {HAND_EYE_ROT_DEG} deg / {HAND_EYE_TRANS_M * 1e3:g} mm; torque "
             "limits, rate limit and latency compensation on. Every figure is the worst case "
             "over the plants." + (f" Segments of {cfg['segment_s']:g} s (--segment-s) instead "
                                   f"of the scenario's {sc.switch_period_s:g} s."
                                   if cfg["segment_s"] else ""), "",
             f"Constraints: tag corners >= {lim['view_margin_px']:g} px inside the image, no "
             f"joint limit reached, each joint clamped in <= {100 * lim['max_saturation']:g} % "
             f"of the ticks, |tau - g| <= {100 * lim['tau_peak']:g} % of the limits, at each "
             f"segment's end |z - z_hat| < {lim['depth_goal_mm']:g} mm and pixel error < "
             f"{lim['pixel_goal_px']:g} px.", ""]
    rows = []
    tuned = ("tuned", best) if best is not None else \
        ("least violation (infeasible)", least_violation(study))
    for label, t in (("scenario's gains", base), tuned):
        if t is None or (t is base and label != "scenario's gains"):
            continue
        rows.append((label, t, worst_segments(trial_runs(t, cache_runs)),
                     trial_runs(t, cache_runs)))
    if best is None:
        lines += ["**No feasible trial**: no gains met every constraint; gains.yaml holds the "
                  "trial of least total violation.", ""]
    if rows:
        lines += ["## Per segment (time until the image error stays < 1 px)", ""]
        head = ["segment", "reference"] + [f"{label} [s]" for label, *_ in rows]
        if len(rows) == 2:
            head += ["ratio", "goal (<= 0.5x, or <= 10 s)"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        base_segs = rows[0][2]
        for j, s0 in enumerate(base_segs):
            cells = [str(s0["segment"] + 1), s0["reference"]]
            cells += [_fmt(r[2][j]["t_1px_s"]) if j < len(r[2]) else "-" for r in rows]
            if len(rows) == 2 and j < len(rows[1][2]):
                tb, tt = s0["t_1px_s"], rows[1][2][j]["t_1px_s"]
                ratio = "-" if tb is None or tt is None else f"{tt / tb:.2f}"
                goal = (tt is not None and tt <= 10.0) if tb is None else \
                    (tt is not None and tt <= 0.5 * tb)
                cells += [ratio, "met" if goal else "**not met**"]
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "## Ends of segments and limits (worst case)", ""]
        head = ["gains", "end pixel err [px]", "end |z - z_hat| [mm]", "min view margin [px]",
                "peak |tau - g| / limit", "saturated ticks", "joint-limit distance [rad]"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for label, t, segs, runs in rows:
            ok = [r for r in runs if r["status"] == "ok"]
            if not ok:
                lines.append(f"| {label} | run failed | | | | | |")
                continue
            lines.append("| " + " | ".join([
                label, f"{max(s['end_pixel_err_px'] for s in segs):.3f}",
                f"{max(s['end_depth_err_mm'] for s in segs):.3f}",
                f"{min(s['min_view_margin_px'] for s in segs):.1f}",
                f"{max(r['tau_peak_fraction'] for r in ok):.2f}",
                f"{100 * max(r['saturated_fraction'] for r in ok):.2f} %",
                f"{min(r['joint_limit_dist_rad'] for r in ok):.3f}"]) + " |")
        lines += ["", "Peak |tau - g| per joint / limit (worst case): " + "; ".join(
            f"{label}: " + ", ".join(f"{v:.2f}" for v in np.max(
                [r["tau_peak_fraction_per_joint"] for r in runs if r["status"] == "ok"], axis=0))
            for label, _, _, runs in rows if any(r["status"] == "ok" for r in runs)), ""]
        lines += ["## Gains", "", "| gain | " + " | ".join(r[0] for r in rows) + " |",
                  "|---|" + "---|" * len(rows)]
        params = [controller_parameters(sc, {k: t.params.get(k, BASELINE[k]) for k in SPACE})
                  for _, t, _, _ in rows]
        for key in params[0]:
            lines.append(f"| {key} | " + " | ".join(str(p[key]) for p in params) + " |")
        lines.append("")
    lines += ["Plot: convergence.png (objective per trial, best feasible so far).", ""]
    text = "\n".join(lines)
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return text


def write_plot(path, study, title):
    """convergence.png: each trial's objective (feasible or not) and the best feasible."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    optuna = _optuna()
    done = sorted(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)),
                  key=lambda t: t.number)
    fig, ax = plt.subplots(figsize=(7, 4))
    feas = [t for t in done if all(c <= 0 for c in _constraints_of(t))]
    infeas = [t for t in done if t not in feas]
    ax.scatter([t.number for t in infeas], [t.value for t in infeas], marker="x", c="tab:red",
               s=18, label=f"infeasible ({len(infeas)})")
    ax.scatter([t.number for t in feas], [t.value for t in feas], c="tab:blue", s=18,
               label=f"feasible ({len(feas)})")
    best, xs, ys = math.inf, [], []
    for t in done:
        if t in feas:
            best = min(best, t.value)
        if math.isfinite(best):
            xs.append(t.number)
            ys.append(best)
    if xs:
        ax.step(xs, ys, where="post", c="tab:green", label="best feasible")
    base = next((t for t in done if t.user_attrs.get("baseline")), None)
    if base is not None:
        ax.axhline(base.value, ls="--", c="gray", label=f"scenario's gains ({base.value:.2f} s)")
    ax.set_xlabel("trial")
    ax.set_ylabel("worst segment's time to 1 px [s]")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def least_violation(study):
    """Return the finished trial of least total constraint violation (then least value)."""
    optuna = _optuna()
    done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    return min(done, key=lambda t: (sum(max(0.0, c) for c in _constraints_of(t)), t.value))


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------
def _num(name, raw, minimum=None, integer=False, positive=False):
    """Check a number option as the sweep does; raise TuneError."""
    from .sweep import _num as check, StudyError
    try:
        return check(name, raw, minimum=minimum, integer=integer, positive=positive)
    except StudyError as exc:
        raise TuneError(str(exc)) from None


def build_parser():
    """Return the argument parser of the CLI."""
    ap = argparse.ArgumentParser(
        prog=PROG, description="Robust CL-HBVS gain tuning (Optuna TPE with constraints) on "
        "Dask: each trial runs the scenario's whole schedule offline on perturbed plants "
        "(docs/tuning.md).")
    ap.add_argument("--scenario", required=True, help="scenario YAML (config/scenarios/)")
    ap.add_argument("--plant", default="ideal", help="base plant: ideal (the paper's), "
                    "realistic, or one of the scenario's plant: section (default ideal)")
    ap.add_argument("--trials", default="64", help="trials of the study (default 64)")
    ap.add_argument("--workers", default=None, help="LocalCluster worker processes "
                    "(default: every core)")
    ap.add_argument("--seed", default="0", help="seed of the sampler and the noise")
    ap.add_argument("--out", required=True, help="output directory (gains.yaml, report.md, "
                    "convergence.png, study.journal, runs.jsonl)")
    ap.add_argument("--scheduler", default=None, help="an existing Dask scheduler, "
                    "tcp://HOST:PORT (its workers need only this package installed)")
    ap.add_argument("--resume", action="store_true", help="continue the study in --out")
    ap.add_argument("--plants", default="4", help=f"perturbed plants per trial, 1-"
                    f"{len(PERTURBATIONS)} (default 4)")
    ap.add_argument("--duration", default=None, help="simulated time per run [s] (default: "
                    "the whole schedule)")
    ap.add_argument("--segment-s", default=None, help="run the schedule's segments this long "
                    "[s] instead of the scenario's switch period (a cheaper search; default: "
                    "the scenario's)")
    ap.add_argument("--tau-peak", default="0.5", help="bound of |tau - g| as a fraction of "
                    "the torque limits (default 0.5)")
    ap.add_argument("--max-saturation", default="0.05", help="largest fraction of ticks a "
                    "joint's command may be clamped (torque or rate; default 0.05)")
    ap.add_argument("--view-margin", default="2", help="tag corners at least this far inside "
                    "the image [px] (default 2)")
    ap.add_argument("--depth-goal", default="10", help="|z - z_hat| at each segment's end "
                    "[mm] (default 10: a hand-eye error biases z_hat by millimetres)")
    ap.add_argument("--pixel-goal", default="0.5", help="true pixel error at each segment's "
                    "end [px] (default 0.5)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def parse_config(args):
    """Validate the CLI's values into the config dict of :func:`run_tuning`."""
    from .core.scenario import ScenarioError
    from .sweep import _scenario_from_text
    try:
        with open(args.scenario, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise TuneError(f"--scenario: cannot read {args.scenario!r}: {exc.strerror}") from None
    sdir = os.path.dirname(os.path.abspath(args.scenario))
    try:
        sc = _scenario_from_text(text, sdir)
        sc.plant(args.plant)
    except (ScenarioError, yaml.YAMLError) as exc:
        raise TuneError(f"--scenario {args.scenario}: {str(exc).splitlines()[0]}") from None
    if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise TuneError(f"--scheduler: expected tcp://HOST:PORT, got {args.scheduler!r}")
    workers = None if args.workers is None else \
        _num("--workers", args.workers, minimum=1, integer=True)
    plants = _num("--plants", args.plants, minimum=1, integer=True)
    if plants > len(PERTURBATIONS):
        raise TuneError(f"--plants: at most {len(PERTURBATIONS)}, got {args.plants!r}")
    return {"scenario": args.scenario, "scenario_text": text, "scenario_dir": sdir,
            "scenario_sha256": hashlib.sha256(text.encode()).hexdigest(),
            "plant": args.plant, "trials": _num("--trials", args.trials, minimum=1,
                                                integer=True),
            "workers": workers, "scheduler": args.scheduler,
            "workers_label": "the scheduler's" if args.scheduler else
            str(workers or os.cpu_count()),
            "seed": _num("--seed", args.seed, minimum=0, integer=True), "plants": plants,
            "duration": None if args.duration is None else
            _num("--duration", args.duration, positive=True),
            "segment_s": None if args.segment_s is None else
            _num("--segment-s", args.segment_s, minimum=1.0 / sc.camera_rate_hz),
            "out": args.out, "resume": args.resume,
            "limits": Limits(view_margin_px=_num("--view-margin", args.view_margin, minimum=0),
                             max_saturation=_num("--max-saturation", args.max_saturation,
                                                 minimum=0),
                             tau_peak=_num("--tau-peak", args.tau_peak, positive=True),
                             depth_goal_mm=_num("--depth-goal", args.depth_goal, positive=True),
                             pixel_goal_px=_num("--pixel-goal", args.pixel_goal,
                                                positive=True)).as_dict()}, sc


def main(argv=None):
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    command = f"{PROG} " + " ".join(argv if argv is not None else sys.argv[1:])
    wall0 = time.perf_counter()
    try:
        cfg, sc = parse_config(args)
        study = run_tuning(cfg, args.quiet)
    except TuneError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ntune: interrupted; the finished trials are in {args.out}/study.journal, "
              f"continue with --resume", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - wall0
    cache = RunCache(os.path.join(cfg["out"], "runs.jsonl"))
    cache.close()
    best = best_feasible(study) or least_violation(study)
    params = {k: best.params.get(k, BASELINE[k]) for k in SPACE}
    gains_path = os.path.join(cfg["out"], "gains.yaml")
    write_gains(gains_path, sc, params, command, best.value)
    text = write_report(os.path.join(cfg["out"], "report.md"), cfg, sc, study, cache.runs,
                        wall, command)
    try:
        write_plot(os.path.join(cfg["out"], "convergence.png"), study,
                   f"{sc.name}, {cfg['plant']} plant: {cfg['plants']} perturbed plants")
    except Exception:                              # a plot never loses the results
        import traceback
        traceback.print_exc()
    if not args.quiet:
        part = text.split("## Per segment", 1)
        if len(part) == 2:
            print("## Per segment" + part[1].split("## Gains", 1)[0], file=sys.stderr)
    print(f"tune: {gains_path}; {os.path.join(cfg['out'], 'report.md')}")
    return 0


def main_cli():
    """Console-script entry point (``ros2 run clhbvs_ros tune``)."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    sys.exit(main())


if __name__ == "__main__":
    main_cli()
