"""Throughput of the gain tuning: trials per minute on 1 and 2 Dask workers, and their ratio.

Usage (re-run it on a quiet machine: the figures depend on the load)::

    python -m clhbvs_ros.bench.tune [--trials 6] [--plants 2] [--duration 3] [--repeat 1]

The same study (paper scenario, ``--plants`` perturbed plants per trial, ``--duration``
simulated seconds per run, seed 0) is run with a LocalCluster of 1 worker, then of 2, into
fresh directories, with bounds no run violates (so every trial runs all its plants: the
same work on both). Trials per minute are counted from the first trial's start to the last
one's end (Optuna's timestamps), so the cluster start-up is left out. Printed: each rate, the
2-worker / 1-worker ratio (goal >= 1.6 on 2 cores) and the load average before and after,
which explains a depressed ratio on a shared machine. With ``--repeat R`` each rate is the
best of R rounds.
"""

import argparse
import os
import shutil
import sys
import tempfile


#: bounds no run violates: every trial runs all its plants (no early stop), the same work
LOOSE = ("--view-margin", "0", "--tau-peak", "1", "--max-saturation", "1", "--depth-goal", "1e9",
         "--pixel-goal", "1e9")


def trials_per_minute(study):
    """Finished trials per minute between the first start and the last completion."""
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    t0 = min(t.datetime_start for t in done)
    t1 = max(t.datetime_complete for t in done)
    return len(done) / max((t1 - t0).total_seconds(), 1e-9) * 60.0


def measure(trials=6, plants=2, duration=3.0, repeat=1, workers=(1, 2), log=print):
    """Return {workers: trials/min, "ratio": ..., "load": (before, after)}."""
    from ..lib.paths import config_path
    from ..tune import build_parser, parse_config
    from ..tuning.search import run_tuning
    scenario = config_path("scenarios", "paper.yaml")
    fig = {"load_before": os.getloadavg()[0]}
    root = tempfile.mkdtemp(prefix="bench_tune_")
    try:
        for r in range(repeat):
            for w in workers:
                out = os.path.join(root, f"r{r}_w{w}")
                args = build_parser().parse_args(
                    ["--scenario", scenario, "--trials", str(trials), "--plants", str(plants),
                     "--duration", str(duration), "--workers", str(w), "--out", out,
                     "--quiet", *LOOSE])
                cfg, _ = parse_config(args)
                rate = trials_per_minute(run_tuning(cfg, quiet=True))
                fig[w] = max(fig.get(w, 0.0), rate)
                log(f"round {r + 1}: {w} worker(s): {rate:.2f} trials/min")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    fig["load_after"] = os.getloadavg()[0]
    fig["ratio"] = fig[workers[-1]] / fig[workers[0]]
    log(f"tune: {trials} trials x {plants} plants x {duration:g} s: "
        + ", ".join(f"{w} worker(s) {fig[w]:.2f} trials/min" for w in workers)
        + f"; ratio {fig['ratio']:.2f} (goal >= 1.6 on 2 cores); load average "
        f"{fig['load_before']:.1f} before, {fig['load_after']:.1f} after, "
        f"{os.cpu_count()} cores")
    return fig


def main(argv=None):
    """CLI; returns the exit code."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.tune",
                                 description="Gain-tuning trials per minute on 1 and 2 Dask "
                                 "workers and their ratio.")
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--plants", type=int, default=2)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args(argv)
    if a.trials < 2 or a.plants < 1 or a.duration <= 0 or a.repeat < 1:
        print("bench.tune: error: --trials >= 2, --plants >= 1, --duration > 0, "
              "--repeat >= 1", file=sys.stderr)
        return 2
    measure(a.trials, a.plants, a.duration, a.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
