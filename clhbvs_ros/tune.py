"""Robust gain tuning of CL-HBVS with Optuna on Dask (``python -m clhbvs_ros.tune``).

Searches the gains of control law (25) and learning law (30) (K_p, K_omega, K_d, Gamma,
kappa) and the switch ramp of the runtime for one scenario. A trial is a set of offline
closed-loop runs (:class:`~clhbvs_ros.core.offline_sim.OfflineSimulation`) of the scenario's
whole schedule, one per perturbed plant (camera latency 30-120 ms, friction and rotor
inertia +-30 %, 0.3 px pixel noise, hand-eye errors of 0.5 deg and 1 mm), all with the
robot's torque and torque-rate limits and latency compensation on. Each run is one task on
the Dask machinery of :mod:`clhbvs_ros.study.runner` (a LocalCluster by default,
``--scheduler`` for an existing one).

Objective (minimised): the worst, over the perturbed plants and the schedule's segments, of
the time after which the true image error stays below 1 px (|u~|, |v~| < 1 px,
|ln alpha| < 0.01, ||e_omega|| < 0.01 rad) until the segment ends; a segment that never gets
there counts its length plus its final image error [px]. Hard constraints (Optuna
constraints, worst over the plants; a trial violating one is infeasible): the tag corners
stay ``--view-margin`` px inside the image, no joint reaches its limit, the limiter clamps
each joint's command in at most ``--max-saturation`` of the ticks, ``|tau - g(q)|`` peaks
below ``--tau-peak`` times the limits, and at each segment's end |z - z_hat| < ``--depth-goal``
and the pixel error < ``--pixel-goal`` (Table II's rows). Trial 0 is the scenario's gains
(the paper's for paper.yaml): the report compares against it.

Writes into ``--out``: ``study.journal`` (Optuna journal storage: ``--resume`` continues the
same study, an interrupted trial is re-run with the same parameters), ``runs.jsonl`` (every
finished run, so a resumed study re-uses the runs of interrupted trials), ``gains.yaml`` (a
controller_node parameter file; ``configure --gains``, ``demo_sim.sh --gains``),
``report.md`` and ``convergence.png``. See docs/tuning.md.

This module is the command line; the tuning lives in :mod:`clhbvs_ros.tuning`: the search
space, the perturbed plants and the score (``objective``), the Optuna search on Dask
(``search``) and the outputs (``report``).
"""

import argparse
import hashlib
import os
import signal
import sys
import time

import yaml

from .study.spec import check_number, scenario_from_text, StudyError
from .tuning.objective import BASELINE, Limits, PERTURBATIONS, SPACE
from .tuning.report import write_gains, write_plot, write_report
from .tuning.search import best_feasible, least_violation, RunCache, run_tuning, TuneError

PROG = "python -m clhbvs_ros.tune"


def _num(name, raw, minimum=None, integer=False, positive=False):
    """Check a number option as the sweep does; raise TuneError."""
    try:
        return check_number(name, raw, minimum=minimum, integer=integer, positive=positive)
    except StudyError as exc:
        raise TuneError(str(exc)) from None


