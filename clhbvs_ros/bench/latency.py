r"""Latency sweep: camera latency x plant x compensation on the paper's schedule (offline).

Each run is the offline simulator (:mod:`clhbvs_ros.core.offline_sim`) on the paper's
scenario, CL-HBVS, 30 Hz camera, torque and rate limits on, for ``duration`` seconds:

* latency: each frame's measurement reaches the controller this long after its capture
  (the realistic plant adds its +- 10 ms jitter);
* plant: ``ideal`` (the paper's) or ``realistic`` (:mod:`clhbvs_ros.core.plant`);
* compensation ``off``: the paper's law as printed; ``on``: latency compensation
  (:mod:`clhbvs_ros.core.latency`), the gain ramp (``RAMP_S``) at the start and after each
  switch, and - on a plant with friction - the Gaz friction model added to the command.

Reported per run, from the ground truth (not the controller's delayed measurement): the
time each segment takes to converge (|u~|, |v~| < 1 px, |ln alpha| < 0.01, ||e_omega|| <
0.01 rad until the next switch), whether the tag stayed in view, and |u~|, |v~|, ||e_omega||
and |z - z_hat| at 24/49/74/99 s.

Usage::

    python -m clhbvs_ros.bench.latency [--duration 100] [--workers 2] [--out sweep.json]
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import os
import sys
import time

LATENCIES_S = (0.0, 0.033, 0.066, 0.100, 0.150)
PLANTS = ("ideal", "realistic")
COMPENSATION = ("off", "on")
#: Gain ramp [s] at the start of servoing and after each switch when compensation is on.
RAMP_S = 0.3
#: Goals for compensation on, realistic plant, latency <= 100 ms.
GOAL_PX, GOAL_ROT, GOAL_DEPTH, GOAL_MAX_LATENCY = 0.3, 2e-3, 1e-3, 0.100


def run_one(latency_s, plant_name, compensation, duration, scenario_path=None):
    """One run; returns a dict of its figures (JSON-ready)."""
    from ..core.offline_sim import OfflineSimulation
    from ..core.scenario import load_scenario
    from ..lib.paths import config_path
    sc = load_scenario(scenario_path or config_path("scenarios", "paper.yaml"))
    plant = sc.plant(plant_name)
    on = compensation == "on"
    sim = OfflineSimulation(sc, "cl", torque_limits=True, vision_delay_s=latency_s,
                            plant=plant, latency_compensation=on,
                            switch_ramp_s=RAMP_S if on else 0.0,
                            friction_compensation=on and plant.friction is not None)
    t0 = time.perf_counter()
    try:
        m = sim.run(duration).metrics
    except FloatingPointError as exc:               # diverged: reported as such
        return {"latency_s": latency_s, "plant": plant_name, "compensation": compensation,
                "diverged": str(exc), "wall_s": time.perf_counter() - t0}
    samples = [{"t": s["t"], "u_err": s["u_err_true"], "v_err": s["v_err_true"],
                "rot_err": s["rot_err_true"], "depth_err": abs(s["z"] - s["z_hat"])}
               for s in m["samples"]]
    return {"latency_s": latency_s, "plant": plant_name, "compensation": compensation,
            "segments": [{"reference": s["reference"], "converged_s": s["converged_true_s"],
                          "tag_always_in_view": s["tag_always_in_view"]}
                         for s in m["segments"]],
            "samples": samples, "max_abs_tau": max(m["max_abs_tau"]),
            "x_err_below_1cm_s": m["x_err_below_1cm_s"], "wall_s": m["wall_time_s"],
            "real_time_factor": m["real_time_factor"]}


def worst_px(r):
    """Return the largest |u~|, |v~| of a run's samples [px]."""
    return max(max(abs(s["u_err"]), abs(s["v_err"])) for s in r["samples"])


def meets_goal(r):
    """Return True when a run meets the goals.

    Every segment converged with the tag in view; |u~|, |v~| <= 0.3 px, ||e_omega|| <=
    2e-3 rad and |z - z_hat| <= 1 mm at every sample.
    """
    if "diverged" in r or not r["samples"]:
        return False
    segs_ok = all(s["converged_s"] is not None and s["tag_always_in_view"]
                  for s in r["segments"])
    return segs_ok and all(abs(s["u_err"]) <= GOAL_PX and abs(s["v_err"]) <= GOAL_PX
                           and s["rot_err"] <= GOAL_ROT and s["depth_err"] <= GOAL_DEPTH
                           for s in r["samples"])


