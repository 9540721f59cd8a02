"""Monte-Carlo studies of the offline closed loop on Dask (``python -m clhbvs_ros.sweep``).

A study names what varies and how many samples to draw:

* drawn per sample (seeded: sample ``i`` of seed ``S`` is always the same draw): the initial
  joint configuration ``q0 + U(-w, w)`` (redrawn until the tag is in view with a margin) and
  the initial estimate ``b_x_hat(0)`` uniform in a box;
* a grid run for every sample (common random numbers: every grid point of one sample starts
  from the same draw and sees the same pixel-noise sequence): controller (cl, ad, 2.5d,
  ibvs), pixel noise, vision latency, camera rate, plant, gains (K_p, K_omega, Gamma, kappa,
  ...), torque limits.

Each run is one :class:`~clhbvs_ros.core.offline_sim.OfflineSimulation` on a Dask worker (a
LocalCluster on every core by default, or ``--scheduler tcp://HOST:PORT``). Rows are
appended to OUT/results.csv as runs finish, so an interrupted study keeps what it had and
``--resume`` runs only what is missing; a run that raises or goes non-finite is a row with
status ``error`` and the message. At the end results.csv is sorted by run id, and
OUT/summary.md (tables per factor) and the plots are written. See docs/studies.md.

This module is the command line; the study itself lives in :mod:`clhbvs_ros.study`: the
study file (``spec``), the draws (``sampling``), one run on a worker (``worker``), the Dask
machinery (``runner``), results.csv and summary.md (``results``) and the plots (``plots``).
"""

import argparse
import os
import signal
import sys
import traceback

import yaml

from .study.plots import write_plots
from .study.results import write_summary
from .study.runner import run_study
from .study.spec import check_number, parse_study, StudyError

PROG = "python -m clhbvs_ros.sweep"


def _csv_list(name, raw, conv):
    try:
        return [conv(x) for x in raw.split(",") if x.strip()]
    except ValueError:
        raise StudyError(f"{name}: expected a comma-separated list, got {raw!r}") from None


def build_parser():
    """Return the argument parser of the CLI."""
    ap = argparse.ArgumentParser(
        prog=PROG, description="Monte-Carlo study of the offline closed loop on Dask: "
        "random starts, x_hat0, noise, latency, plant, gains, controllers (docs/studies.md).")
    ap.add_argument("--study", help="study YAML (what varies; see config/studies/)")
    ap.add_argument("--scenario", help="scenario YAML (default: the study's, else paper.yaml)")
    ap.add_argument("--samples", help="random samples (each runs every grid point)")
    ap.add_argument("--seed", help="seed of the draws and noise (integer)")
    ap.add_argument("--duration", help="simulated time per run [s] (default 25)")
    ap.add_argument("--controllers", help="comma list of cl, ad, 2.5d, ibvs (grid)")
    ap.add_argument("--joint-perturbation", help="half-width of the uniform q0 perturbation "
                    "[rad] (one or 7 comma values)")
    ap.add_argument("--x-hat0-box", help="x_hat0 uniform in this box: x0,y0,z0,x1,y1,z1 [m]")
    ap.add_argument("--pixel-noise", help="comma list of pixel noise std [px] (grid)")
    ap.add_argument("--vision-delay", help="comma list of vision latencies [s] (grid)")
    ap.add_argument("--plant", help="comma list of plants (grid; ideal = the paper's)")
    ap.add_argument("--workers", help="LocalCluster worker processes (default: every core)")
    ap.add_argument("--scheduler", help="an existing Dask scheduler, tcp://HOST:PORT "
                    "(its workers need only this package installed)")
    ap.add_argument("--out", required=True, help="output directory (results.csv, "
                    "summary.md, convergence_map.png, errors.png, study.json)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the study in --out (runs only the missing rows)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def _overrides(args):
    o = {}
    if args.samples is not None:
        o["samples"] = check_number("--samples", args.samples, minimum=1, integer=True)
    if args.seed is not None:
        o["seed"] = check_number("--seed", args.seed, minimum=0, integer=True)
    if args.duration is not None:
        o["duration_s"] = check_number("--duration", args.duration, positive=True)
    if args.controllers is not None:
        o["controller"] = _csv_list("--controllers", args.controllers, str.strip)
    if args.joint_perturbation is not None:
        v = _csv_list("--joint-perturbation", args.joint_perturbation, float)
        o["joint_perturbation_rad"] = v[0] if len(v) == 1 else v
    if args.x_hat0_box is not None:
        v = _csv_list("--x-hat0-box", args.x_hat0_box, float)
        if len(v) != 6:
            raise StudyError(f"--x-hat0-box: expected 6 numbers x0,y0,z0,x1,y1,z1, "
                             f"got {args.x_hat0_box!r}")
        o["x_hat0_box"] = [v[:3], v[3:]]
    if args.pixel_noise is not None:
        o["pixel_noise_px"] = _csv_list("--pixel-noise", args.pixel_noise, float)
    if args.vision_delay is not None:
        o["vision_delay_s"] = _csv_list("--vision-delay", args.vision_delay, float)
    if args.plant is not None:
        o["plant"] = _csv_list("--plant", args.plant, str.strip)
    return o


def main(argv=None):
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    command = "python -m clhbvs_ros.sweep " + " ".join(
        argv if argv is not None else sys.argv[1:])
    try:
        workers = None if args.workers is None else \
            check_number("--workers", args.workers, minimum=1, integer=True)
        if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
            raise StudyError(f"--scheduler: expected tcp://HOST:PORT, got {args.scheduler!r}")
        data, base = {}, "."
        if args.study:
            try:
                with open(args.study, encoding="utf-8") as f:
                    data = yaml.safe_load(f)
            except OSError as exc:
                raise StudyError(f"--study: cannot read {args.study!r}: {exc.strerror}") \
                    from None
            except yaml.YAMLError as exc:
                raise StudyError(f"--study: {args.study!r} is not valid YAML: "
                                 f"{str(exc).splitlines()[0]}") from None
            base = os.path.dirname(os.path.abspath(args.study))
        study = parse_study(data, args.scenario, _overrides(args), base)
        rows, wall = run_study(study, args.out, workers, args.scheduler, args.resume,
                               args.quiet, command)
    except StudyError as exc:
        print(f"sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nsweep: interrupted; the finished runs are in {args.out}/results.csv, "
              f"continue with --resume", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"sweep: error: {exc}", file=sys.stderr)
        return 1
    n_workers = "the scheduler's" if args.scheduler else (workers or os.cpu_count())
    text = write_summary(study, rows, args.out, wall, n_workers, command)
    try:
        write_plots(study, rows, args.out)
    except Exception:                                # plots never lose the results
        traceback.print_exc()
    if not args.quiet:
        print(text.split("## Per controller", 1)[1].split("\n\n")[1], file=sys.stderr)
    print(f"sweep: {len(rows)} rows in {os.path.join(args.out, 'results.csv')}; "
          f"{os.path.join(args.out, 'summary.md')}")
    return 0


def main_cli():
    """Console-script entry point (``ros2 run clhbvs_ros sweep``)."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    sys.exit(main())


if __name__ == "__main__":
    main_cli()
