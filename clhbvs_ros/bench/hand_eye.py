"""Hand-eye calibration accuracy against the truth, offline; prints tables.

Usage: ``python -m clhbvs_ros.bench.hand_eye [--scenario FILE ...] [--seeds N] [--views N]
[--pixel-noise S] [--views-sweep 6,10,15,25,40] [--json OUT]``

1. Per scenario, seeds 0..N-1 (the views of ``python -m clhbvs_ros.calibrate_hand_eye
   --simulate --seed S``): the median over the seeds of each method's rotation and
   translation error against the true mount, and the refined result's ratio to the best
   OpenCV method (the lower median among the five, separately in rotation and translation).
2. ``--views-sweep``: the refined result's median errors against the number of views (how
   many views reach 0.1 deg).
3. ``--health``: the smallest hand-eye error the calibration health check flags. Offline
   runs of the first segment (25 s, torque limits and latency compensation on) with only
   the controller's mount perturbed (rotation about each camera axis, translation along
   each): at 24 s the reconstructed tag's side error against the tolerance
   (core.health.SCALE_TOLERANCE) and |z - z_hat|.
"""

import argparse
import json
import platform
import sys
import time

import numpy as np


def run(scenario, views, noise, seeds):
    """Return {method: (rotation errors [deg], translation errors [mm])} over the seeds."""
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
    """Return {method: (median rotation [deg], median translation [mm])} and the ratios."""
    med = {n: (float(np.median(r)), float(np.median(t))) for n, (r, t) in errs.items()}
    closed = {n: v for n, v in med.items() if n != "refined"}
    best_r = min(closed, key=lambda n: closed[n][0])
    best_t = min(closed, key=lambda n: closed[n][1])
    ratio = (med["refined"][0] / closed[best_r][0], med["refined"][1] / closed[best_t][1])
    return med, (best_r, best_t), ratio


def health_run(scenario, rotvec_deg=(0, 0, 0), dt_mm=(0, 0, 0), duration=25.0):
    """Return (tag side error, |z - z_hat| [mm]) at 24 s with a perturbed controller mount.

    The controller's mount is the true one perturbed in the camera frame by ``rotvec_deg``
    and ``dt_mm``; the camera images with the true one.
    """
    import dataclasses
    from ..core.geometry import rotation_from_axis_angle
    from ..core.offline_sim import OfflineSimulation
    sc = dataclasses.replace(
        scenario, true_e_R_c=scenario.true_e_R_c, true_e_t_c=scenario.true_e_t_c,
        e_R_c=scenario.true_e_R_c @ rotation_from_axis_angle(np.radians(rotvec_deg)),
        e_t_c=scenario.true_e_t_c + scenario.true_e_R_c @ (1e-3 * np.asarray(dt_mm, float)))
    sim = OfflineSimulation(sc, "cl", torque_limits=True, latency_compensation=True)
    m = sim.run(duration).metrics
    s = [x for x in m["samples"] if abs(x["t"] - (duration - 1.0)) < 0.05][0]
    return s["tag_scale_err"], 1e3 * abs(s["z"] - s["z_hat"])


def health_table(scenario, rotations=(0.25, 0.5, 1.0, 2.0), translations=(5.0, 10.0, 20.0)):
    """Print the health check's verdicts for perturbed controller mounts.

    Rotations about the camera's x and y axes (they tilt the depth direction), one about
    its optical axis z; translations along x and z.
    """
    from ..core.health import SCALE_TOLERANCE
    print(f"\nhealth check (flag: |side error| > {100 * SCALE_TOLERANCE:.1f} %), first "
          f"segment, 24 s")
    print("| controller's hand-eye error | tag side error [%] | abs(z - z_hat) [mm] | flagged |")
    print("|---|---|---|---|")
    cases = [("true", (0, 0, 0), (0, 0, 0))]
    for axis, name in ((0, "x"), (1, "y")):
        for a in rotations:
            cases.append((f"{a:g} deg about camera {name}", np.eye(3)[axis] * a, (0, 0, 0)))
    cases.append((f"{rotations[-1]:g} deg about camera z", (0, 0, rotations[-1]), (0, 0, 0)))
    for axis, name in ((0, "x"), (2, "z")):
        for d in translations:
            cases.append((f"{d:g} mm along camera {name}", (0, 0, 0), np.eye(3)[axis] * d))
    rows = []
    for label, rv, dt in cases:
        scale, dz = health_run(scenario, rv, dt)
        flagged = bool(abs(scale) > SCALE_TOLERANCE)
        rows.append((label, scale, dz, flagged))
        print(f"| {label} | {100 * scale:+.3f} | {dz:.3f} | {'yes' if flagged else 'no'} |",
              flush=True)
    return rows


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
    ap.add_argument("--health", action="store_true",
                    help="only the health check's table (offline runs, the first scenario)")
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    if args.health:
        health_table(load_scenario(args.scenario[0]))
        return 0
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
