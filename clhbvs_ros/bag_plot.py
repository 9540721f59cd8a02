r"""Fig. 5 PNG, CSV and a Table II-style summary from recorded bags (sim or real robot).

Usage::

    python -m clhbvs_ros.bag_plot BAG [BAG2] --png fig5.png --csv run.csv \\
        [--labels CL-HBVS Ad-HBVS] [--feature-index I] [--x-true X Y Z] [--table table.md]

Reads the controller's diagnostics (/clhbvs/e_v, /clhbvs/e_omega, /clhbvs/x_hat,
/clhbvs/scalars), /homography/points (pixels of Q), /joint_states,
/effort_controller/commands and, when present (simulation), the run's truth:
/ground_truth/scenario (the scenario's name, translation feature index and b_x of its
corners, published by sim_bridge) and /ground_truth/tag_corners (true depth z of Q).
Without ground truth (a real robot) give ``--feature-index`` (default 0, Q1) and, for the
x~ panel, ``--x-true`` (b_x of Q measured otherwise, as the paper's experiment did with a
pose estimate); the x~ and z panels are left empty without them. The paper's Table II
values are printed beside the rows only for the paper's scenario.
"""

import argparse
import csv
import os
import sys

import numpy as np

TABLE_TIMES = (24.0, 49.0, 74.0, 99.0)


def read_bag(path, topics=None):
    """Return {topic: list of (t [s], message)} of the topics used here (or ``topics``)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    wanted = {"/clhbvs/e_v", "/clhbvs/e_omega", "/clhbvs/x_hat", "/clhbvs/scalars",
              "/homography/points", "/joint_states", "/effort_controller/commands",
              "/franka/joint_states",             # franka_ros2's 1 kHz joint states
              "/ground_truth/tag_corners", "/ground_truth/scenario", "/clhbvs/reference",
              "/clhbvs/scene/corners",          # Remark 4 reconstruction (base frame)
              "/clhbvs/calibration_health"}     # its check against the tag's known shape
    wanted = set(topics) if topics is not None else wanted
    out = {t: [] for t in wanted}
    from pathlib import Path
    with AnyReader([Path(path).resolve()],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, t_ns, raw in reader.messages(connections=conns):
            out[conn.topic].append((t_ns * 1e-9, reader.deserialize(raw, conn.msgtype)))
    return out


def _stamp(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _interp(t, ts, vs):
    ts = np.asarray(ts, dtype=float)
    vs = np.asarray(vs, dtype=float)
    if ts.size == 0:
        return np.full((len(t),) + vs.shape[1:], np.nan)
    if vs.ndim == 1:
        return np.interp(t, ts, vs, left=np.nan, right=np.nan)
    return np.column_stack([np.interp(t, ts, vs[:, j], left=np.nan, right=np.nan)
                            for j in range(vs.shape[1])])


def run_info(bag):
    """Return the run's truth from /ground_truth/scenario (dict; {} when the bag has none)."""
    import json
    msgs = bag.get("/ground_truth/scenario") or []
    return json.loads(msgs[0][1].data) if msgs else {}


