"""A worker's job on a study, worker processes sharing its storage, and the progress bar."""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from dataclasses import dataclass

import optuna
from optuna.trial import TrialState
from tqdm.auto import tqdm

from tuning.objective import Objective
from tuning.space import SearchSpace
from tuning.storage import StorageSpec, open_storage, recover_dead_local_trials
from tuning.study.loops import OnBatch, optimize, optimize_de
from tuning.study.setup import Budget, derived_seed, make_sampler

__all__ = ["Job", "run_job", "run_study"]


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
