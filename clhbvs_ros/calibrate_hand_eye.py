r"""Hand-eye calibration (``camera.flange_T_camera``) from views of the servoing tag.

Usage (from the activated venv; ``ros2 run clhbvs_ros calibrate_hand_eye`` takes the same)::

    python -m clhbvs_ros.calibrate_hand_eye --simulate --scenario config/scenarios/paper.yaml \
        --views 15 --pixel-noise 0.3 --seed 0 --out DIR
    python -m clhbvs_ros.calibrate_hand_eye --bag BAG --scenario FILE --out DIR
    python -m clhbvs_ros.calibrate_hand_eye --live --scenario FILE --views 15 --out DIR

The views: generated around the scenario's tag with its true mount (``--simulate``), or the
still moments of a recorded bag (``/joint_states`` + feature_node's ``/features/corners``,
recorded while the user guides the arm from pose to pose), or taken from the live topics
while the user guides the arm (``--live``: a view whenever the arm has been still, the tag
is seen and the pose is new; :mod:`clhbvs_ros.core.view_collector`). The scenario gives K,
the tag's side (or its board, ``tag.board``: every seen corner with its point id) and the
robot.

Writes DIR/report.json (per method: ``rotation_error_deg`` and ``translation_error_mm``
against the truth in simulation, residual px), DIR/residuals.png (per view) and
DIR/scenario.yaml: the scenario with the refined ``camera.flange_T_camera`` (the
controller's hand-eye); in simulation also ``camera.true_flange_T_camera`` (the simulated
camera keeps the true mount). Exit codes: 0 success, 2 bad input or a degenerate view set
(one line naming what is missing; no file written).
"""

import argparse
import json
import os
import sys

import numpy as np

from clhbvs_ros.core.hand_eye import (CalibrationError, OPENCV_METHODS, View, calibrate,
                                      errors_against, still_points)

#: corners of a still arm: joint speed below this [rad/s] over the still window
STILL_SPEED = 0.01


def _fmt_mount(R, t):
    return {"R": [[round(float(x), 9) for x in row] for row in np.asarray(R)],
            "t": [round(float(x), 9) for x in np.asarray(t)]}


def report(cal, truth=None, meta=None):
    """Return the report.json content of a :class:`~clhbvs_ros.core.hand_eye.Calibration`."""
    methods = {}
    for name, res in cal.methods.items():
        entry = {"residual_px_rms": res.rms_px,
                 "residual_px_per_view": [float(x) for x in res.residual_px],
                 "flange_T_camera": _fmt_mount(res.e_R_c, res.e_t_c),
                 "base_T_tag": _fmt_mount(res.b_R_t, res.b_t_t)}
        if truth is not None:
            entry["rotation_error_deg"], entry["translation_error_mm"] = \
                errors_against(res, *truth)
        methods[name] = entry
    out = dict(meta or {})
    out.update({"views_used": len(cal.views),
                "points_per_view": [len(v.pixels) for v in cal.views],
                "views_rejected": [{"index": i, "reason": r} for i, r in cal.rejected],
                "best_opencv": cal.best_opencv, "methods": methods})
    if truth is not None:
        out["true_flange_T_camera"] = _fmt_mount(*truth)
    return out