def series(bag, label, x_true=None, dt=0.01, feature_index=None):
    """Resample a bag's topics on a common time grid (step dt) for :func:`plot_fig5`.

    The translation feature and its true b_x come from the bag's /ground_truth/scenario;
    ``feature_index`` and ``x_true`` override them (and stand in on a real robot's bag).
    """
    info = run_info(bag)
    fi = int(feature_index if feature_index is not None else info.get("feature_index", 0))
    if x_true is None and "corners_world" in info:
        x_true = info["corners_world"][fi]
    ev = bag["/clhbvs/e_v"]
    if not ev:
        raise ValueError("the bag has no /clhbvs/e_v (controller diagnostics)")
    t_ev = [_stamp(m) for _, m in ev]
    t = np.arange(t_ev[0], t_ev[-1] + 1e-9, dt)
    S = {"t": t, "label": label, "scenario": info.get("name"), "feature_index": fi,
         "x_true": x_true}
    if "switch_period_s" in info:         # 1 s before each switch, as the paper's 24, 49, ...
        S["table_times"] = tuple((k + 1) * info["switch_period_s"] - 1.0
                                 for k in range(len(info["sequence"])))
    S["u_err"] = _interp(t, t_ev, [m.vector.x for _, m in ev])
    S["v_err"] = _interp(t, t_ev, [m.vector.y for _, m in ev])
    ew = bag["/clhbvs/e_omega"]
    S["rot_err"] = _interp(t, [_stamp(m) for _, m in ew],
                           [np.linalg.norm([m.vector.x, m.vector.y, m.vector.z]) for _, m in ew])
    sc = bag["/clhbvs/scalars"]
    t_sc = [_stamp(m) for _, m in sc]

    def scalar(name):
        return _interp(t, t_sc, [dict(zip(m.name, m.position)).get(name, np.nan)
                                 for _, m in sc])
    S["alpha"] = scalar("alpha")
    S["z_hat"] = scalar("z_hat")
    pts = [(_stamp(m), m.polygon.points[fi]) for _, m in bag["/homography/points"]
           if len(m.polygon.points) > fi]
    S["u"] = _interp(t, [p[0] for p in pts], [p[1].x for p in pts])
    S["v"] = _interp(t, [p[0] for p in pts], [p[1].y for p in pts])
    # references: piecewise constant, the median of u - u~ between reference switches
    switches = [tt for tt, _ in bag.get("/clhbvs/reference", [])][1:]
    seg = np.searchsorted(np.asarray(switches), t, side="right")
    for key, err in (("u", "u_err"), ("v", "v_err")):
        ref = np.full(t.size, np.nan)
        for k in np.unique(seg):
            d = (S[key] - S[err])[seg == k]
            if np.any(np.isfinite(d)):
                ref[seg == k] = np.nanmedian(d)
        S[f"{key}_r"] = ref
    gt = bag["/ground_truth/tag_corners"]
    gt = [m for _, m in gt if len(m.polygon.points) > fi]
    S["z"] = _interp(t, [_stamp(m) for m in gt], [m.polygon.points[fi].z for m in gt])
    S["z_r"] = S["alpha"] * S["z"]                   # alpha = z_r / z
    xs = bag["/clhbvs/x_hat"]
    points = [[m.point.x, m.point.y, m.point.z] for _, m in xs]
    x_hat = _interp(t, [_stamp(m) for _, m in xs], points)
    S["x_err"] = np.linalg.norm(x_hat - np.asarray(x_true), axis=1) if x_true is not None \
        else np.full(t.size, np.nan)
    js = bag.get("/franka/joint_states") or bag["/joint_states"]   # 1 kHz when recorded
    S["q"] = _interp(t, [_stamp(m) for _, m in js], [list(m.position)[:7] for _, m in js])
    cmd = bag["/effort_controller/commands"]
    S["tau"] = _interp(t, [tt for tt, _ in cmd], [list(m.data)[:7] for _, m in cmd])
    S["tau_label"] = "commanded tau"       # without g(q) when the robot compensates gravity
    # Remark 4: the reconstructed corners and their largest error against the truth
    rc = [(_stamp(m), [[p.x, p.y, p.z] for p in m.polygon.points])
          for _, m in bag.get("/clhbvs/scene/corners", []) if m.polygon.points]
    S["corners_t"] = np.array([r[0] for r in rc])
    S["corners_hat"] = np.array([r[1] for r in rc]) if rc else np.zeros((0, 4, 3))
    S["corners_true"] = np.asarray(info["corners_world"]) if "corners_world" in info else None
    S["corner_err"] = np.full(t.size, np.nan)
    S["health"] = [(_stamp(m), st.level, st.message, {kv.key: kv.value for kv in st.values})
                   for _, m in bag.get("/clhbvs/calibration_health", []) for st in m.status]
    if rc and S["corners_true"] is not None and \
            S["corners_hat"].shape[1:] == S["corners_true"].shape:
        err = np.linalg.norm(S["corners_hat"] - S["corners_true"], axis=2).max(axis=1)
        S["corner_err"] = _interp(t, S["corners_t"], err)
    return S


def corners_markdown(S):
    """Remark 4 table: reconstructed vs true corners [mm] 1 s before each switch."""
    if S["corners_t"].size == 0:
        return ""
    truth = S["corners_true"]
    lines = [f"{S['label']}: Remark 4 reconstruction of the tag's corners (base frame)", "",
             "| t [s] | corner | estimated x, y, z [mm] | true x, y, z [mm] | error [mm] |",
             "|---|---|---|---|---|"]
    for ts in S.get("table_times", TABLE_TIMES):
        if ts > S["t"][-1] + 1e-9:
            continue
        i = int(np.argmin(np.abs(S["corners_t"] - ts)))
        for j, c in enumerate(S["corners_hat"][i]):
            est = ", ".join(f"{1e3 * v:.2f}" for v in c)
            if truth is not None and j < len(truth):
                tru = ", ".join(f"{1e3 * v:.2f}" for v in truth[j])
                err = f"{1e3 * np.linalg.norm(c - truth[j]):.3f}"
            else:
                tru, err = "-", "-"
            lines.append(f"| {ts:.0f} | Q{j + 1} | {est} | {tru} | {err} |")
    return "\n".join(lines) + "\n"


