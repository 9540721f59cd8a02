"""The Optuna search of a tuning study, its trials evaluated on the study runner's Dask client.

:func:`run_tuning` asks Optuna (constrained TPE, journal storage in OUT/study.journal) for
trials, runs each one's perturbed plants as Dask tasks, cancels the rest of a trial as soon
as its finished runs make it infeasible or no better than the best feasible trial
(:func:`~clhbvs_ros.tuning.objective.stop_early`: an exact bound, the objective and the
constraints being worst cases over the plants), and tells the trial's score (for a stopped
trial, that of its finished runs: a lower bound); every finished run is kept in
OUT/runs.jsonl, so ``--resume`` re-asks an interrupted trial and re-uses its runs.
"""

import hashlib
import json
import math
import os
import sys
import time

from ..study.results import read_complete_lines
from ..study.runner import close_client, make_client
from .objective import BASELINE, CONSTRAINTS, Limits, run_spec, score, SPACE, stop_early

STUDY_NAME = "clhbvs_tune"

#: After the scenario's gains, the first guesses: its gains stiffer, with a switch ramp that
#: keeps the step of a switch from saturating the wrist (then the sampler's own trials).
FIRST_GUESSES = (
    {**BASELINE, "K_p_uv_scale": 2.0, "K_p_z_scale": 2.0, "K_omega_scale": 2.0,
     "switch_ramp_s": 0.5},
    {**BASELINE, "K_p_uv_scale": 3.0, "K_p_z_scale": 3.0, "K_omega_scale": 3.0,
     "K_d_scale": 1.3, "switch_ramp_s": 0.8},
)


class TuneError(ValueError):
    """Invalid input (flags, scenario, --out); the message names the field and the value."""


def quiet_optuna():
    """Return the optuna module, its logging at warnings only."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def constraint_violations(frozen_trial):
    """Return the trial's violation of each constraint (10 each if none is recorded)."""
    return frozen_trial.user_attrs.get("constraints", [10.0] * len(CONSTRAINTS))


def open_study(out_dir, seed, resume, identity):
    """Create (or, with ``resume``, load) the study in ``out_dir``'s journal."""
    optuna = quiet_optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    journal = os.path.join(out_dir, "study.journal")
    ident_path = os.path.join(out_dir, "tune.json")
    if os.path.exists(journal) and not resume:
        raise TuneError(f"--out: {out_dir} holds a study (pass --resume to continue it, or "
                        f"choose another --out)")
    if resume and os.path.exists(ident_path):
        with open(ident_path, encoding="utf-8") as f:
            old = json.load(f)
        for key, value in identity.items():
            if old.get(key) != json.loads(json.dumps(value)):
                raise TuneError(f"--resume: {out_dir} holds a different study ({key}: "
                                f"{old.get(key)!r} there, {value!r} now)")
    os.makedirs(out_dir, exist_ok=True)
    with open(ident_path, "w", encoding="utf-8") as f:
        json.dump(identity, f, indent=1)
    storage = JournalStorage(JournalFileBackend(journal))
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                         n_startup_trials=6)
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    return study


class RunCache:
    """runs.jsonl: every finished run by key (a resumed study re-uses them)."""

    def __init__(self, path):
        self.path = path
        self.runs = {}
        if os.path.exists(path):
            for line in read_complete_lines(path).decode("utf-8").splitlines():
                if line.strip():
                    r = json.loads(line)
                    self.runs[r["key"]] = r
        self.f = open(path, "a", encoding="utf-8")

    def add(self, run):
        """Append one run and flush it."""
        self.f.write(json.dumps(run) + "\n")
        self.f.flush()
        self.runs[run["key"]] = run

    def close(self):
        """Close the file."""
        self.f.close()


def run_key(scenario_sha, plant, duration, params, perturbation, seed):
    """Stable name of one run (scenario, plant, schedule, gains, perturbation, seed)."""
    text = json.dumps([scenario_sha, plant, duration, [params[k] for k in SPACE],
                       perturbation, seed])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class Progress:
    """One line per finished trial on stderr: trials, best feasible, trials/min, ETA."""

    def __init__(self, total, done, quiet=False, stream=sys.stderr):
        self.total, self.done0, self.done = total, done, done
        self.quiet, self.stream = quiet, stream
        self.t0 = time.perf_counter()

    def update(self, number, value, feasible, best):
        """Count one finished trial and print its line."""
        self.done += 1
        if self.quiet:
            return
        now = time.perf_counter()
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        rate = (self.done - self.done0) / max(now - self.t0, 1e-9) * 60.0
        eta = (self.total - self.done) / rate * 60.0 if rate > 0 else math.inf
        best_s = "none feasible yet" if best is None else f"best {best:.2f} s"
        self.stream.write(f"tune [{bar}] {self.done}/{self.total} trials, trial {number}: "
                          f"{value:.2f} s{'' if feasible else ' (infeasible)'}, {best_s}, "
                          f"{rate:.2f} trials/min, ETA {eta:.0f} s\n")
        self.stream.flush()


def complete_trials(study):
    """Return the finished trials whose every plant ran.

    A trial stopped early (objective.stop_early) has lower bounds for figures: it is known
    neither feasible nor best.
    """
    optuna = quiet_optuna()
    return [t for t in study.get_trials(deepcopy=False,
                                        states=(optuna.trial.TrialState.COMPLETE,))
            if t.user_attrs.get("complete_runs", True)]


def best_feasible(study):
    """Return the feasible trial of least value among the complete ones (None: none)."""
    done = [t for t in complete_trials(study) if all(c <= 0.0 for c in constraint_violations(t))]
    return min(done, key=lambda t: (t.value, t.number)) if done else None


