"""Hand-eye calibration accuracy against the truth, offline; prints tables.

Usage: ``python -m clhbvs_ros.bench.hand_eye [--scenario FILE ...] [--seeds N] [--views N]
[--pixel-noise S] [--views-sweep 6,10,15,25,40] [--json OUT]``

1. Per scenario, seeds 0..N-1 (the views of ``python -m clhbvs_ros.calibrate_hand_eye
   --simulate --seed S``): the median over the seeds of each method's rotation and
   translation error against the true mount, and the refined result's ratio to the best
   OpenCV method (the lower median among the five, separately in rotation and translation).
2. ``--views-sweep``: the refined result's median errors against the number of views (how
   many views reach 0.1 deg).
"""

import argparse
import json
import platform
import sys
import time

import numpy as np


def run(scenario, views, noise, seeds):
    """{method: (rotation errors [deg], translation errors [mm])} over the seeds."""
    from ..core.hand_eye import calibrate, errors_against, simulate_views
    from ..core.robot_model import RobotModel
    robot = RobotModel(scenario.model_path, scenario.ee_frame)
    out = {}
    for seed in seeds:
        cal = calibrate(scenario.K, scenario.tag_side_m,
                        simulate_views(scenario, robot, views, noise, seed))
        for name, res in cal.methods.items():
            r, t = errors_against(res, scenario.true_e_R_c, scenario.true_e_t_c)
            out.setdefault(name, ([], []))
            out[name][0].append(r)
            out[name][1].append(t)
    return out


def medians(errs):
    """{method: (median rotation [deg], median translation [mm])}, and the ratios."""
    med = {n: (float(np.median(r)), float(np.median(t))) for n, (r, t) in errs.items()}
    closed = {n: v for n, v in med.items() if n != "refined"}
    best_r = min(closed, key=lambda n: closed[n][0])
    best_t = min(closed, key=lambda n: closed[n][1])
    ratio = (med["refined"][0] / closed[best_r][0], med["refined"][1] / closed[best_t][1])
    return med, (best_r, best_t), ratio


def main(argv=None):
    """CLI; returns the exit code."""
    from ..core.scenario import load_scenario
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.hand_eye",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", nargs="+", default=["config/scenarios/paper.yaml"])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--views", type=int, default=15)
    ap.add_argument("--pixel-noise", type=float, default=0.3)
    ap.add_argument("--views-sweep", default="", help="comma-separated view counts")
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    print(f"machine: {platform.machine()}, {platform.processor() or '?'}; seeds "
          f"0..{args.seeds - 1}, {args.views} views, {args.pixel_noise} px noise")
    result = {}
    for path in args.scenario:
        sc = load_scenario(path)
        t0 = time.perf_counter()
        med, (best_r, best_t), ratio = medians(run(sc, args.views, args.pixel_noise,
                                                   range(args.seeds)))
        wall = time.perf_counter() - t0
        print(f"\n{path} ({wall / args.seeds:.1f} s per calibration)")
        print("| method | median rotation error [deg] | median translation error [mm] |")
        print("|---|---|---|")
        for name, (r, t) in med.items():
            print(f"| {name} | {r:.3f} | {t:.2f} |")
        print(f"refined / best OpenCV: rotation {ratio[0]:.2f} (vs {best_r}), translation "
              f"{ratio[1]:.3f} (vs {best_t})")
        result[path] = {"medians": med, "ratio": ratio, "best": [best_r, best_t]}
        if args.views_sweep:
            print("| views | refined median rotation [deg] | translation [mm] |")
            print("|---|---|---|")
            sweep = {}
            for n in [int(v) for v in args.views_sweep.split(",")]:
                m, _, _ = medians(run(sc, n, args.pixel_noise, range(args.seeds)))
                sweep[n] = m["refined"]
                print(f"| {n} | {m['refined'][0]:.3f} | {m['refined'][1]:.2f} |")
            result[path]["views_sweep"] = sweep
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
