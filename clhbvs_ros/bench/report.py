r"""Every performance figure of the project in one run, against its goal and its peers.

Usage (environment of .venv/env.sh; ``bash scripts/bench.sh`` does all of it)::

    python -m clhbvs_ros.bench.report [--smoke] [--out bench] [--visp-exe PATH]

Writes ``OUT/REPORT.md`` (tables: figure, value, goal, peer measured in the same run,
whether the goal is met; machine information), ``OUT/report.json`` (the same numbers) and
``OUT/closed_loop.png`` (error curves of the four controllers). ``--smoke`` shortens
every measurement (about ten seconds of measuring; CI runs it) and writes the same files;
its figures are not representative. Exit code 0 when every section ran (goals missed
are reported, not errors), 1 when a section failed (its row says why).

Sections: core (control tick, offline real-time factor, homography vs OpenCV and ViSP,
accuracy vs noise), vision (detectors on rendered frames, R_tilde / alpha accuracy, image
-> homography latency across processes), ROS (joint_state -> command at 1 kHz, with the
bare rclpy echo node as peer), simulation (render, free-run, lockstep), CPU (CPU s per
sim s of every demo process, lockstep and realtime, a bare rclpy echo pair as peer), closed loop
(CL-HBVS, Ad-HBVS, 2 1/2-D VS and point IBVS on the paper's schedule), studies (the Dask
sweep on 1 and 2 workers, scheduler overhead).
"""

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
import traceback

import numpy as np

from .vision_accuracy import homography_accuracy, rotation_accuracy, run_visp


class Report:
    """Rows of figures, grouped by section, rendered as Markdown."""

    def __init__(self):
        self.rows = []
        self.notes = []
        self.errors = []
        self.extra = {}

    def add(self, section, figure, value, goal="", peer="", met=None):
        """Add one figure; ``met`` True / False / None (no goal)."""
        self.rows.append({"section": section, "figure": figure, "value": value, "goal": goal,
                          "peer": peer, "met": met})
        mark = {True: "met", False: "NOT met", None: ""}[met]
        print(f"  {figure}: {value}  [{goal}] {peer} {mark}", flush=True)

    def fail(self, section, exc):
        """Record a section that could not run."""
        msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
        self.errors.append((section, msg))
        self.rows.append({"section": section, "figure": "(section failed)", "value": msg,
                          "goal": "", "peer": "", "met": False})
        traceback.print_exc()