def plot_residuals(cal, path):
    """One PNG: each view's RMS reprojection residual per method (log scale)."""
    from clhbvs_ros.lib.plotting import plt
    names = list(cal.methods)
    n = len(cal.views)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * n + 2), 3.6))
    width = 0.8 / len(names)
    for k, name in enumerate(names):
        res = cal.methods[name]
        ax.bar(np.arange(n) + (k - (len(names) - 1) / 2) * width, res.residual_px, width,
               label=f"{name} ({res.rms_px:.3g} px)")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(n))
    ax.set_xlabel("view")
    ax.set_ylabel("RMS corner reprojection error [px]")
    ax.set_title("hand-eye residuals per view (tag pose fitted per method)")
    ax.legend(fontsize=7, ncol=3, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def calibrated_scenario(path, cal, keep_truth):
    """Return the scenario file's content with the refined mount as ``camera.flange_T_camera``.

    ``keep_truth``: write the file's own (true) mount as ``camera.true_flange_T_camera``
    so a simulation keeps imaging with it.
    """
    from clhbvs_ros.core.yaml_io import read_yaml
    from clhbvs_ros.core.scenario import ScenarioError
    data = read_yaml(path, "scenario", ScenarioError)
    s = data["scenario"]
    base = os.path.dirname(os.path.abspath(path))
    model = str(s["robot"]["model"])
    if not os.path.isabs(model) and os.path.isfile(os.path.join(base, model)):
        s["robot"]["model"] = os.path.abspath(os.path.join(base, model))
    cam = s["camera"]
    if keep_truth and "true_flange_T_camera" not in cam:
        cam["true_flange_T_camera"] = cam["flange_T_camera"]
    res = cal.methods["refined"]
    cam["flange_T_camera"] = _fmt_mount(res.e_R_c, res.e_t_c)
    s["name"] = f"{s.get('name', 'unnamed')}_calibrated"
    return data


def _write(args, cal, truth, meta):
    import yaml
    os.makedirs(args.out, exist_ok=True)
    rep = report(cal, truth, meta)
    with open(os.path.join(args.out, "report.json"), "w", encoding="utf-8") as f:
        json.dump(rep, f, indent=1)
    plot_residuals(cal, os.path.join(args.out, "residuals.png"))
    data = calibrated_scenario(args.scenario, cal, keep_truth=truth is not None)
    with open(os.path.join(args.out, "scenario.yaml"), "w", encoding="utf-8") as f:
        f.write(f"# {args.scenario} with camera.flange_T_camera from\n# python -m "
                f"clhbvs_ros.calibrate_hand_eye ({meta.get('source')}): the refined "
                f"hand-eye.\n")
        yaml.safe_dump(data, f, sort_keys=False, default_flow_style=None, width=100)
    return rep


def _summary(rep):
    lines = [f"calibrate_hand_eye: {rep['views_used']} views "
             f"({len(rep['views_rejected'])} rejected)"]
    for name, m in rep["methods"].items():
        err = ""
        if "rotation_error_deg" in m:
            err = (f"  error {m['rotation_error_deg']:.3f} deg "
                   f"{m['translation_error_mm']:.2f} mm")
        lines.append(f"  {name:10s} residual {m['residual_px_rms']:8.3f} px{err}")
    return "\n".join(lines)


# -- view sources -----------------------------------------------------------------------------
def views_from_bag(path, robot, joint_names, still_s=0.5, board=False):
    """Return the views at the still moments of a bag (joint states + feature_node's corners).

    A view per still interval (every joint slower than STILL_SPEED for ``still_s``): the
    median corners of the interval's frames and the median joint positions. ``board``: the
    corners are a board's, each with its point id in z (feature_node's ``board_tag_ids``).
    """
    from clhbvs_ros.bag_plot import read_bag
    bag = read_bag(path, ("/joint_states", "/franka/joint_states", "/features/corners"))
    js = bag.get("/joint_states") or bag.get("/franka/joint_states") or []
    corners = bag.get("/features/corners") or []
    if not js:
        raise CalibrationError(f"bag {path}: no /joint_states messages")
    t_js, q_js = [], []
    for t, m in js:
        idx = {n: i for i, n in enumerate(m.name)}
        if not all(n in idx for n in joint_names):
            continue
        t_js.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)
        q_js.append([m.position[idx[n]] for n in joint_names])
    if not t_js:
        raise CalibrationError(f"bag {path}: no joint state names {joint_names}")
    t_js, q_js = np.array(t_js), np.array(q_js)
    frames = []
    for _, m in corners:
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        pts = np.array([[p.x, p.y, p.z] if board else [p.x, p.y] for p in m.polygon.points]) \
            if m.polygon.points else None
        frames.append((t, pts))
    return views_from_stream(t_js, q_js, frames, robot, still_s)


def views_from_stream(t_js, q_js, frames, robot, still_s):
    """Group corner frames (t, points or None) into views at the arm's still intervals.

    ``points``: (4, 2) [u, v] of one tag, or (M, 3) [u, v, point id] of a board
    (:func:`~clhbvs_ros.core.hand_eye.still_points`).
    """
    speed = np.zeros(len(t_js))
    if len(t_js) > 1:
        dq = np.abs(np.diff(q_js, axis=0)) / np.maximum(np.diff(t_js), 1e-6)[:, None]
        speed[1:] = dq.max(axis=1)
    still = speed < STILL_SPEED
    views, group = [], []

    def close_group():
        if group and group[-1][0] - group[0][0] >= still_s:
            pix, ids = still_points([p for _, p, _ in group])
            q = np.median([qq for _, _, qq in group], axis=0)
            b_R_e, b_t_e = robot.ee_pose(q)
            views.append(View(b_R_e, b_t_e, pix, q, group[0][0], ids=ids))
        group.clear()

    for t, pix in frames:
        i = int(np.clip(np.searchsorted(t_js, t), 0, len(t_js) - 1))
        if still[max(i - 1, 0):i + 1].all() and abs(t_js[i] - t) < 0.1:
            if group and np.abs(q_js[i] - group[-1][2]).max() > 1e-3:
                close_group()
            group.append((t, pix, q_js[i]))
        else:
            close_group()
    close_group()
    return views