def build_parser():
    """Return the argument parser of the CLI."""
    ap = argparse.ArgumentParser(
        prog=PROG, description="Robust CL-HBVS gain tuning (Optuna TPE with constraints) on "
        "Dask: each trial runs the scenario's whole schedule offline on perturbed plants "
        "(docs/tuning.md).")
    ap.add_argument("--scenario", required=True, help="scenario YAML (config/scenarios/)")
    ap.add_argument("--plant", default="ideal", help="base plant: ideal (the paper's), "
                    "realistic, or one of the scenario's plant: section (default ideal)")
    ap.add_argument("--trials", default="64", help="trials of the study (default 64)")
    ap.add_argument("--workers", default=None, help="LocalCluster worker processes "
                    "(default: every core)")
    ap.add_argument("--seed", default="0", help="seed of the sampler and the noise")
    ap.add_argument("--out", required=True, help="output directory (gains.yaml, report.md, "
                    "convergence.png, study.journal, runs.jsonl)")
    ap.add_argument("--scheduler", default=None, help="an existing Dask scheduler, "
                    "tcp://HOST:PORT (its workers need only this package installed)")
    ap.add_argument("--resume", action="store_true", help="continue the study in --out")
    ap.add_argument("--plants", default="4", help=f"perturbed plants per trial, 1-"
                    f"{len(PERTURBATIONS)} (default 4)")
    ap.add_argument("--duration", default=None, help="simulated time per run [s] (default: "
                    "the whole schedule)")
    ap.add_argument("--segment-s", default=None, help="run the schedule's segments this long "
                    "[s] instead of the scenario's switch period (a cheaper search; default: "
                    "the scenario's)")
    ap.add_argument("--tau-peak", default="0.5", help="bound of |tau - g| as a fraction of "
                    "the torque limits (default 0.5)")
    ap.add_argument("--max-saturation", default="0.05", help="largest fraction of ticks a "
                    "joint's command may be clamped (torque or rate; default 0.05)")
    ap.add_argument("--view-margin", default="2", help="tag corners at least this far inside "
                    "the image [px] (default 2)")
    ap.add_argument("--depth-goal", default="10", help="|z - z_hat| at each segment's end "
                    "[mm] (default 10: a hand-eye error biases z_hat by millimetres)")
    ap.add_argument("--pixel-goal", default="0.5", help="true pixel error at each segment's "
                    "end [px] (default 0.5)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def parse_config(args):
    """Validate the CLI's values into the config dict of :func:`run_tuning`."""
    from .core.scenario import ScenarioError
    try:
        with open(args.scenario, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise TuneError(f"--scenario: cannot read {args.scenario!r}: {exc.strerror}") from None
    sdir = os.path.dirname(os.path.abspath(args.scenario))
    try:
        sc = scenario_from_text(text, sdir)
        sc.plant(args.plant)
    except (ScenarioError, yaml.YAMLError) as exc:
        raise TuneError(f"--scenario {args.scenario}: {str(exc).splitlines()[0]}") from None
    if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise TuneError(f"--scheduler: expected tcp://HOST:PORT, got {args.scheduler!r}")
    workers = None if args.workers is None else \
        _num("--workers", args.workers, minimum=1, integer=True)
    plants = _num("--plants", args.plants, minimum=1, integer=True)
    if plants > len(PERTURBATIONS):
        raise TuneError(f"--plants: at most {len(PERTURBATIONS)}, got {args.plants!r}")
    return {"scenario": args.scenario, "scenario_text": text, "scenario_dir": sdir,
            "scenario_sha256": hashlib.sha256(text.encode()).hexdigest(),
            "plant": args.plant, "trials": _num("--trials", args.trials, minimum=1,
                                                integer=True),
            "workers": workers, "scheduler": args.scheduler,
            "workers_label": "the scheduler's" if args.scheduler else
            str(workers or os.cpu_count()),
            "seed": _num("--seed", args.seed, minimum=0, integer=True), "plants": plants,
            "duration": None if args.duration is None else
            _num("--duration", args.duration, positive=True),
            "segment_s": None if args.segment_s is None else
            _num("--segment-s", args.segment_s, minimum=1.0 / sc.camera_rate_hz),
            "out": args.out, "resume": args.resume,
            "limits": Limits(view_margin_px=_num("--view-margin", args.view_margin, minimum=0),
                             max_saturation=_num("--max-saturation", args.max_saturation,
                                                 minimum=0),
                             tau_peak=_num("--tau-peak", args.tau_peak, positive=True),
                             depth_goal_mm=_num("--depth-goal", args.depth_goal, positive=True),
                             pixel_goal_px=_num("--pixel-goal", args.pixel_goal,
                                                positive=True)).as_dict()}, sc


def main(argv=None):
    """Entry point; returns the process exit code."""
    args = build_parser().parse_args(argv)
    command = f"{PROG} " + " ".join(argv if argv is not None else sys.argv[1:])
    wall0 = time.perf_counter()
    try:
        cfg, sc = parse_config(args)
        study = run_tuning(cfg, args.quiet)
    except TuneError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ntune: interrupted; the finished trials are in {args.out}/study.journal, "
              f"continue with --resume", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - wall0
    cache = RunCache(os.path.join(cfg["out"], "runs.jsonl"))
    cache.close()
    best = best_feasible(study) or least_violation(study)
    params = {k: best.params.get(k, BASELINE[k]) for k in SPACE}
    gains_path = os.path.join(cfg["out"], "gains.yaml")
    write_gains(gains_path, sc, params, command, best.value)
    text = write_report(os.path.join(cfg["out"], "report.md"), cfg, sc, study, cache.runs,
                        wall, command)
    try:
        write_plot(os.path.join(cfg["out"], "convergence.png"), study,
                   f"{sc.name}, {cfg['plant']} plant: {cfg['plants']} perturbed plants")
    except Exception:                              # a plot never loses the results
        import traceback
        traceback.print_exc()
    if not args.quiet:
        part = text.split("## Per segment", 1)
        if len(part) == 2:
            print("## Per segment" + part[1].split("## Gains", 1)[0], file=sys.stderr)
    print(f"tune: {gains_path}; {os.path.join(cfg['out'], 'report.md')}")
    return 0


def main_cli():
    """Console-script entry point (``ros2 run clhbvs_ros tune``)."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    sys.exit(main())


if __name__ == "__main__":
    main_cli()
