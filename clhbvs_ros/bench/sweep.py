"""Throughput of the Dask sweep: runs per minute on 1 and 2 workers, scheduler overhead.

Usage (one command; re-run it on a quiet machine, the figures depend on the load)::

    python -m clhbvs_ros.bench.sweep [--runs 16] [--duration 5] [--repeat 2]

The same ``--runs`` CL-HBVS runs (random starts of a study, ``--duration`` simulated seconds
each) are timed three ways in one process tree:

* the peer: a plain loop calling :func:`clhbvs_ros.study.worker.run_one` in this process
  (no Dask);
* a LocalCluster with 1 worker, then with 2 workers (each warmed up first: imports and model
  loading are not counted; cluster start-up is printed separately).

Printed: runs/min of each, the 2-worker / 1-worker ratio (goal >= 1.8 on 2 cores), the
scheduler overhead per run = (1-worker wall - loop wall) / runs, as a share of the mean run
time (goal <= 5 %), and the load average, which explains a depressed ratio on a shared
machine. With ``--repeat R`` each figure is the best of R rounds (the least disturbed).
"""

import argparse
import os
import sys
import time


def _study(runs, duration):
    from ..study.spec import parse_study
    return parse_study({"study": {"name": "bench", "samples": runs, "duration_s": duration,
                                  "seed": 3, "draw": {"joint_perturbation_rad": 0.05},
                                  "grid": {"controller": ["cl"]}}})


def _submit_all(client, study, specs):
    from distributed import wait
    from ..study.worker import run_one
    futs = [client.submit(run_one, s, study.scenario_text, study.scenario_dir, study.duration,
                          study.fixed, pure=False) for s in specs]
    wait(futs)
    rows = [f.result() for f in futs]
    for f in futs:
        f.release()
    return rows


def measure(runs=16, duration=5.0, repeat=1, workers=(1, 2), log=print):
    """Return a dict of the figures (also logged line by line).

    Both clusters are started (and warmed up) first; each round then times the plain loop,
    the 1-worker and the 2-worker cluster back to back, so a change of the machine's load
    hits all three alike. Each figure is the best of the rounds.
    """
    from ..study.runner import make_client
    from ..study.sampling import expand
    from ..study.worker import run_one
    study = _study(runs, duration)
    specs = expand(study)
    warm = [dict(s, run_id=f"warm{i}") for i, s in enumerate(specs[:2])]
    fig = {"runs": runs, "duration_s": duration, "repeat": repeat,
           "load_before": os.getloadavg()[0]}
    run_one(warm[0], study.scenario_text, study.scenario_dir, 0.05, study.fixed)   # warm-up
    clusters = {}
    try:
        for n in workers:
            t0 = time.perf_counter()
            clusters[n] = make_client(n)
            fig[f"workers_{n}"] = {"cluster_start_s": time.perf_counter() - t0, "wall_s": [],
                                   "busy_s": []}
            _submit_all(clusters[n][0], study, warm * n)           # warm-up
        loop = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            rows = [run_one(s, study.scenario_text, study.scenario_dir, study.duration,
                            study.fixed) for s in specs]
            loop.append(time.perf_counter() - t0)
            bad = [r for r in rows if r["status"] != "ok"]
            if bad:
                raise RuntimeError(f"bench runs failed: {bad[0]['error']}")
            for n in workers:
                t0 = time.perf_counter()
                rows = _submit_all(clusters[n][0], study, specs)
                f = fig[f"workers_{n}"]
                f["wall_s"].append(time.perf_counter() - t0)
                f["busy_s"].append(sum(r["wall_s"] for r in rows))
                f["processes"] = len({r["worker"] for r in rows})
    finally:
        for client, cluster in clusters.values():
            client.close()
            cluster.close()
    fig["loop_s"] = min(loop)
    fig["run_mean_s"] = fig["loop_s"] / runs
    log(f"plain loop (no Dask): {runs} runs of {duration:g} s in {fig['loop_s']:.2f} s "
        f"= {60.0 * runs / fig['loop_s']:.1f} runs/min")
    for n in workers:
        f = fig[f"workers_{n}"]
        i = min(range(repeat), key=lambda k: f["wall_s"][k])
        f["best_wall_s"], f["best_busy_s"] = f["wall_s"][i], f["busy_s"][i]
        f["runs_per_min"] = 60.0 * runs / f["best_wall_s"]
        log(f"Dask LocalCluster, {n} worker(s): {f['best_wall_s']:.2f} s = "
            f"{f['runs_per_min']:.1f} runs/min on {f['processes']} process(es) "
            f"(cluster start-up {f['cluster_start_s']:.1f} s, not counted)")
    if 1 in workers:
        f = fig["workers_1"]
        # in the same window: wall time the one worker was not inside a run
        over = (f["best_wall_s"] - f["best_busy_s"]) / runs
        fig["overhead_per_run_s"] = over
        fig["overhead_pct"] = 100.0 * over / (f["best_busy_s"] / runs)
        fig["overhead_vs_loop_pct"] = 100.0 * (f["best_wall_s"] - fig["loop_s"]) / fig["loop_s"]
        log(f"scheduler overhead per run (1 worker: wall - time inside the runs): "
            f"{1000.0 * over:.1f} ms = {fig['overhead_pct']:.1f} % of a "
            f"{f['best_busy_s'] / runs:.2f} s run (goal <= 5 %); 1-worker wall vs the plain "
            f"loop: {fig['overhead_vs_loop_pct']:+.1f} %")
    if 1 in workers and 2 in workers:
        fig["ratio_2_to_1"] = fig["workers_2"]["runs_per_min"] / \
            fig["workers_1"]["runs_per_min"]
        log(f"2 workers / 1 worker: {fig['ratio_2_to_1']:.2f}x (goal >= 1.8x on "
            f"{os.cpu_count()} cores)")
    fig["load_after"] = os.getloadavg()[0]
    log(f"load average (1 min) {fig['load_before']:.1f} before, {fig['load_after']:.1f} after, "
        f"{os.cpu_count()} cores: a load above the core count depresses the 2-worker ratio")
    return fig


def main(argv=None):
    """Print the figures; exit 0."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.sweep",
                                 description="Dask sweep throughput on 1 and 2 workers.")
    ap.add_argument("--runs", type=int, default=16, help="runs per measurement (default 16)")
    ap.add_argument("--duration", type=float, default=5.0,
                    help="simulated time per run [s] (default 5)")
    ap.add_argument("--repeat", type=int, default=2, help="rounds, best kept (default 2)")
    args = ap.parse_args(argv)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")       # the loop peer single-threaded like a worker
    if args.runs < 2 or args.duration <= 0 or args.repeat < 1:
        ap.error("--runs >= 2, --duration > 0, --repeat >= 1")
    measure(args.runs, args.duration, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