def _simulate(args, sc):
    from clhbvs_ros.core.hand_eye import simulate_views
    from clhbvs_ros.core.robot_model import RobotModel
    robot = RobotModel(sc.model_path, sc.ee_frame)
    views = simulate_views(sc, robot, args.views, args.pixel_noise, args.seed,
                           motion=args.motion)
    if len(views) < args.views:
        print(f"calibrate_hand_eye: only {len(views)} of {args.views} generated poses were "
              f"reachable with the tag in the image", file=sys.stderr)
    return views


def main(argv=None):
    """CLI; returns the exit code."""
    from clhbvs_ros.core.scenario import load_scenario, ScenarioError
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.calibrate_hand_eye",
                                 description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--simulate", action="store_true",
                     help="generate views around the scenario's tag with its true mount")
    src.add_argument("--bag", help="a recorded bag with /joint_states and /features/corners")
    src.add_argument("--live", action="store_true",
                     help="take the views from the live topics while the arm is guided "
                     "(until --views views or Ctrl-C)")
    ap.add_argument("--scenario", required=True, help="scenario YAML (K, tag side, robot)")
    ap.add_argument("--out", required=True, help="directory for report.json, residuals.png, "
                    "scenario.yaml")
    ap.add_argument("--views", type=int, default=15,
                    help="simulate: views to generate; live: views to take")
    ap.add_argument("--pixel-noise", type=float, default=0.3,
                    help="simulate: corner noise std [px]")
    ap.add_argument("--seed", type=int, default=0, help="simulate: random seed")
    ap.add_argument("--motion", choices=("general", "one-axis"), default="general",
                    help="simulate: general poses, or rotations about the optical axis only "
                    "(a degenerate set)")
    ap.add_argument("--still-s", type=float, default=0.5,
                    help="bag, live: the arm still this long makes a view [s]")
    ap.add_argument("--joint-prefix", default=None,
                    help="bag, live: joint-name prefix (default: the model's)")
    ap.add_argument("--namespace", default="",
                    help="live: the nodes' namespace (franka.launch.py's namespace:=NS); "
                    "relative topic names go under it")
    ap.add_argument("--joint-states-topic", default="joint_states",
                    help="live: joint states (an FR3 under franka_ros2: "
                    "franka/joint_states, the 1 kHz stream)")
    ap.add_argument("--features-topic", default="features/corners",
                    help="live: feature_node's corners")
    ap.add_argument("--still-speed", type=float, default=0.01,
                    help="live: still below this joint speed (norm) [rad/s]")
    ap.add_argument("--min-rotation-deg", type=float, default=5.0,
                    help="live: a new view rotates the flange this much from every view "
                    "taken [deg]")
    args = ap.parse_args(argv)
    try:
        if args.views < 1:
            raise CalibrationError(f"--views must be >= 1, got {args.views}")
        if args.pixel_noise < 0:
            raise CalibrationError(f"--pixel-noise must be >= 0, got {args.pixel_noise}")
        sc = load_scenario(args.scenario)
        meta = {"scenario": os.path.abspath(args.scenario), "K": sc.K.tolist(),
                "tag_side_m": sc.tag_side_m, "methods_opencv": list(OPENCV_METHODS),
                "board_tag_ids": list(sc.board.tag_ids) if sc.board is not None else None}
        truth = None
        if args.simulate:
            views = _simulate(args, sc)
            truth = (sc.true_e_R_c, sc.true_e_t_c)
            meta.update(source="simulate", views_requested=args.views,
                        pixel_noise_px=args.pixel_noise, seed=args.seed, motion=args.motion)
        else:
            from clhbvs_ros.core.robot_model import RobotModel
            from clhbvs_ros.configure import model_names
            robot = RobotModel(sc.model_path, sc.ee_frame)
            prefix = args.joint_prefix or model_names(sc.model_path)[0]
            names = [f"{prefix}joint{i}" for i in range(1, 8)]
        if args.live:
            from clhbvs_ros.hand_eye_live import check_options, main_views
            check_options(args)
            views = main_views(args, robot, names, meta, sc.board is not None)
        elif args.bag:
            if not os.path.exists(args.bag):
                raise CalibrationError(f"--bag: no such bag {args.bag!r}")
            views = views_from_bag(args.bag, robot, names, args.still_s, sc.board is not None)
            meta.update(source=f"bag {os.path.abspath(args.bag)}")
        cal = calibrate(sc.K, sc.tag_side_m, views, sc.board)
        rep = _write(args, cal, truth, meta)
    except (ScenarioError, CalibrationError) as exc:
        print(f"calibrate_hand_eye: error: {exc}", file=sys.stderr)
        return 2
    print(_summary(rep))
    print(f"wrote {os.path.join(args.out, 'report.json')}, residuals.png, scenario.yaml")
    return 0


def main_cli():
    """Console-script entry point (``ros2 run clhbvs_ros calibrate_hand_eye ...``)."""
    sys.exit(main())


if __name__ == "__main__":
    main_cli()