def health_markdown(S):
    """Calibration health table (controller_node's /clhbvs/calibration_health).

    1 s before each switch: the reconstructed tag's side against the known one, the learned
    point's drift.
    """
    if not S.get("health"):
        return ""
    lines = [f"{S['label']}: calibration health (Remark 4 tag vs its known side; learned "
             f"point across reference switches)", "",
             "| t [s] | status | reconstructed side [mm] | known side [mm] | scale error [%] "
             "| learned point drift [mm] |", "|---|---|---|---|---|---|"]
    times = np.array([h[0] for h in S["health"]])
    for ts in S.get("table_times", TABLE_TIMES):
        if ts > S["t"][-1] + 1e-9 or not np.any(times <= ts + 1e-9):
            continue
        _, level, message, v = S["health"][int(np.nonzero(times <= ts + 1e-9)[0][-1])]
        status = "OK" if level == 0 else "FLAGGED"
        lines.append(f"| {ts:.0f} | {status} | {v.get('reconstructed_side_mm', '-')} | "
                     f"{v.get('known_side_mm', '-')} | {v.get('scale_error_percent', '-')} | "
                     f"{v.get('learned_point_drift_mm', '-')} |")
    last = S["health"][-1]
    lines += ["", f"last status: {'OK' if last[1] == 0 else 'FLAGGED'}: {last[2]}"]
    return "\n".join(lines) + "\n"


def table(S):
    """Rows (t, z, z_hat, |z - z_hat|, u~, v~, ||e_omega||) 1 s before each switch."""
    rows = []
    for ts in S.get("table_times", TABLE_TIMES):
        if ts > S["t"][-1] + 1e-9:
            continue
        i = int(np.argmin(np.abs(S["t"] - ts)))
        rows.append((ts, S["z"][i], S["z_hat"][i], abs(S["z"][i] - S["z_hat"][i]),
                     S["u_err"][i], S["v_err"][i], S["rot_err"][i]))
    return rows


PAPER_TABLE_II = {24.0: (0.4650, 0.4678), 49.0: (0.4128, 0.4166), 74.0: (0.3669, 0.3689),
                  99.0: (0.4131, 0.4170)}


def table_markdown(S):
    """Table II analog (the paper's experimental values beside it for its scenario)."""
    paper = S.get("scenario") in (None, "paper")
    where = f"scenario {S['scenario']}, " if S.get("scenario") else ""
    lines = [f"{S['label']} ({where}Q{S.get('feature_index', 0) + 1}):", "",
             "| t [s] | z [m] | z_hat [m] | abs(z - z_hat) [mm] | u~ [px] | v~ [px] | "
             "norm(e_omega) [rad] |" + (" paper: z / z_hat [m] |" if paper else ""),
             "|---|---|---|---|---|---|---|" + ("---|" if paper else "")]
    for ts, z, zh, dz, u, v, w in table(S):
        row = (f"| {ts:.0f} | {z:.4f} | {zh:.4f} | {1e3 * dz:.3f} | {u:+.3f} | "
               f"{v:+.3f} | {w:.2e} |")
        if paper:
            pz, pzh = PAPER_TABLE_II.get(ts, (np.nan, np.nan))
            row += f" {pz:.4f} / {pzh:.4f} |"
        lines.append(row)
    return "\n".join(lines) + "\n"


def write_csv(S, path):
    """One row per time step: t, errors, alpha, depths, x~, q1..q7, tau1..tau7."""
    keys = ["t", "u_err", "v_err", "u", "v", "u_r", "v_r", "alpha", "rot_err", "x_err", "z",
            "z_hat", "z_r"]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(keys + [f"q{j}" for j in range(1, 8)] + [f"tau{j}" for j in range(1, 8)])
        for i in range(S["t"].size):
            w.writerow([f"{S[k][i]:.6g}" for k in keys]
                       + [f"{v:.6g}" for v in S["q"][i]] + [f"{v:.6g}" for v in S["tau"][i]])


def main(argv=None):
    """CLI; returns the exit code (2 on bad input)."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bag_plot")
    ap.add_argument("bags", nargs="+", help="one bag, or two (e.g. CL and Ad)")
    ap.add_argument("--labels", nargs="*", default=None)
    ap.add_argument("--png", default=None)
    ap.add_argument("--csv", default=None, help="CSV of the first bag")
    ap.add_argument("--table", default=None, help="Markdown Table II analog")
    ap.add_argument("--feature-index", type=int, default=None,
                    help="index of the translation feature Q (0 = Q1) (default: the bag's "
                    "/ground_truth/scenario, else 0)")
    ap.add_argument("--x-true", nargs=3, type=float, default=None,
                    help="true b_x of Q [m] (default: the bag's /ground_truth/scenario; "
                    "without it the x~ panel is empty)")
    args = ap.parse_args(argv)
    labels = args.labels or [os.path.basename(os.path.normpath(b)) for b in args.bags]
    runs = []
    for bag, label in zip(args.bags, labels):
        try:
            runs.append(series(read_bag(bag), label, args.x_true,
                               feature_index=args.feature_index))
        except Exception as exc:
            print(f"bag_plot: error: {bag}: {exc}", file=sys.stderr)
            return 2
    if args.png:
        from .lib.plotting import plot_fig5
        plot_fig5(runs, args.png, title=" vs ".join(labels))
    if args.csv:
        write_csv(runs[0], args.csv)
    parts = [[table_markdown(S), corners_markdown(S), health_markdown(S)] for S in runs]
    text = "\n".join("\n".join(p for p in run if p) for run in parts)
    print(text)
    if args.table:
        with open(args.table, "w", encoding="utf-8") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
