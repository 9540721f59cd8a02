r"""Offline reproduction of the paper's simulation study (Fig. 5), without ROS.

Usage (from the activated venv)::

    python -m clhbvs_ros.simulate --scenario config/scenarios/paper.yaml \\
        --controller both --duration 100 --metrics out.json --plot fig5.png

Exit codes: 0 success, 2 bad input (one-line error naming the field and value).
"""

import argparse
import json
import os
import sys
import time

_CONTROLLERS = ("cl", "ad", "both", "2.5d", "ibvs")


class _Progress:
    """A one-line progress bar on stderr (redrawn in place on a terminal)."""

    def __init__(self, label, total, stream=sys.stderr):
        self.label, self.total, self.stream = label, total, stream
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()
        self.last = -1

    def __call__(self, t):
        pct = int(100 * t / self.total) if self.total > 0 else 100
        if pct == self.last or (not self.tty and pct % 10 and pct != 100):
            return
        self.last = pct
        bar = "#" * (pct // 5) + "." * (20 - pct // 5)
        wall = time.perf_counter() - self.t0
        end = "\r" if self.tty and pct < 100 else "\n"
        self.stream.write(f"{self.label} [{bar}] {pct:3d}%  t = {t:6.1f} s  "
                          f"wall {wall:5.1f} s{end}")
        self.stream.flush()


def _fail(message):
    print(f"simulate: error: {message}", file=sys.stderr)
    return 2


def build_parser():
    """Return the argument parser of the CLI."""
    ap = argparse.ArgumentParser(
        prog="python -m clhbvs_ros.simulate",
        description="Offline closed-loop CL-HBVS / Ad-HBVS on a MuJoCo Panda (no ROS).")
    ap.add_argument("--scenario", default=None,
                    help="scenario YAML (default: the package's config/scenarios/paper.yaml)")
    ap.add_argument("--controller", default="cl",
                    help="cl (CL-HBVS), ad (Ad-HBVS, kappa = 0), both (cl and ad), or a "
                    "kinematic baseline: 2.5d (2 1/2-D VS) or ibvs (point IBVS) (default cl)")
    ap.add_argument("--baseline-lambda", default="1",
                    help="gain lambda of the 2.5d / ibvs baselines [1/s] (default 1)")
    ap.add_argument("--depth-scale", default="1",
                    help="2.5d / ibvs: their reference depth is the true one times this "
                    "(default 1: exact)")
    ap.add_argument("--duration", default="100", help="simulated time [s] (default 100)")
    ap.add_argument("--camera-rate", default=None,
                    help="camera rate [Hz]; 0 = every control tick (default: the scenario's)")
    ap.add_argument("--pixel-noise", default="0", help="Gaussian pixel noise std [px]")
    ap.add_argument("--seed", default="0", help="noise seed (integer)")
    ap.add_argument("--torque-limits", action="store_true",
                    help="clamp torques to the Panda's limits (the paper's sim does not)")
    ap.add_argument("--vision-delay", default=None,
                    help="latency of each measurement [s] (a real vision pipeline; default: "
                    "the plant's camera latency, 0 for ideal)")
    ap.add_argument("--switch-ramp", default="0",
                    help="ramp K_p, K_omega over this time at the start and after each "
                    "switch [s] (default 0)")
    ap.add_argument("--plant", default="ideal",
                    help="plant of the scenario's plant: section: ideal (the paper's, "
                    "default) or realistic (rotor inertia, Gaz 2019 friction, encoder noise, "
                    "60 +- 10 ms camera latency), or another the scenario defines")
    ap.add_argument("--camera", default=None,
                    help="camera model (core.camera_model): ideal (the paper's pinhole), "
                    "realistic (lens distortion, sensor noise, 10 ms exposure) or one of the "
                    "scenario's camera.models (default: the scenario's camera.model)")
    ap.add_argument("--latency-compensation", default="plant", choices=("plant", "on", "off"),
                    help="propagate each measurement from its capture to now with the "
                    "robot's kinematics (default plant: on where the plant's camera has "
                    "latency, off for ideal, the paper's law)")
    ap.add_argument("--friction-compensation", default="plant", choices=("plant", "on", "off"),
                    help="add the Gaz 2019 friction model to the command (default plant: on "
                    "where the plant has friction)")
    ap.add_argument("--learning-law", default="paper",
                    help="paper (eq. 30, default) or ie_hold: once IE is reached the estimate "
                    "drops the gradient term and keeps learning from every image "
                    "(docs/design.md)")
    ap.add_argument("--gradient-weight", default="0",
                    help="ie_hold: weight w in [0, 1] of Gamma Y dq in the estimate after IE "
                    "(default 0)")
    ap.add_argument("--frozen-memory", action="store_true",
                    help="ie_hold: keep the paper's frozen Psi_e (no learning after T_e)")
    ap.add_argument("--no-adaptive-correction", action="store_true",
                    help="ie_hold: the torque (25) uses the estimate itself, not estimate + "
                    "the paper's gradient excursion")
    ap.add_argument("--metrics", required=True, help="output JSON file")
    ap.add_argument("--plot", default=None, help="output PNG with the 8 panels of Fig. 5")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _number(name, raw, minimum=None, integer=False):
    try:
        v = int(raw) if integer else float(raw)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {raw!r}") from None
    if v != v or v in (float("inf"), float("-inf")):
        raise ValueError(f"{name}: must be finite, got {raw!r}")
    if minimum is not None and v < minimum:
        raise ValueError(f"{name}: must be >= {minimum}, got {raw!r}")
    return v


def _check_output(option, path, plot=False):
    """Raise ValueError unless ``path`` can be written (checked before the run).

    Creates the missing parent folders (as writing would); a plot's extension must be a
    format matplotlib writes.
    """
    from clhbvs_ros.lib.paths import check_writable
    if plot:
        from matplotlib.backend_bases import FigureCanvasBase
        ext = os.path.splitext(path)[1].lower().lstrip(".")
        formats = FigureCanvasBase.get_supported_filetypes()
        if ext not in formats and not os.path.isdir(path):
            raise ValueError(f"{option}: {path!r} has extension {ext!r}, not an image format "
                             f"(one of {', '.join(sorted(formats))})")
    try:
        check_writable(path)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None


def compensations(args, plant):
    """Return ``latency_compensation`` / ``friction_compensation`` of the run.

    Each is on, off, or what the plant calls for (``plant``, the default:
    :meth:`clhbvs_ros.core.plant.Plant.compensations`).
    """
    implied = plant.compensations()
    return {key: implied[key] if getattr(args, key) == "plant" else getattr(args, key) == "on"
            for key in ("latency_compensation", "friction_compensation")}


def main(argv=None):
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    try:
        if args.controller not in _CONTROLLERS:
            raise ValueError(f"--controller: unknown controller {args.controller!r} "
                             f"(expected {', '.join(_CONTROLLERS)})")
        duration = _number("--duration", args.duration, minimum=0.001)
        rate = None if args.camera_rate is None else _number("--camera-rate",
                                                             args.camera_rate, minimum=0)
        noise = _number("--pixel-noise", args.pixel_noise, minimum=0)
        seed = _number("--seed", args.seed, minimum=0, integer=True)
        delay = None if args.vision_delay is None else \
            _number("--vision-delay", args.vision_delay, minimum=0)
        ramp = _number("--switch-ramp", args.switch_ramp, minimum=0)
        lam = _number("--baseline-lambda", args.baseline_lambda, minimum=1e-6)
        depth_scale = _number("--depth-scale", args.depth_scale, minimum=1e-6)
        w = _number("--gradient-weight", args.gradient_weight, minimum=0)
        if w > 1:
            raise ValueError(f"--gradient-weight: must be <= 1, got {args.gradient_weight!r}")
        if args.learning_law not in ("paper", "ie_hold"):
            raise ValueError(f"--learning-law: unknown law {args.learning_law!r} "
                             f"(expected paper or ie_hold)")
        _check_output("--metrics", args.metrics)
        if args.plot:
            _check_output("--plot", args.plot, plot=True)
    except ValueError as exc:
        return _fail(str(exc))
    # Heavy imports after argument checks, so bad input answers at once.
    from .core.learning_law import LearningLaw
    from .core.offline_sim import LABELS, OfflineSimulation
    from .core.scenario import load_scenario, ScenarioError
    from .lib.paths import config_path
    path = args.scenario or config_path("scenarios", "paper.yaml")
    try:
        scenario = load_scenario(path)
        plant = scenario.plant(args.plant)
    except ScenarioError as exc:
        return _fail(f"{path}: {exc}" if "plant " not in str(exc)[:7] else f"--plant: {exc}")
    try:
        camera = scenario.camera(args.camera)
    except ScenarioError as exc:
        return _fail(f"--camera: {exc}")
    names = ["cl", "ad"] if args.controller == "both" else [args.controller]
    results, series = {}, []
    for name in names:
        sim = OfflineSimulation(scenario, name, camera_rate_hz=rate, pixel_noise=noise,
                                seed=seed, torque_limits=args.torque_limits,
                                vision_delay_s=delay, switch_ramp_s=ramp,
                                baseline_lambda=lam, depth_scale=depth_scale, plant=plant,
                                camera=camera,
                                **compensations(args, plant),
                                learning_law=LearningLaw(
                                    args.learning_law, w, not args.frozen_memory,
                                    not args.no_adaptive_correction))
        progress = None if args.quiet else _Progress(LABELS[name], duration)
        res = sim.run(duration, progress=progress)
        results[name] = res.metrics
        series.append(sim.plot_series(res))
    out = results[names[0]] if len(names) == 1 else results
    d = os.path.dirname(os.path.abspath(args.metrics))
    os.makedirs(d, exist_ok=True)
    with open(args.metrics, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=2)
    if args.plot:
        from .lib.plotting import plot_fig5
        plot_fig5(series, args.plot, title=f"{scenario.name}: "
                  + " vs ".join(s["label"] for s in series))
    for name in names:
        m = results[name]
        print(f"{name}: x_err<1cm at {m['x_err_below_1cm_s']} s, <3mm at "
              f"{m['x_err_below_3mm_s']} s, image converged at {m['converged_s']} s, "
              f"tag always in view {m['tag_always_in_view']}, "
              f"real-time factor {m['real_time_factor']:.1f}")
        for s in m["samples"]:
            print(f"  t={s['t']:5.1f}  z={s['z']:.5f}  z_hat={s['z_hat']:.5f}  "
                  f"u~={s['u_err']:+.3f}  v~={s['v_err']:+.3f}  alpha={s['alpha']:.5f}  "
                  f"|e_w|={s['rot_err']:.2e}  |x~|={s['x_err']:.2e}"
                  + (f"  corners (Remark 4) {s['corner_err'] * 1e3:.3f} mm"
                     if s.get("corner_err") == s.get("corner_err") else "")
                  + (f"  |z-z_hat|={abs(s['z'] - s['z_hat']) * 1e3:.3f} mm (Cramer-Rao "
                     f"bound {s['z_crb'] * 1e3:.3f} mm)" if "z_crb" in s else ""))
        if m.get("ie_reached_s") is not None:
            print("  max |x~| after IE per segment [m]: " + ", ".join(
                f"{g['reference']} {g['x_err_max_after_ie']:.2e}" for g in m["segments"]))
    return 0


def main_cli():
    """Console-script entry point (``ros2 run clhbvs_ros simulate``)."""
    sys.exit(main())


if __name__ == "__main__":
    main_cli()
