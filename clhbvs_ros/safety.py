r"""safety.json of a simulated first run (demo_sim.sh --first-run), from what the arm applied.

::

    python -m clhbvs_ros.safety --applied DIR/applied.npz --events DIR/sequence.jsonl \
        [--bag DIR/bag] --out DIR/safety.json

``applied.npz`` is sim_bridge's ``applied_log``: each 1 ms step's effort command (what the
effort interface applied: the controller's command while effort_controller is active, 0
otherwise), the torque the arm got (the position hold's while inactive), the camera's
position and the controller manager's events; ``sequence.jsonl`` the arming sequence's
transitions (clhbvs_ros.nodes.sequencer). Figures (robot time = sim time):

* ``max_step_Nm_per_ms``: the largest change of one joint's effort command between two
  steps, over the whole run (start, activation, arming, stop, deactivation);
  ``max_step_applied_Nm_per_ms``: the same of the applied torque (position hold included);
* ``torque_at_activation_Nm``: max |tau| of the first command applied after activation;
* ``arm_motion_after_stop_mm``: the camera's largest displacement in the 1 s after the stop
  (the Ctrl-C);
* with a kill (a controller that stopped commanding while effort_controller was active):
  ``guard_reaction_ms`` from the last command the arm received to the deactivation, and
  ``arm_motion_after_kill_mm`` in the 1 s after that last command;
* with ``--bag``: ``z_err_mm`` (|z - z_hat| of the translation feature) and the pixel error
  of its point, ``u_err_px`` and ``v_err_px`` (Table II's u~ and v~), ``pixel_err_px`` the
  larger, ``pixel_err_norm_px`` their norm, at the end of segment 1 (switch_period_s after
  arming, or the stop if earlier).
"""

import argparse
import json
import sys

import numpy as np


def load_events(path):
    """Return the sequence's transitions: list of dicts (event, text, wall, sim_t)."""
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.strip():
                out.append(json.loads(line))
    return out


def _first(events, name):
    return next((e for e in events if e["event"] == name), None)


def _motion_mm(t, cam, t0, span=1.0):
    """Largest camera displacement [mm] in [t0, t0 + span] from its position at t0."""
    i0 = int(np.searchsorted(t, t0))
    sel = (t >= t0) & (t <= t0 + span)
    if i0 >= len(t) or not sel.any():
        return None
    covered = float(t[sel][-1] - t0)
    d = np.linalg.norm(cam[sel] - cam[i0], axis=1).max() * 1e3
    return round(float(d), 3), round(covered, 3)


def figures(applied, events, bag=None):
    """Return the safety figures as a dict (the content of safety.json)."""
    t = applied["t"]
    dt_ms = float(np.median(np.diff(t))) * 1e3
    effort, torque, cam = applied["effort"], applied["applied"], applied["camera"]
    active, fresh = applied["active"], applied["fresh"]
    cm_events = json.loads(str(applied["events"]))
    d_eff = np.abs(np.diff(np.vstack([np.zeros(7), effort]), axis=0)).max(axis=1)
    d_app = np.abs(np.diff(np.vstack([np.zeros(7), torque]), axis=0)).max(axis=1)
    k = int(np.argmax(d_eff))
    out = {"steps": int(len(t)), "t_start_s": round(float(t[0]), 3),
           "t_end_s": round(float(t[-1]), 3),
           "max_step_Nm_per_ms": round(float(d_eff.max() / dt_ms), 4),
           "max_step_at_s": round(float(t[k]), 3),
           "max_step_applied_Nm_per_ms": round(float(d_app.max() / dt_ms), 4),
           "max_abs_effort_Nm": round(float(np.abs(effort).max()), 3),
           "controller_manager_events": [[round(a, 3), b] for a, b in cm_events]}
    t_act = next((a for a, b in cm_events if b == "activated"), None)
    if t_act is not None:
        first = np.where(active & fresh & (t >= t_act - 1e-9))[0]
        if first.size:
            out["t_activated_s"] = round(float(t_act), 3)
            out["torque_at_activation_Nm"] = round(float(np.abs(effort[first[0]]).max()), 4)
    for name in ("armed", "stop", "fault", "guard", "deactivated"):
        e = _first(events, name)
        if e is not None and e.get("sim_t") is not None:
            out[f"t_{name}_s"] = round(float(e["sim_t"]), 3)
    stop = _first(events, "stop")
    if stop is not None and stop.get("sim_t") is not None:
        m = _motion_mm(t, cam, float(stop["sim_t"]))
        if m is not None:
            out["arm_motion_after_stop_mm"], out["after_stop_covered_s"] = m
    if _first(events, "fault") is not None:
        fault_t = float(_first(events, "fault")["sim_t"])
        # the last command the arm received before the controller went silent
        last = np.where(fresh & active)[0]
        deact = [a for a, b in cm_events if b.startswith("deactivated") and a >= fault_t - 1.0]
        if last.size:
            t_last = float(t[last[-1]])
            out["t_last_command_s"] = round(t_last, 3)
            if deact:
                out["guard_reaction_ms"] = round((deact[0] - t_last) * 1e3, 1)
            m = _motion_mm(t, cam, t_last)
            if m is not None:
                out["arm_motion_after_kill_mm"], out["after_kill_covered_s"] = m
    if bag is not None and "t_armed_s" in out and "t_stop_s" in out:
        out.update(convergence(bag, out["t_armed_s"], out.get("t_stop_s")))
    return out


def convergence(bag_path, t_armed, t_stop):
    """|z - z_hat| [mm] and the pixel error [px] at the end of segment 1 after arming."""
    from clhbvs_ros.bag_plot import read_bag, run_info, series
    bag = read_bag(bag_path)
    S = series(bag, "run")
    period = run_info(bag).get("switch_period_s", np.inf)
    t_end = t_armed + period
    if t_stop is not None:
        t_end = min(t_end, t_stop)
    t_end -= 0.02                       # the last sample before the stop
    i = int(np.argmin(np.abs(S["t"] - t_end)))
    z_err = abs(S["z"][i] - S["z_hat"][i]) * 1e3
    u, v = abs(float(S["u_err"][i])), abs(float(S["v_err"][i]))
    px = max(u, v)                       # Table II's u~ and v~ columns
    return {"segment1_end_s": round(float(S["t"][i]), 3), "z_err_mm": round(float(z_err), 4),
            "u_err_px": round(u, 4), "v_err_px": round(v, 4), "pixel_err_px": round(px, 4),
            "pixel_err_norm_px": round(float(np.hypot(u, v)), 4),
            "converged": bool(z_err < 1.0 and px < 1.0)}


def main(argv=None):
    """CLI: write safety.json, print it."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.safety",
                                 description="safety.json of a simulated first run")
    ap.add_argument("--applied", required=True, help="sim_bridge's applied_log (.npz)")
    ap.add_argument("--events", required=True, help="the sequence's events (JSON lines)")
    ap.add_argument("--bag", default=None, help="the run's bag (convergence)")
    ap.add_argument("--out", required=True, help="safety.json to write")
    args = ap.parse_args(argv)
    try:
        applied = np.load(args.applied)
        events = load_events(args.events)
    except (OSError, ValueError) as exc:
        sys.exit(f"safety: error: {exc}")
    out = figures(applied, events, args.bag)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(json.dumps({k: v for k, v in out.items() if k != "controller_manager_events"}))


if __name__ == "__main__":
    main()