def sweep(duration=100.0, workers=2, latencies=LATENCIES_S, plants=PLANTS,
          compensation=COMPENSATION, progress=True):
    """Run every combination in ``workers`` processes; return the list of run dicts."""
    jobs = [(lat, pl, comp) for pl in plants for comp in compensation for lat in latencies]
    t0 = time.perf_counter()
    out = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(run_one, lat, pl, comp, duration) for lat, pl, comp in jobs]
        for i, f in enumerate(futs):
            r = f.result()
            out.append(r)
            if progress:
                print(f"  latency sweep {i + 1}/{len(jobs)}: {r['plant']}, "
                      f"{1e3 * r['latency_s']:.0f} ms, compensation {r['compensation']}: "
                      f"{'meets the goals' if meets_goal(r) else 'misses the goals'} "
                      f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    return out


def markdown(runs, duration):
    """Return the sweep as Markdown lines (a table per plant)."""
    lines = [f"Offline harness, paper scenario and schedule, CL-HBVS, {duration:.0f} s per "
             "run, 30 Hz camera, torque and rate limits on; errors from the ground truth. "
             f"Compensation on = latency compensation + {RAMP_S:g} s gain ramp (start and "
             "switches) + the Gaz friction model on the realistic plant; off = the paper's "
             "law. Converged: \\|u~\\|, \\|v~\\| < 1 px, \\|ln alpha\\| < 0.01, "
             "\\|\\|e_omega\\|\\| < 0.01 rad "
             "until the next switch, time after the segment's start ('-': never). Goal "
             f"(compensation on, realistic, latency <= {1e3 * GOAL_MAX_LATENCY:.0f} ms): "
             f"every segment converged with the tag in view, \\|u~\\|, \\|v~\\| <= {GOAL_PX} px, "
             f"e_omega <= {GOAL_ROT:g} rad, \\|z - z_hat\\| <= {GOAL_DEPTH * 1e3:g} mm at "
             "24/49/74/99 s.", ""]
    for plant in dict.fromkeys(r["plant"] for r in runs):
        lines += [f"**{plant} plant**", "",
                  "| latency [ms] | compensation | converged per segment [s] | tag in view "
                  "| max(\\|u~\\|, \\|v~\\|) [px] at 24/49/74/99 s | e_omega [rad] | "
                  "\\|z - z_hat\\| [m] "
                  "| goals met |", "|---|---|---|---|---|---|---|---|"]
        for r in (r for r in runs if r["plant"] == plant):
            head = f"| {1e3 * r['latency_s']:.0f} | {r['compensation']} |"
            if "diverged" in r:
                lines.append(f"{head} diverged: {r['diverged'][:60]} | - | - | - | - | **no** |")
                continue
            segs = " / ".join("-" if s["converged_s"] is None else f"{s['converged_s']:.1f}"
                              for s in r["segments"])
            view = "yes" if all(s["tag_always_in_view"] for s in r["segments"]) else \
                "no (" + ", ".join(f"{i + 1}" for i, s in enumerate(r["segments"])
                                   if not s["tag_always_in_view"]) + ")"
            px = " / ".join(f"{max(abs(s['u_err']), abs(s['v_err'])):.3g}"
                            for s in r["samples"])
            rot = " / ".join(f"{s['rot_err']:.1e}" for s in r["samples"])
            dep = " / ".join(f"{s['depth_err']:.1e}" for s in r["samples"])
            goal = r["compensation"] == "on" and r["plant"] == "realistic" and \
                r["latency_s"] <= GOAL_MAX_LATENCY + 1e-9
            met = ("yes" if meets_goal(r) else "**no**") if goal else \
                ("(yes)" if meets_goal(r) else "(no)")
            lines.append(f"{head} {segs} | {view} | {px} | {rot} | {dep} | {met} |")
        lines.append("")
    lines.append("'(yes)', '(no)': outside the goal's scope, for comparison.")
    return lines


def main(argv=None):
    """CLI: run the sweep, print the Markdown, optionally write JSON."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.latency",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=100.0, help="seconds per run")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out", default=None, help="write the runs as JSON here")
    args = ap.parse_args(argv)
    if not args.duration > 0 or args.workers < 1:
        print("latency: error: --duration must be > 0 and --workers >= 1", file=sys.stderr)
        return 2
    runs = sweep(args.duration, args.workers)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump({"duration_s": args.duration, "runs": runs}, f, indent=2)
    print("\n".join(markdown(runs, args.duration)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
