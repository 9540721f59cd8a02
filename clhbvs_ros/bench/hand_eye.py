"""Hand-eye calibration accuracy against the truth, offline; prints tables.

Usage: ``python -m clhbvs_ros.bench.hand_eye [--scenario FILE ...] [--seeds N] [--views N]
[--pixel-noise S] [--views-sweep 6,10,15,25,40] [--json OUT]``

1. Per scenario, seeds 0..N-1 (the views of ``python -m clhbvs_ros.calibrate_hand_eye
   --simulate --seed S``): the median over the seeds of each method's rotation and
   translation error against the true mount, and the refined result's ratio to the best
   OpenCV method (the lower median among the five, separately in rotation and translation).
   A board scenario (``tag.board``) uses every seen corner; the same views restricted to
   the corners of the tag that holds Q give the one-tag comparison.
2. ``--views-sweep``: the refined result's median errors against the number of views (how
   many views reach 0.1 deg); for a board also those of its views' one tag.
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
    """Return {method: (rotation errors [deg], translation errors [mm])} over the seeds.

    A board scenario adds ``one_tag``: {method: (...)} of the same views restricted to the
    corners of the tag that holds Q (views without it dropped), and ``points_per_view``:
    the points of every accepted view.
    """
    from ..core.hand_eye import calibrate, errors_against, simulate_views, tag_views
    from ..core.robot_model import RobotModel
    robot = RobotModel(scenario.model_path, scenario.ee_frame)
    board = scenario.board
    out = {}

    def add(into, cal):
        for name, res in cal.methods.items():
            r, t = errors_against(res, scenario.true_e_R_c, scenario.true_e_t_c)
            into.setdefault(name, ([], []))
            into[name][0].append(r)
            into[name][1].append(t)
    for seed in seeds:
        sim = simulate_views(scenario, robot, views, noise, seed)
        cal = calibrate(scenario.K, scenario.tag_side_m, sim, board)
        add(out, cal)
        if board is not None:
            out.setdefault("points_per_view", []).extend(len(v.pixels) for v in cal.views)
            q_tag = board.tag_ids.index(board.tag_of(scenario.feature_index))
            add(out.setdefault("one_tag", {}),
                calibrate(scenario.K, scenario.tag_side_m, tag_views(sim, q_tag), board))
    return out


def medians(errs):
    """Return {method: (median rotation [deg], median translation [mm])} and the ratios."""
    med = {n: (float(np.median(e[0])), float(np.median(e[1]))) for n, e in errs.items()
           if n not in ("one_tag", "points_per_view")}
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
        errs = run(sc, args.views, args.pixel_noise, range(args.seeds))
        med, (best_r, best_t), ratio = medians(errs)
        wall = time.perf_counter() - t0
        print(f"\n{path} ({wall / args.seeds:.1f} s per seed)")
        print("| method | median rotation error [deg] | median translation error [mm] |")
        print("|---|---|---|")
        for name, (r, t) in med.items():
            print(f"| {name} | {r:.3f} | {t:.2f} |")
        print(f"refined / best OpenCV: rotation {ratio[0]:.2f} (vs {best_r}), translation "
              f"{ratio[1]:.3f} (vs {best_t})")
        result[path] = {"medians": med, "ratio": ratio, "best": [best_r, best_t]}
        if "one_tag" in errs:
            one = medians(errs["one_tag"])[0]
            print(f"the same views, Q's tag only (4 corners): refined "
                  f"{one['refined'][0]:.3f} deg {one['refined'][1]:.2f} mm; best closed form "
                  f"{min(v[0] for n, v in one.items() if n != 'refined'):.3f} deg")
            result[path]["one_tag_medians"] = one
            pts, n_all = np.asarray(errs["points_per_view"]), sc.board.n_points
            print(f"points per view: mean {np.mean(pts):.2f}, {np.mean(pts == n_all):.0%} of "
                  f"the {len(pts)} views with all {n_all}, fewest {pts.min()}")
            result[path]["points_per_view"] = pts.tolist()
        if args.views_sweep:
            board = sc.board is not None
            print("| views | refined median rotation [deg] | translation [mm] |"
                  + (" Q's tag only: rotation [deg] | translation [mm] |" if board else ""))
            print("|---|---|---|" + ("---|---|" if board else ""))
            sweep, sweep_one = {}, {}
            for n in [int(v) for v in args.views_sweep.split(",")]:
                e = run(sc, n, args.pixel_noise, range(args.seeds))
                sweep[n] = medians(e)[0]["refined"]
                row = f"| {n} | {sweep[n][0]:.3f} | {sweep[n][1]:.2f} |"
                if board:
                    sweep_one[n] = medians(e["one_tag"])[0]["refined"]
                    row += f" {sweep_one[n][0]:.3f} | {sweep_one[n][1]:.2f} |"
                print(row, flush=True)
            result[path]["views_sweep"] = sweep
            if board:
                result[path]["views_sweep_one_tag"] = sweep_one
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
