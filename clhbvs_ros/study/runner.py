"""Running a study on Dask: the LocalCluster (or ``--scheduler``), the progress bar, --resume.

:func:`run_study` submits the runs still missing from OUT/results.csv, one task each, and
writes every row as it finishes; OUT/study.json holds what decides the rows, so a resumed
study refuses a different one.
"""

import json
import math
import os
import signal
import sys
import time

from .results import format_value, ResultsFile
from .sampling import expand
from .spec import DRAW_COLUMNS, StudyError
from .worker import run_one


class Progress:
    """One-line progress bar on stderr: runs done, failures, runs/min, ETA."""

    def __init__(self, total, done=0, stream=sys.stderr, quiet=False):
        self.total, self.done0, self.done, self.failed = total, done, done, 0
        self.stream, self.quiet = stream, quiet
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, failed):
        """Count one finished run and redraw."""
        self.done += 1
        self.failed += bool(failed)
        now = time.perf_counter()
        if self.quiet or (now - self.last < (0.2 if self.tty else 5.0)
                          and self.done < self.total):
            return
        self.last = now
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        rate = (self.done - self.done0) / max(now - self.t0, 1e-9) * 60.0
        eta = (self.total - self.done) / rate * 60.0 if rate > 0 else math.inf
        end = "\r" if self.tty and self.done < self.total else "\n"
        self.stream.write(f"sweep [{bar}] {self.done}/{self.total} runs, {self.failed} failed, "
                          f"{rate:.1f} runs/min, ETA {format_value(eta, 0)} s   {end}")
        self.stream.flush()


def make_client(workers=None, scheduler=None):
    """Return (client, cluster or None) on ``scheduler`` or a LocalCluster of ``workers``."""
    import logging
    from distributed import Client, LocalCluster
    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        return Client(scheduler, timeout="10s"), None
    # one single-threaded process per core: the simulator is single-threaded Python
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    # the workers ignore Ctrl-C (it reaches the whole process group): this process stops them
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        cluster = _local_cluster(workers, LocalCluster)
    finally:
        signal.signal(signal.SIGINT, previous)
    return Client(cluster), cluster


def close_client(client, cluster):
    """Close what :func:`make_client` returned (either may be None), quietly after an interrupt."""
    for closable in (client, cluster):
        try:
            if closable is not None:
                closable.close()
        except Exception:                       # shutting down after an interrupt
            pass


def _local_cluster(workers, LocalCluster):
    import logging
    return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                        processes=True, silence_logs=logging.ERROR,
                        # no dashboard (the scheduler's HTTP routes on a free port)
                        dashboard_address=":0", scheduler_kwargs={"dashboard": False},
                        worker_dashboard_address=None)


def run_study(study, out_dir, workers=None, scheduler=None, resume=False, quiet=False,
              command=""):
    """Run (or continue) ``study`` into ``out_dir``; return (rows, wall time [s])."""
    from distributed import as_completed
    os.makedirs(out_dir, exist_ok=True)
    ident_path = os.path.join(out_dir, "study.json")
    ident = study.identity()
    if resume and os.path.exists(ident_path):
        with open(ident_path, encoding="utf-8") as f:
            old = json.load(f)
        for key in ident:
            if old.get(key) != json.loads(json.dumps(ident[key])):
                raise StudyError(f"--resume: {out_dir} holds a different study ({key}: "
                                 f"{old.get(key)!r} there, {ident[key]!r} now)")
    results = ResultsFile(os.path.join(out_dir, "results.csv"), study.columns, resume)
    with open(ident_path, "w", encoding="utf-8") as f:
        json.dump({**ident, "samples": study.samples}, f, indent=1)
    specs = expand(study, skip=set(results.done))
    total = len(study.run_ids())
    progress = Progress(total, total - len(specs), quiet=quiet)
    wall0 = time.perf_counter()
    client = cluster = None
    try:
        if specs:
            client, cluster = make_client(workers, scheduler)
            n_workers = len(client.scheduler_info()["workers"])
            progress.t0 = time.perf_counter()          # rates without the cluster start-up
            if not quiet:
                print(f"sweep: {len(specs)} runs to go ({total - len(specs)} done) on "
                      f"{n_workers} worker(s) -> {results.path}", file=sys.stderr)
            by_key = {}
            futures = []
            for spec in specs:
                fut = client.submit(run_one, spec, study.scenario_text, study.scenario_dir,
                                    study.duration, study.fixed, key=f"run-{spec['run_id']}-"
                                    f"{ident['scenario_sha256'][:8]}", pure=False)
                by_key[fut.key] = spec
                futures.append(fut)
            lost = []
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:     # the worker died (KilledWorker, ...): written
                    lost.append((by_key[fut.key], exc))   # at the end, unless interrupted
                    progress.update(True)
                    continue
                results.write(row)
                progress.update(row["status"] != "ok")
                fut.release()
            for spec, exc in lost:
                row = {"run_id": spec["run_id"], "sample": spec["sample"],
                       "combo": spec["combo"], **spec["factors"],
                       **{k: spec["draw"][k] for k in DRAW_COLUMNS},
                       "status": "error", "error": f"{type(exc).__name__}: {exc}"[:500]}
                results.write({k: json.dumps(v) if isinstance(v, list) else v
                               for k, v in row.items()})
    finally:
        results.close()
        close_client(client, cluster)
    wall = time.perf_counter() - wall0
    rows = results.finalize(study.run_ids())
    return rows, wall
