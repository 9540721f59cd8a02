"""What a tuning study writes: gains.yaml, report.md and convergence.png.

``gains.yaml`` is a controller_node parameter file of the best feasible trial's gains (the
least violating one if none is feasible); ``report.md`` sets them beside the scenario's
gains per segment, worst case over the perturbed plants.
"""

import math
import os

import numpy as np
import yaml

from .objective import BASELINE, gains_of, HAND_EYE_ROT_DEG, HAND_EYE_TRANS_M, \
    PIXEL_NOISE_PX, SPACE, worst_segments
from .search import best_feasible, constraint_violations, least_violation, quiet_optuna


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
    optuna = quiet_optuna()
    done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    base = next((t for t in done if t.user_attrs.get("baseline")), None)
    best = best_feasible(study)
    lim = cfg["limits"]
    n_feasible = sum(all(c <= 0 for c in constraint_violations(t)) for t in done
                     if t.user_attrs.get("complete_runs", True))    # every plant ran
    stopped = [t.user_attrs.get("stopped_early") for t in done]
    skipped = sum(t.user_attrs.get("runs_skipped", 0) for t in done)
    lines = [f"# Gain tuning: scenario {sc.name}, {cfg['plant']} plant", "",
             f"`{command}`", "",
             f"{len(done)} trials ({n_feasible} feasible), {cfg['plants']} perturbed plants "
             f"each; wall time of this invocation {wall_s:.0f} s on {cfg['workers_label']} "
             f"worker(s), {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the "
             f"end. Stopped early (their other plants not waited for, {skipped} runs): "
             f"{stopped.count('infeasible')} trials infeasible, {stopped.count('dominated')} no "
             f"better than the best feasible one.", "",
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
    optuna = quiet_optuna()
    done = sorted(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)),
                  key=lambda t: t.number)
    fig, ax = plt.subplots(figsize=(7, 4))
    feas = [t for t in done if all(c <= 0 for c in constraint_violations(t))]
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