def _pct(a, q):
    a = np.asarray(a, dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def _machine():
    import mujoco
    import pinocchio
    info = {"date (UTC)": datetime.datetime.now(datetime.timezone.utc).strftime(
        "%Y-%m-%d %H:%M"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "cpu": _cpu_model(), "os": platform.platform(), "python": platform.python_version(),
        "numpy": np.__version__, "mujoco": mujoco.__version__,
        "pinocchio": pinocchio.__version__}
    try:
        import cv2
        info["opencv"] = cv2.__version__
    except ImportError:
        pass
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, cwd=os.path.dirname(__file__), timeout=10)
        dirty = [line for line in subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
            text=True, timeout=10, cwd=os.path.dirname(__file__)).stdout.splitlines()
            if not line[3:].startswith("bench/")]           # the report being rewritten
        info["commit"] = rev.stdout.strip() + (" (with local changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def _cpu_model():
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


# -- core ---------------------------------------------------------------------------------
def section_core(rep, sc, smoke, visp):
    """Control tick, offline real-time factor, homography time and accuracy."""
    from .core import bench_homography, bench_realtime, bench_tick
    p50, p99 = bench_tick(sc, 2000 if smoke else 20000)
    rep.add("core", "control tick (Pinocchio kinematics + law (25) + learning (30))",
            f"p50 {p50:.1f} us, p99 {p99:.1f} us", "p50 <= 50 us", "", p50 <= 50.0)
    duration = 3.0 if smoke else 100.0
    rtf, wall = bench_realtime(sc, duration)
    rep.add("core", f"offline {duration:.0f} s ideal run, 30 Hz camera: real-time factor",
            f"{rtf:.1f} (wall {wall:.1f} s)", ">= 20", "", rtf >= 20.0)
    ours, cv = bench_homography(300 if smoke else 3000)
    peer = f"OpenCV findHomography + decomposeHomographyMat {cv:.1f} us (ours/OpenCV " \
           f"{ours / cv:.1f}x)"
    if visp.get("homography_us"):
        v = visp["homography_us"][0]
        peer += f"; ViSP vpHomography::DLT + computeDisplacement {v:.1f} us (ours/ViSP " \
                f"{ours / v:.1f}x)"
    rep.add("core", "homography of 4 points: estimate + decompose + select, p50",
            f"{ours:.1f} us", "<= 1 ms (a 1 kHz tick; it runs once per 30 Hz image)", peer,
            ours <= 1000.0)
    for sigma, ours_err, cv_err in homography_accuracy(sc, 100 if smoke else 1000):
        rep.add("core", f"R_tilde error vs pixel noise sigma = {sigma} px (median)",
                f"{ours_err:.2e} rad", "<= OpenCV's (same points)",
                f"OpenCV best-of-4 solutions {cv_err:.2e} rad", ours_err <= cv_err * 1.05)


# -- vision -------------------------------------------------------------------------------
def section_vision(rep, sc, smoke, frames, visp):
    """Detectors on rendered frames, R_tilde / alpha accuracy, latency across processes."""
    from .bridge import bench_detection
    det, n = bench_detection(frames=frames)
    mine = det["apriltag-python (AprilTag 3)"]
    peers = [f"{name}: {v[0]:.2f} ms, {v[1]:.3f} px, found {v[2]}/{n}"
             for name, v in det.items() if not name.startswith("apriltag-python")]
    if visp.get("detect_ms"):
        found = visp["detect_frames"]
        peers.append(f"ViSP {visp['visp_version'][0]} vpDetectorAprilTag: "
                     f"{visp['detect_ms'][0]:.2f} ms, {visp['corner_error_px'][0]:.3f} px "
                     f"({visp['corner_error_px'][1]:.3f} px after removing its mean offset "
                     f"({visp['corner_offset_px'][0]:+.2f}, {visp['corner_offset_px'][1]:+.2f}) "
                     f"px), found {int(found[1])}/{int(found[0])}")
    else:
        peers.append(f"ViSP: {visp.get('note', 'not run')}")
    rep.add("vision", f"tag detection on {n} rendered 640x480 frames: time p50 / p99",
            f"{mine[0]:.2f} / {mine[3]:.2f} ms", "p50 <= 3 ms (the 5 ms end-to-end budget)",
            "; ".join(peers), mine[0] <= 3.0)
    rep.add("vision", "tag corner error vs ground truth (mean)", f"{mine[1]:.3f} px",
            "<= 0.05 px", "(peers in the row above)", mine[1] <= 0.05)
    (rot, alpha), (rot0, alpha0) = rotation_accuracy(sc, frames)
    rep.add("vision", f"R_tilde from detected corners vs truth over {len(rot)} frames "
            "(reference normal held fixed, homography_node's default)",
            f"median {np.median(rot):.2e}, max {np.max(rot):.2e} rad", "<= 1e-3 rad",
            f"plain homography decomposition: median {np.median(rot0):.2e}, max "
            f"{np.max(rot0):.2e} rad", bool(np.max(rot) <= 1e-3))
    rep.add("vision", "alpha_1 = z_r / z from detected corners vs truth",
            f"median {np.median(alpha):.2e}, max {np.max(alpha):.2e}", "<= 1e-3",
            f"plain decomposition: median {np.median(alpha0):.2e}, max {np.max(alpha0):.2e}",
            bool(np.max(alpha) <= 1e-3))
    from .ros import vision_latency
    seconds = 3.0 if smoke else 10.0
    shm = vision_latency(seconds, True)
    default = vision_latency(seconds, False)
    rep.add("vision", "image stamp -> homography publish across processes, shared-memory "
            "Fast DDS profile", f"p50 {_pct(shm, 50):.1f} ms, p99 {_pct(shm, 99):.1f} ms "
            f"({shm.size} frames)", "p50 <= 5 ms",
            f"default Fast DDS (UDP): p50 {_pct(default, 50):.1f} ms, p99 "
            f"{_pct(default, 99):.1f} ms", _pct(shm, 50) <= 5.0)


# -- ROS ----------------------------------------------------------------------------------
def section_ros(rep, smoke):
    """controller_node at 1 kHz against the bare rclpy echo node."""
    from .ros import _ECHO, _ECHO_EVENTS, _LIB, _config, round_trip
    seconds = 2.0 if smoke else 60.0
    ctl = [os.path.join(_LIB, "controller_node"), "--ros-args", "--params-file",
           _config("controller_node.yaml"), "-p", "switch_period_s:=0.0"]
    lat, missed, ticks = round_trip(ctl, seconds)
    peer, peer_missed, _ = round_trip([sys.executable, "-c", _ECHO], seconds)
    ev, ev_missed, _ = round_trip([sys.executable, "-c", _ECHO_EVENTS], seconds)
    over1, over2 = 100 * np.mean(lat > 1), 100 * np.mean(lat > 2)
    load = os.getloadavg()[0]
    rep.add("ROS", f"controller_node joint_state -> command at 1 kHz, {seconds:.0f} s",
            f"p50 {_pct(lat, 50):.3f} ms, p99 {_pct(lat, 99):.3f} ms; > 1 ms {over1:.2f} %, "
            f"> 2 ms {over2:.3f} %, unanswered {missed}/{int(seconds * 1000)} (load average "
            f"{load:.1f})",
            "p50 <= the EventsExecutor echo's, p99 <= 1 ms",
            f"bare rclpy echo node with the EventsExecutor (the controller's): p50 "
            f"{_pct(ev, 50):.3f} ms, p99 {_pct(ev, 99):.3f} ms, unanswered {ev_missed} "
            f"(controller/peer p50 {_pct(lat, 50) / _pct(ev, 50):.2f}x); with the default "
            f"executor: p50 {_pct(peer, 50):.3f} ms, p99 {_pct(peer, 99):.3f} ms, unanswered "
            f"{peer_missed}",
            bool(_pct(lat, 50) <= _pct(ev, 50) and _pct(lat, 99) <= 1.0))
    rep.add("ROS", "controller_node joint-state callback to the command's publish call "
            "(every 10th tick, /clhbvs/scalars)",
            f"p50 {_pct(ticks, 50):.0f} us, p99 {_pct(ticks, 99):.0f} us",
            "p50 <= 60 us", "", _pct(ticks, 50) <= 60.0)


# -- simulation ---------------------------------------------------------------------------
def section_sim(rep, smoke):
    """Render time, free-run real-time factor, lockstep rate of the bridge."""
    from .bridge import _measure, bench_render
    p50, p99 = bench_render(10 if smoke else 60)
    rep.add("simulation", "render 640x480 (no shadows, no MSAA)",
            f"p50 {p50:.1f} ms, p99 {p99:.1f} ms", "<= 33 ms (one 30 Hz period)", "",
            p99 <= 33.0)
    seconds = 2.0 if smoke else 10.0
    free = _measure("freerun", seconds, answer=False)
    if free is None:
        raise RuntimeError("free-run: no joint states received")
    rep.add("simulation", "bridge free-run with the 30 Hz camera: real-time factor",
            f"{free['rtf']:.2f} ({free['images_per_s']:.0f} images / wall s)", ">= 1.0", "",
            free["rtf"] >= 1.0)
    lock = _measure("lockstep", seconds, answer=True)
    if lock is None:
        raise RuntimeError("lockstep: no joint states received")
    rep.add("simulation", "bridge lockstep with a trivial controller process",
            f"{lock['steps_per_s']:.0f} steps / s", ">= 1000 (faster than real time)", "",
            lock["steps_per_s"] >= 1000.0)


def section_cpu(rep, smoke):
    """CPU s per sim s of every demo process, lockstep and realtime, next to the echo pair."""
    from . import cpu
    res = cpu.measure(lockstep_s=4.0 if smoke else 10.0, realtime_s=4.0 if smoke else 12.0,
                      peer_s=2.0 if smoke else 10.0, log=lambda line: print(line, flush=True))
    rep.extra["cpu"] = {"figures": res, "markdown": cpu.table(res) + ["", cpu.notes(res)]}
    rt = res["modes"]["realtime"]["procs"]
    peer = res["peer"]
    echo = peer["echo"]["run"]
    pair = echo + peer["publisher"]["run"]
    run = {n: rt[n]["run"] for n in cpu.NODES}
    run["feature_node + homography_node"] = run["feature_node"] + run["homography_node"]
    run["total"] = sum(rt[n]["run"] for n in cpu.NODES)
    alls = {n: rt[n]["all"] for n in cpu.NODES}
    alls["feature_node + homography_node"] = alls["feature_node"] + alls["homography_node"]
    alls["total"] = sum(alls[n] for n in cpu.NODES)
    for name, goal in cpu.GOALS.items():
        rep.add("CPU", f"realtime demo: {name}, CPU s per sim s while sim time advances",
                f"{run[name]:.2f} (start-up included: {alls[name]:.2f})", f"<= {goal:.2f}",
                f"bare rclpy echo node at 1 kHz {echo:.2f} CPU s/s ({run[name] / echo:.1f}x), "
                f"echo pair {pair:.2f} ({run[name] / pair:.1f}x)", run[name] <= goal)
    ls = res["modes"]["lockstep"]
    rtf = ls["window_sim_s"] / ls["window_wall_s"]
    total = sum(ls["procs"][n]["run"] for n in cpu.NODES)
    rep.add("CPU", "lockstep demo: real-time factor while sim time advances (total CPU s "
            "per sim s)", f"{rtf:.2f} ({total:.2f})", ">= 0.8", "", rtf >= 0.8)


def section_studies(rep, smoke):
    """Dask sweep: runs/min on 1 and 2 workers, scheduler overhead (clhbvs_ros.bench.sweep)."""
    from .sweep import measure
    f = measure(runs=4 if smoke else 16, duration=0.5 if smoke else 5.0,
                repeat=1 if smoke else 2, log=lambda line: print("  " + line, flush=True))
    load = (f"load average {f['load_before']:.1f} -> {f['load_after']:.1f} on "
            f"{os.cpu_count()} cores")
    rep.add("studies", "sweep on 2 Dask workers vs 1 (runs/min ratio)",
            f"{f['ratio_2_to_1']:.2f}x ({f['workers_2']['runs_per_min']:.0f} vs "
            f"{f['workers_1']['runs_per_min']:.0f} runs/min)", ">= 1.8x", load,
            f["ratio_2_to_1"] >= 1.8)
    rep.add("studies", "sweep scheduler overhead per run (1 worker)",
            f"{f['overhead_pct']:.1f} % ({1000.0 * f['overhead_per_run_s']:.0f} ms)", "<= 5 %",
            f"plain loop peer: 1-worker wall {f['overhead_vs_loop_pct']:+.0f} % vs the loop",
            f["overhead_pct"] <= 5.0)


# -- closed loop --------------------------------------------------------------------------
CLOSED_LOOP = (("cl", 1.0), ("ad", 1.0), ("2.5d", 1.0), ("ibvs", 1.0), ("2.5d", 0.5),
               ("ibvs", 0.5))


def section_closed_loop(rep, sc, smoke, out_dir):
    """Run the four controllers on the paper's schedule (offline harness); plot them."""
    from ..core.offline_sim import LABELS, OfflineSimulation
    duration = 3.0 if smoke else 100.0
    runs = []
    for name, depth_scale in CLOSED_LOOP:
        sim = OfflineSimulation(sc, name, depth_scale=depth_scale)
        res = sim.run(duration)
        label = LABELS[name] + ("" if depth_scale == 1.0 or name in ("cl", "ad")
                                else f", Z* x {depth_scale:g}")
        runs.append((label, name, depth_scale, res))
        print(f"  closed loop {label}: {res.metrics['wall_time_s']:.1f} s wall", flush=True)
    table = []
    for label, name, depth_scale, res in runs:
        m = res.metrics
        last = {k: float(res.series[k][-1]) for k in ("u_err", "v_err", "rot_err")}
        depth = [abs(s["z"] - s["z_hat"]) for s in m["samples"]] if name in ("cl", "ad") \
            else None
        table.append({"controller": label, "x_err_below_1cm_s": m["x_err_below_1cm_s"],
                      "segments": m["segments"], "tag_always_in_view": m["tag_always_in_view"],
                      "final": last, "depth_error_at_samples_m": depth,
                      "max_abs_tau": max(m["max_abs_tau"]), "wall_time_s": m["wall_time_s"]})
    rep.extra["closed_loop"] = {"duration_s": duration, "runs": table}
    cl = table[0]
    t1 = cl["x_err_below_1cm_s"]
    rep.add("closed loop", "CL-HBVS: ||x_tilde|| < 1 cm (first segment)",
            f"{t1} s", "<= 5 s", f"Ad-HBVS: {table[1]['x_err_below_1cm_s']} s (no learning)",
            t1 is not None and t1 <= 5.0)
    if cl["depth_error_at_samples_m"]:
        worst = max(cl["depth_error_at_samples_m"])
        ad = max(table[1]["depth_error_at_samples_m"])
        rep.add("closed loop", "CL-HBVS: |z - z_hat| at 24/49/74/99 s (worst)",
                f"{worst:.1e} m", "<= 1e-3 m", f"Ad-HBVS: {ad:.2f} m", worst <= 1e-3)
    _plot_closed_loop(runs, os.path.join(out_dir, "closed_loop.png"), sc)


def section_latency(rep, smoke):
    """Latency x plant x compensation sweep (clhbvs_ros.bench.latency), 100 s runs."""
    from . import latency as lat
    duration = 3.0 if smoke else 100.0
    runs = lat.sweep(duration, workers=2,
                     latencies=(0.0, 0.1) if smoke else lat.LATENCIES_S)
    rep.extra["latency"] = {"duration_s": duration, "runs": runs,
                            "markdown": lat.markdown(runs, duration)}

    def scope(comp):
        return [r for r in runs if r["plant"] == "realistic" and r["compensation"] == comp
                and r["latency_s"] <= lat.GOAL_MAX_LATENCY + 1e-9]
    on, off = scope("on"), scope("off")
    ok = sum(lat.meets_goal(r) for r in on)
    rep.add("latency", "realistic plant, compensation on, latency 0-100 ms: runs meeting "
            "every goal", f"{ok}/{len(on)}", f"{len(on)}/{len(on)}",
            f"compensation off: {sum(lat.meets_goal(r) for r in off)}/{len(off)}",
            ok == len(on))
    for r in on:
        if r["latency_s"] == 0.1 and r.get("samples"):
            worst = lat.worst_px(r)
            base = [o for o in off if o["latency_s"] == 0.1 and o.get("samples")]
            peer = "compensation off: " + (f"{lat.worst_px(base[0]):.3g} px" if base
                                           else "diverged")
            rep.add("latency", "realistic plant, 100 ms, compensation on: worst |u~|, |v~| "
                    "at 24/49/74/99 s", f"{worst:.3g} px", f"<= {lat.GOAL_PX} px", peer,
                    worst <= lat.GOAL_PX)


def _plot_closed_loop(runs, path, sc):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for label, name, _, res in runs:
        t, S = res.t, res.series
        style = {"cl": "-", "ad": "-", "2.5d": "--", "ibvs": ":"}[name]
        ax[0].semilogy(t, np.hypot(S["u_err"], S["v_err"]) + 1e-6, style, label=label, lw=1)
        ax[1].semilogy(t, S["rot_err"] + 1e-9, style, label=label, lw=1)
        if name in ("cl", "ad"):
            ax[2].semilogy(t, np.abs(S["z"] - S["z_hat"]) + 1e-9, style, label=label, lw=1)
    ax[0].set_ylabel("pixel error of Q [px]")
    ax[1].set_ylabel("||e_omega|| [rad]")
    ax[2].set_ylabel("|z - z_hat| [m]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        for k in range(1, len(sc.sequence)):
            a.axvline(k * sc.switch_period_s, color="0.8", lw=0.8)
        a.grid(True, which="major", alpha=0.3)
    ax[0].legend(fontsize=8, ncol=3)
    ax[2].legend(fontsize=8)
    ax[0].set_title("Paper schedule {0}->{1}->{2}->{3}->{2}, offline harness, 30 Hz camera")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _keep_other_sections(rep, info, out_dir, only):
    """With --only: take the other sections' rows (and tables) from the existing report."""
    path = os.path.join(out_dir, "report.json")
    try:
        with open(path, encoding="utf-8") as f:
            old = json.load(f)
    except (OSError, ValueError):
        return
    if old.get("smoke"):
        return
    kept = [r for r in old.get("rows", []) if r["section"] not in only]
    if not kept:
        return
    order = [r["section"] for r in kept]
    rep.rows = kept + [r for r in rep.rows if r["section"] not in order]
    owners = {"closed_loop": "closed loop", "latency": "latency", "cpu": "CPU"}
    for key, value in old.get("extra", {}).items():
        if owners.get(key) not in only and key not in rep.extra:
            rep.extra[key] = value
    m = old.get("machine", {})
    info["other sections"] = (f"{', '.join(dict.fromkeys(order))}: from the run of "
                              f"{m.get('date (UTC)', '?')} at commit {m.get('commit', '?')}")


# -- Markdown -----------------------------------------------------------------------------
def write_report(rep, info, out_dir, smoke, wall):
    """Write REPORT.md and report.json."""
    os.makedirs(out_dir, exist_ok=True)
    lines = ["# clhbvs_ros benchmark report", ""]
    if smoke:
        lines += ["**Smoke run** (`--smoke`): every measurement shortened; figures are not "
                  "representative.", ""]
    lines += [f"Produced by `bash scripts/bench.sh` in {wall:.0f} s. Each row: the figure, "
              "its value, the goal (the requirement it checks, or the budget it serves), "
              "the peer measured in the same run, and whether the goal is met.", "",
              "| machine | |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in info.items()]
    section = None
    for r in rep.rows:
        if r["section"] != section:
            section = r["section"]
            lines += ["", f"## {section}", "", "| figure | value | goal | met | peer, same run |",
                      "|---|---|---|---|---|"]
        met = {True: "yes", False: "**no**", None: "-"}[r["met"]]
        lines.append(f"| {r['figure']} | {r['value']} | {r['goal']} | {met} | {r['peer']} |")
    cpu = rep.extra.get("cpu")
    if cpu:
        lines += ["", "### CPU per process (CPU s per sim s)", "",
                  "`python -m clhbvs_ros.bench.cpu` runs the same measurement alone.", ""]
        lines += cpu["markdown"]
    cl = rep.extra.get("closed_loop")
    if cl:
        lines += ["", f"### Closed loop per controller ({cl['duration_s']:.0f} s, paper "
                  "schedule, offline harness)", "",
                  "Image converged: |u~|, |v~| < 1 px, |ln alpha| < 0.01 and ||e_omega|| < "
                  "0.01 rad until the next switch (time after the switch; '-' never). The "
                  "baselines get the reference depth of Q exactly (Z* x 1) or halved "
                  "(Z* x 0.5); CL-HBVS and Ad-HBVS start from the paper's b_x_hat(0), "
                  "0.89 m from the truth.", "",
                  "| controller | converged per segment [s] | tag always in view | final "
                  "|u~|, |v~| [px] | final e_omega [rad] | max |tau| [N m] | "
                  "|z - z_hat| at 24/49/74/99 s [m] |", "|---|---|---|---|---|---|---|"]
        for r in cl["runs"]:
            segs = " / ".join("-" if s["converged_s"] is None else f"{s['converged_s']:.2f}"
                              for s in r["segments"])
            view = "yes" if r["tag_always_in_view"] else "no (" + ", ".join(
                s["reference"] for s in r["segments"] if not s["tag_always_in_view"]) + ")"
            f = r["final"]
            depth = "-" if not r["depth_error_at_samples_m"] else " / ".join(
                f"{v:.1e}" for v in r["depth_error_at_samples_m"])
            lines.append(f"| {r['controller']} | {segs} | {view} | {abs(f['u_err']):.3f}, "
                         f"{abs(f['v_err']):.3f} | {f['rot_err']:.1e} | "
                         f"{r['max_abs_tau']:.1f} | {depth} |")
        lines += ["", "![closed loop](closed_loop.png)"]
    lt = rep.extra.get("latency")
    if lt:
        lines += ["", "### Latency sweep (camera latency x plant x compensation)", "",
                  "`python -m clhbvs_ros.bench.latency` runs the same sweep alone.", ""]
        lines += lt["markdown"]
    if rep.errors:
        lines += ["", "## Sections that failed", ""]
        lines += [f"- {s}: {m}" for s, m in rep.errors]
    lines.append("")
    with open(os.path.join(out_dir, "REPORT.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines))
    with open(os.path.join(out_dir, "report.json"), "w", encoding="utf-8") as f:
        json.dump({"machine": info, "smoke": smoke, "rows": rep.rows, "extra": rep.extra,
                   "errors": rep.errors}, f, indent=2, default=str)


def main(argv=None):
    """Run every section, write the report; exit 1 when a section failed."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.report")
    ap.add_argument("--smoke", action="store_true", help="short measurements (CI)")
    ap.add_argument("--out", default="bench", help="output folder (default bench)")
    ap.add_argument("--visp-exe", default=os.environ.get("CLHBVS_VISP_BENCH", ""),
                    help="the ViSP harness built by scripts/bench.sh (skipped when empty)")
    ap.add_argument("--only", default="", help="comma-separated sections (default: all); the "
                    "other sections of an existing OUT/report.json are kept, with the date "
                    "and commit of their run")
    args = ap.parse_args(argv)
    from ..core.scenario import load_scenario
    from ..lib.paths import config_path
    sc = load_scenario(config_path("scenarios", "paper.yaml"))
    rep = Report()
    t0 = time.perf_counter()
    info = _machine()
    only = set(filter(None, args.only.split(",")))
    frames, visp = [], {}

    def want(name):
        return not only or name in only

    if want("core") or want("vision"):
        from .bridge import render_frames
        frames = render_frames(9 if args.smoke else 60)
        try:
            visp = run_visp(args.visp_exe, frames, sc, 300 if args.smoke else 3000)
        except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
            rep.fail("ViSP", exc)
        if visp.get("visp_version"):
            info["visp"] = visp["visp_version"][0]
    sections = (("core", lambda: section_core(rep, sc, args.smoke, visp)),
                ("vision", lambda: section_vision(rep, sc, args.smoke, frames, visp)),
                ("ROS", lambda: section_ros(rep, args.smoke)),
                ("simulation", lambda: section_sim(rep, args.smoke)),
                ("CPU", lambda: section_cpu(rep, args.smoke)),
                ("studies", lambda: section_studies(rep, args.smoke)),
                ("closed loop", lambda: section_closed_loop(rep, sc, args.smoke, args.out)),
                ("latency", lambda: section_latency(rep, args.smoke)))
    os.makedirs(args.out, exist_ok=True)
    for name, fn in sections:
        if not want(name):
            continue
        print(f"[bench] {name} ({time.perf_counter() - t0:.0f} s)", flush=True)
        try:
            fn()
        except Exception as exc:        # noqa: BLE001 - the report names the failure
            rep.fail(name, exc)
    wall = time.perf_counter() - t0
    if only and not args.smoke:
        _keep_other_sections(rep, info, args.out, only)
    write_report(rep, info, args.out, args.smoke, wall)
    print(f"[bench] wrote {os.path.join(args.out, 'REPORT.md')} in {wall:.0f} s"
          + (f"; {len(rep.errors)} section(s) failed" if rep.errors else ""))
    return 1 if rep.errors else 0


if __name__ == "__main__":
    sys.exit(main())
