"""Optimisation loops on one Optuna study: batch ask/tell, scipy DE + local polish, workers.

Every sampler records its evaluations as trials of the same study (so resume, workers,
``trials.csv`` and the history plot work the same for all of them):

- Optuna TPE, CMA-ES and random: ask ``batch_size`` trials, evaluate their gain vectors in
  ONE call of the objective (one batched-evaluator call of batch x seeds lanes), tell them;
- scipy: ``differential_evolution(vectorized=True)`` on the unit cube of the search space
  (each generation one call), then Nelder-Mead or Powell from the best point; each
  evaluation is added to the study with ``add_trials``.

Enqueued trials (stage-1 and paper gains) are evaluated first by every sampler. A trial's
criteria are stored as its user attribute ``criteria`` (one write per trial). With
``workers`` > 1 the budget is split between processes that share the storage.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import optuna
from optuna.trial import TrialState
from tqdm.auto import tqdm

from tuning.objective import Objective, ObjectiveResult
from tuning.space import SearchSpace
from tuning.storage import WORKER, StorageSpec, open_storage, recover_dead_local_trials

__all__ = ["Budget", "Job", "make_sampler", "derived_seed", "prepare_study", "run_job", "run_study",
           "optimize", "optimize_de"]

OnBatch = Callable[[int, optuna.Study], None]


@dataclass(frozen=True)
class Budget:
    """New trials and/or seconds for one worker (whichever ends first)."""

    trials: int | None = None
    seconds: float | None = None
    start: float = field(default_factory=time.monotonic)

    def __post_init__(self) -> None:
        if self.trials is None and self.seconds is None:
            raise ValueError("a budget needs trials or seconds")

    def next_batch(self, done: int, batch_size: int) -> int:
        """How many trials to ask now (0 = stop)."""
        if self.seconds is not None and time.monotonic() - self.start >= self.seconds:
            return 0
        return batch_size if self.trials is None else max(0, min(batch_size, self.trials - done))

    def split(self, workers: int) -> list[Budget]:
        """Shares for ``workers`` processes (trial counts add up exactly)."""
        if self.trials is None:
            return [Budget(None, self.seconds) for _ in range(workers)]
        q, r = divmod(self.trials, workers)
        return [Budget(q + (i < r), self.seconds) for i in range(workers)]


def derived_seed(base: int, *keys: int) -> int:
    """A 32-bit seed from ``base`` and ``keys`` (trials already done, worker index)."""
    return int(np.random.SeedSequence([int(base), *map(int, keys)]).generate_state(1)[0])


_SET_CONSTRAINT = hasattr(optuna.trial.Trial, "set_constraint")
"""Optuna >= 5 stores constraints with the trial (``constraints_func`` is deprecated there)."""


def trial_constraints(trial: optuna.trial.FrozenTrial) -> list[float]:
    """Optuna's ``constraints_func``: the trial's ``criteria["constraints"]`` (<= 0 feasible)."""
    return list((trial.user_attrs.get("criteria") or {}).get("constraints", []))


def make_sampler(name: str, seed: int, batch_size: int,
                 constrained: bool = False) -> optuna.samplers.BaseSampler:
    """The Optuna sampler of ``name`` (``de`` records through a random sampler); ``constrained``
    passes :func:`trial_constraints` to the samplers that take constraints (TPE, NSGA-II).

    CMA-ES gets no start point (Optuna deprecated ``CmaEsSampler(x0=...)`` in 4.9): a new
    study's sampler is made before any trial is complete, so CMA-ES always started at the
    centre of the (log-scaled) box anyway; a resumed study restores CMA-ES's own state from
    the trials it stored. The stage-1 and paper gains are enqueued trials either way.
    """
    cons = trial_constraints if constrained and not _SET_CONSTRAINT else None
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                          n_startup_trials=max(10, batch_size), constraints_func=cons)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(batch_size, 16),
                                             constraints_func=cons)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, popsize=max(batch_size, 4),
                                            n_startup_trials=0, warn_independent_sampling=False)
    if name in ("random", "de"):
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"unknown sampler {name!r}; allowed: tpe, cmaes, random, de, nsga2")


def prepare_study(storage: optuna.storages.BaseStorage, study_name: str, space: SearchSpace,
                  initial: Sequence[tuple[str, np.ndarray]], n_objectives: int = 1) -> optuna.Study:
    """Create or load the study (``n_objectives`` minimised values); a new study gets the
    ``initial`` gains enqueued (in order)."""
    study = optuna.create_study(storage=storage, study_name=study_name,
                                directions=["minimize"] * n_objectives,
                                load_if_exists=True, sampler=optuna.samplers.RandomSampler(0))
    if not study.user_attrs.get("initialized") and not study.get_trials(deepcopy=False):
        for origin, gains in initial:
            study.enqueue_trial(space.params(space.clip(gains)), user_attrs={"origin": origin})
        study.set_user_attr("initialized", True)
        study.set_user_attr("gain_names", list(space.names))
    return study


class _Heartbeat:
    """Records heartbeats of a batch of running trials while it is evaluated (the batch
    ask/tell loop runs outside ``Study.optimize``, whose heartbeat thread handles one trial)."""

    def __init__(self, study: optuna.Study, trials: Sequence[optuna.Trial], enabled: bool) -> None:
        storage = study._storage
        self._interval = storage.get_heartbeat_interval() if enabled else None
        self._storage, self._ids = storage, [t._trial_id for t in trials]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _beat(self) -> None:
        while True:
            for trial_id in self._ids:
                self._storage.record_heartbeat(trial_id)
            if self._stop.wait(self._interval):
                return

    def __enter__(self) -> _Heartbeat:
        if self._interval:
            self._thread = threading.Thread(target=self._beat, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def _ask(study: optuna.Study, distributions: dict) -> optuna.Trial:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Heartbeat of storage")
        trial = study.ask(distributions)
    trial.set_user_attr("worker", WORKER)
    return trial


class _Mirror:
    """An in-memory copy of a study that the loop samples from; each batch is then copied in.

    Optuna's samplers read every trial of the study at each ``ask``; on SQLite that read goes
    through the ORM and cost three times the batch's simulation (py-spy profile of ``tune
    --sampler cmaes``, issue 5). Sampling from an in-memory copy removes it. The copy starts
    with the study's finished trials and the batch's told trials are added to the study right
    after its ``tell`` (one ``add_trials``), so a killed run loses only its running batch, as
    before. Only for a study that one process owns (SQLite); shared storages keep the direct
    loop, where the other workers' trials must be seen.
    """

    def __init__(self, study: optuna.Study, sampler: optuna.samplers.BaseSampler) -> None:
        self.study = study
        self.memory = optuna.create_study(storage=optuna.storages.InMemoryStorage(),
                                          sampler=sampler, directions=study.directions)
        self.memory.add_trials(study.get_trials(deepcopy=False, states=_FINISHED))
        self._copied = len(self.memory.get_trials(deepcopy=False))

    def flush(self) -> None:
        """Add the trials told since the last flush to the study."""
        trials = self.memory.get_trials(deepcopy=False)[self._copied:]
        self.study.add_trials(trials)
        self._copied += len(trials)


_FINISHED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
_WAITING = (TrialState.WAITING,)


def optimize(study: optuna.Study, objective: Objective, space: SearchSpace, budget: Budget,
             batch_size: int, on_batch: OnBatch | None = None, heartbeat: bool = False,
             in_memory: Callable[[], optuna.samplers.BaseSampler] | None = None) -> int:
    """Batch ask/tell until the budget ends; returns the number of trials told.

    ``in_memory``: a sampler factory; once no enqueued trial waits in the study (those are
    asked from the study itself), sample with a new sampler from an in-memory mirror of the
    study (:class:`_Mirror`). A sampler serves one study only, hence the factory.
    """
    distributions = space.distributions()
    done = 0
    mirror: _Mirror | None = None
    while (k := budget.next_batch(done, batch_size)) > 0:
        if heartbeat:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(study)
        if in_memory is not None and mirror is None and not study.get_trials(deepcopy=False,
                                                                             states=_WAITING):
            mirror = _Mirror(study, in_memory())
        target = study if mirror is None else mirror.memory
        trials = [_ask(target, distributions) for _ in range(k)]
        gains = np.array([space.vector(t.params) for t in trials])
        with _Heartbeat(study, trials, heartbeat):
            result = objective(gains)
        for trial, cost, crit in zip(trials, result.costs, result.criteria):
            trial.set_user_attr("criteria", crit)
            if _SET_CONSTRAINT:
                for i, c in enumerate(crit.get("constraints", ())):
                    trial.set_constraint(f"c{i}", c)
            target.tell(trial, cost.tolist() if np.ndim(cost) else float(cost))
        if mirror is not None:
            mirror.flush()
        done += k
        if on_batch is not None:
            on_batch(k, target)
    return done


class _Stop(Exception):
    """The budget ended inside scipy."""


def _best_unit_points(study: optuna.Study, space: SearchSpace, n: int) -> np.ndarray:
    """Unit-cube coordinates of the best ``n`` distinct completed trials (best first; none for
    a multi-objective study)."""
    if len(study.directions) > 1:
        return np.empty((0, space.size))
    trials = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.value)
    points: list[np.ndarray] = []
    for t in trials:
        u = space.to_unit(space.vector(t.params))
        if not any(np.allclose(u, p) for p in points):
            points.append(u)
        if len(points) == n:
            break
    return np.array(points).reshape(-1, space.size)


def optimize_de(study: optuna.Study, objective: Objective, space: SearchSpace, budget: Budget,
                popsize: int, polish: str, polish_fraction: float, seed: int,
                on_batch: OnBatch | None = None) -> int:
    """Enqueued trials, then scipy DE (vectorized) and a local polish; returns trials added."""
    from scipy.optimize import differential_evolution, minimize

    waiting = len(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))
    done = optimize(study, objective, space, Budget(min(waiting, budget.trials or waiting), budget.seconds,
                                                    budget.start), max(waiting, 1), on_batch)
    distributions = space.distributions()
    G, npop = space.size, popsize * space.size
    seconds = budget.seconds
    de_end = None if seconds is None else budget.start + (1 - polish_fraction) * seconds
    left = None if budget.trials is None else budget.trials - done
    n_polish = None if left is None else int(round(polish_fraction * left))

    def evaluate(gains: np.ndarray, origin: str, limit: int | None, deadline: float | None) -> np.ndarray:
        nonlocal done
        if (limit is not None and done + len(gains) > limit) or (deadline and time.monotonic() > deadline):
            raise _Stop
        result: ObjectiveResult = objective(gains)
        study.add_trials([
            optuna.trial.create_trial(params=space.params(g), distributions=distributions, value=float(c),
                                      user_attrs={"criteria": cr, "worker": WORKER, "origin": origin})
            for g, c, cr in zip(gains, result.costs, result.criteria)])
        done += len(gains)
        if on_batch is not None:
            on_batch(len(gains), study)
        return result.costs

    total = None if budget.trials is None else budget.trials
    de_limit = None if total is None else total - (n_polish or 0)
    if de_limit is None or de_limit - done >= npop:
        maxiter = 10**6 if de_limit is None else max(0, (de_limit - done) // npop - 1)
        best = _best_unit_points(study, space, npop)
        init: str | np.ndarray = best if len(best) == npop else "latinhypercube"
        x0 = best[0] if len(best) and isinstance(init, str) else None
        try:
            differential_evolution(lambda U: evaluate(space.from_unit(U.T), "de", de_limit, de_end),
                                   [(0.0, 1.0)] * G, vectorized=True, updating="deferred",
                                   polish=False, maxiter=maxiter, popsize=popsize, init=init, x0=x0,
                                   seed=seed, tol=0.0)
        except _Stop:
            pass
    start = _best_unit_points(study, space, 1)
    if len(start) and (total is None or done < total):
        method = "Powell" if polish == "powell" else "Nelder-Mead"
        end = None if seconds is None else budget.start + seconds

        def fun(u: np.ndarray) -> float:
            return float(evaluate(space.from_unit(u)[None, :], "polish", total, end)[0])

        try:
            minimize(fun, start[0], method=method, bounds=[(0.0, 1.0)] * G,
                     options={"maxfev": 10**9 if total is None else total - done, "xtol": 1e-4})
        except _Stop:
            pass
    return done


@dataclass(frozen=True)
class Job:
    """What a worker process needs to work on a study (picklable).

    Attributes
    ----------
    objective, space
        The objective (with its evaluator and seeds) and the search space.
    storage, study_name
        Where the study is.
    sampler, sampler_seed, batch_size
        Sampler name, base seed, trials per batch.
    de
        (popsize, polish method, polish fraction) for ``sampler == "de"``.
    heartbeat_interval, grace_period, max_retry
        Storage settings (heartbeats on PostgreSQL).
    constrained
        The objective reports ``criteria["constraints"]`` for the sampler.
    """

    objective: Objective
    space: SearchSpace
    storage: StorageSpec
    study_name: str
    sampler: str = "tpe"
    sampler_seed: int = 0
    batch_size: int = 16
    de: tuple[int, str, float] = (4, "powell", 0.2)
    heartbeat_interval: int = 10
    grace_period: int = 60
    max_retry: int = 2
    constrained: bool = False

    def open(self) -> optuna.storages.BaseStorage:
        """Open the storage."""
        return open_storage(self.storage, self.heartbeat_interval, self.grace_period, self.max_retry)


def run_job(job: Job, budget: Budget, worker: int = 0, on_batch: OnBatch | None = None) -> int:
    """One worker: load the study, recover trials of dead local workers, re-create the
    sampler seeded from (``sampler_seed``, trials so far, ``worker``), optimise."""
    storage = job.open()
    study = optuna.load_study(study_name=job.study_name, storage=storage,
                              sampler=optuna.samplers.RandomSampler(0))
    recover_dead_local_trials(study, job.max_retry, only_process=job.storage.kind == "sqlite",
                              grace_period=job.grace_period)
    n_before = len(study.get_trials(deepcopy=False))
    seed = derived_seed(job.sampler_seed, n_before, worker)
    sampler = make_sampler(job.sampler, seed, job.batch_size, job.constrained)
    study = optuna.load_study(study_name=job.study_name, storage=storage, sampler=sampler)
    if job.sampler == "de":
        popsize, polish, fraction = job.de
        return optimize_de(study, job.objective, job.space, budget, popsize, polish, fraction, seed, on_batch)
    return optimize(study, job.objective, job.space, budget, job.batch_size, on_batch,
                    heartbeat=job.storage.kind == "postgresql",
                    in_memory=None if job.storage.shared else
                    lambda: make_sampler(job.sampler, derived_seed(seed, 1), job.batch_size, job.constrained))


def _worker_main(job: Job, budget: Budget, worker: int) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    run_job(job, Budget(budget.trials, budget.seconds), worker)


def _progress(total: int | None, desc: str, enabled: bool) -> tqdm:

    return tqdm(total=total, desc=desc, unit="trial", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, mininterval=0.5)


def _best(study: optuna.Study) -> float | None:
    if len(study.directions) > 1:
        return None
    values = [t.value for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    return min(values) if values else None


def run_study(job: Job, budget: Budget, workers: int = 1, progress: bool = True, desc: str = "tune") -> int:
    """Run ``workers`` workers on the (prepared) study with the budget split between them,
    showing a progress bar with trials done and the best value so far; returns trials added."""
    bar = _progress(budget.trials, desc, progress)

    def on_batch(k: int, study: optuna.Study) -> None:
        bar.update(k)
        best = _best(study)
        if best is not None:
            bar.set_postfix(best=f"{best:.5g}", refresh=False)

    try:
        if workers == 1:
            return run_job(job, budget, 0, on_batch)
        return _run_workers(job, budget, workers, bar)
    finally:
        bar.close()


def _run_workers(job: Job, budget: Budget, workers: int, bar: tqdm) -> int:
    ctx = multiprocessing.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // workers)
    old = os.environ.get("NUMBA_NUM_THREADS")
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    try:
        procs = [ctx.Process(target=_worker_main, args=(job, share, i), daemon=False)
                 for i, share in enumerate(budget.split(workers))]
        for p in procs:
            p.start()
    finally:
        if old is None:
            os.environ.pop("NUMBA_NUM_THREADS", None)
        else:
            os.environ["NUMBA_NUM_THREADS"] = old
    study = optuna.load_study(study_name=job.study_name, storage=job.open())
    start = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    shown = 0
    while any(p.is_alive() for p in procs):
        time.sleep(0.5)
        n = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) - start
        bar.update(n - shown)
        shown = n
        best = _best(study)
        if best is not None:
            bar.set_postfix(best=f"{best:.5g}", refresh=False)
    for p in procs:
        p.join()
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"{len(bad)} of {workers} tuning workers failed (exit codes {bad})")
    n = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) - start
    bar.update(n - shown)
    return n