def least_violation(study):
    """Return the complete trial of least total constraint violation (then least value).

    Among all finished trials when none is complete.
    """
    optuna = quiet_optuna()
    done = complete_trials(study) or study.get_trials(
        deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    return min(done, key=lambda t: (sum(max(0.0, c) for c in constraint_violations(t)), t.value))


def run_tuning(cfg, quiet=False):
    """Run (or continue) the study of ``cfg`` (a dict of the CLI's values); return the study."""
    optuna = quiet_optuna()
    from distributed import wait
    TrialState = optuna.trial.TrialState
    out_dir = cfg["out"]
    identity = {k: cfg[k] for k in ("scenario_sha256", "plant", "seed", "plants", "duration",
                                    "segment_s", "limits")}
    study = open_study(out_dir, cfg["seed"], cfg["resume"], identity)
    # trials a killed run left RUNNING: fail them and ask for their parameters again
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.WAITING)):
        if t.state == TrialState.RUNNING:
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            study.enqueue_trial(t.params, user_attrs=dict(t.user_attrs), skip_if_exists=False)
    if not study.trials:
        study.enqueue_trial(BASELINE, user_attrs={"baseline": True})
        for guess in FIRST_GUESSES:
            study.enqueue_trial(guess)
    cache = RunCache(os.path.join(out_dir, "runs.jsonl"))
    limits = Limits(**cfg["limits"])
    perturbations = list(range(cfg["plants"]))

    def n_done():
        return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    total = cfg["trials"]
    progress = Progress(total, n_done(), quiet)
    client = cluster = None
    in_flight = {}          # trial number -> {"trial", "runs": {perturbation: run}, "futures"}
    try:
        if n_done() >= total:
            return study
        client, cluster = make_client(cfg["workers"], cfg["scheduler"])
        n_workers = len(client.scheduler_info()["workers"])
        parallel = max(2, math.ceil(2 * n_workers / len(perturbations)))
        if not quiet:
            print(f"tune: {total - n_done()} trials to go ({n_done()} done), "
                  f"{len(perturbations)} perturbed plants each, on {n_workers} worker(s) "
                  f"-> {out_dir}", file=sys.stderr)
        progress.t0 = time.perf_counter()

        def launch():
            trial = study.ask({k: _distribution(optuna, k) for k in SPACE})
            params = {k: trial.params[k] for k in SPACE}
            entry = {"trial": trial, "runs": {}, "futures": {}, "params": params}
            in_flight[trial.number] = entry
            for p in perturbations:
                seed = cfg["seed"] * 1000 + p
                key = run_key(cfg["scenario_sha256"], cfg["plant"],
                              [cfg["duration"], cfg["segment_s"]], params, p, seed)
                if key in cache.runs:
                    entry["runs"][p] = cache.runs[key]
                    continue
                task = {"key": key, "scenario_text": cfg["scenario_text"],
                        "scenario_dir": cfg["scenario_dir"], "params": params,
                        "plant": cfg["plant"], "perturbation": p, "seed": seed,
                        "duration": cfg["duration"], "segment_s": cfg["segment_s"]}
                fut = client.submit(run_spec, task, key=f"tune-{trial.number}-{p}-{key[:8]}",
                                    pure=False)
                entry["futures"][p] = fut
            if not entry["futures"]:
                finish(trial.number)

        def finish(number, early=False):
            entry = in_flight.pop(number)
            for fut in entry["futures"].values():
                fut.cancel()
            runs = [entry["runs"][p] for p in sorted(entry["runs"])]
            value, violations = score(runs, limits)
            trial = entry["trial"]
            trial.set_user_attr("constraints", [violations[c] for c in CONSTRAINTS])
            for c in CONSTRAINTS:                    # what the sampler's constraints read
                trial.set_constraint(c, violations[c])
            trial.set_user_attr("runs", [r["key"] for r in runs])
            trial.set_user_attr("complete_runs", not early)
            study.tell(trial, value)
            best = best_feasible(study)
            progress.update(number, value, all(v <= 0 for v in violations.values()),
                            None if best is None else best.value)

        def top_up():
            while len(in_flight) < parallel and \
                    n_done() + len(in_flight) < total:
                launch()

        top_up()
        while in_flight:
            pending = [f for e in in_flight.values() for f in e["futures"].values()]
            try:            # a timeout, so that Ctrl-C / SIGTERM gets through
                done, _ = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for fut in done:
                number, p = next((n, k) for n, e in in_flight.items()
                                 for k, f in e["futures"].items() if f is fut)
                entry = in_flight[number]
                try:
                    run = fut.result()
                except Exception as exc:                 # the worker died (KilledWorker...)
                    run = {"key": None, "status": "error",
                           "error": f"{type(exc).__name__}: {exc}"[:400]}
                del entry["futures"][p]
                fut.release()
                if run["key"] is not None:
                    cache.add(run)
                entry["runs"][p] = run
                baseline = entry["trial"].user_attrs.get("baseline", False)
                best = best_feasible(study)
                bound = None if best is None else best.value
                why = None if baseline else stop_early(list(entry["runs"].values()), limits,
                                                       bound)
                if not entry["futures"]:
                    finish(number)
                elif why is not None:                     # no need for the other plants
                    entry["trial"].set_user_attr("stopped_early", why)
                    entry["trial"].set_user_attr("runs_skipped", len(entry["futures"]))
                    finish(number, early=True)
                break           # the others of ``done`` may belong to a finished trial
            top_up()
    finally:
        cache.close()
        close_client(client, cluster)
    return study


def _distribution(optuna, name):
    lo, hi, log = SPACE[name]
    return optuna.distributions.FloatDistribution(lo, hi, log=log)
