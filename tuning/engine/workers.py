"""A worker's job on a study, worker processes sharing its storage, and the progress bar."""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import optuna
from optuna.trial import TrialState
from tqdm.auto import tqdm

from tuning.engine.cma import CmaLane
from tuning.engine.loops import CmaStart, OnBatch, best_unit_points, optimize, optimize_de
from tuning.engine.recover import recover_dead_local_trials
from tuning.engine.setup import Budget, derived_seed, make_sampler, restart_names
from tuning.objective import Objective
from tuning.space import SearchSpace
from tuning.storage import StorageSpec, open_storage

__all__ = ["Job", "run_job", "run_study", "best_value"]


@dataclass(frozen=True)
class Job:
    """What a worker process needs to work on a study (picklable).

    Attributes
    ----------
    objective, space
        The objective (with its evaluator and seeds) and the search space.
    storage, study_name
        Where the study is (restart r >= 1 is the study ``<study_name>:r<r>``); ``storage``
        ``None``: an in-memory study that :func:`run_job` is handed.
    sampler, sampler_seed, batch_size
        Sampler name, base seed, trials per batch (per restart: a round of R restarts is one
        call of R x batch_size trials; ``cma`` asks one generation per batch).
    de
        (popsize, polish method, polish fraction) for ``sampler == "de"``.
    heartbeat_interval, grace_period, max_retry
        Storage settings (heartbeats on PostgreSQL).
    constrained
        The objective reports ``criteria["constraints"]`` for the sampler.
    restarts
        Independent searches on the same problem, each with its own sampler seed.
    trials
        Each restart's target total (sizes TPE's start-up phase; ``None``: Optuna's default).
    sigma0
        ``cma``: initial step in unit-cube coordinates.
    """

    objective: Objective
    space: SearchSpace
    storage: StorageSpec | None
    study_name: str
    sampler: str = "tpe"
    sampler_seed: int = 0
    batch_size: int = 16
    de: tuple[int, str, float] = (4, "powell", 0.2)
    heartbeat_interval: int = 10
    grace_period: int = 60
    max_retry: int = 2
    constrained: bool = False
    restarts: int = 1
    trials: int | None = None
    sigma0: float = 0.25

    def open(self) -> optuna.storages.BaseStorage:
        """Open the storage."""
        return open_storage(self.storage, self.heartbeat_interval, self.grace_period, self.max_retry)

    def study_names(self) -> list[str]:
        """The study of every restart."""
        return restart_names(self.study_name, self.restarts)

    def restart_seed(self, n_before: int, worker: int, restart: int) -> int:
        """The sampler seed of ``restart`` in ``worker`` after ``n_before`` stored trials
        (restart 0 keeps the seed a run had before restarts existed)."""
        keys = (n_before, worker) if restart == 0 else (n_before, worker, restart)
        return derived_seed(self.sampler_seed, *keys)


def _cma_start(job: Job, seed: int) -> CmaStart:
    def start(study: optuna.Study) -> CmaLane:
        best = best_unit_points(study, job.space, 1)
        mean = best[0] if len(best) else np.full(job.space.size, 0.5)
        return CmaLane.start(mean, seed, job.sigma0)

    return start


def run_job(job: Job, budget: Budget, worker: int = 0, on_batch: OnBatch | None = None,
            restarts: Sequence[int] | None = None,
            storage: optuna.storages.BaseStorage | None = None) -> int:
    """One worker: load every restart's study, recover trials of dead local workers,
    re-create each sampler seeded from (``sampler_seed``, trials so far, ``worker``,
    restart), optimise all restarts together (rounds of one batched call).

    ``restarts``: the restarts this worker runs (default all; CMA-ES lanes are owned by one
    worker each, :func:`run_study`). ``storage``: an open storage instead of ``job.storage``
    (an in-memory study: ``job.storage`` is ``None``).
    """
    storage = job.open() if storage is None else storage
    kind = "memory" if job.storage is None else job.storage.kind
    shared = job.storage is not None and job.storage.shared
    names = job.study_names()
    which = list(range(job.restarts)) if restarts is None else list(restarts)
    studies, seeds = [], []
    for r in which:
        study = optuna.load_study(study_name=names[r], storage=storage,
                                  sampler=optuna.samplers.RandomSampler(0))
        recover_dead_local_trials(study, job.max_retry, only_process=kind in ("sqlite", "memory"),
                                  grace_period=job.grace_period)
        seed = job.restart_seed(len(study.get_trials(deepcopy=False)), worker, r)
        sampler = make_sampler(job.sampler, seed, job.batch_size, job.constrained, job.trials)
        studies.append(optuna.load_study(study_name=names[r], storage=storage, sampler=sampler))
        seeds.append(seed)
    sub = Budget(tuple(budget.for_restart(r) or 0 for r in which) if budget.trials is not None else None,
                 budget.seconds, budget.start)
    if job.sampler == "de":
        popsize, polish, fraction = job.de
        return sum(optimize_de(s, job.objective, job.space, sub.only(i), popsize, polish, fraction, seeds[i],
                               on_batch) for i, s in enumerate(studies))
    mirror = None if shared or job.sampler == "cma" else [
        (lambda s=s: make_sampler(job.sampler, derived_seed(s, 1), job.batch_size, job.constrained,
                                  job.trials)) for s in seeds]
    cma = [_cma_start(job, s) for s in seeds] if job.sampler == "cma" else None
    return optimize(studies, job.objective, job.space, sub, job.batch_size, on_batch,
                    heartbeat=kind == "postgresql", in_memory=mirror, cma=cma,
                    background=not shared and kind != "memory")


def _worker_main(job: Job, budget: Budget, worker: int, restarts: Sequence[int] | None) -> None:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    run_job(job, Budget(budget.trials, budget.seconds), worker, restarts=restarts)


def _progress(total: int | None, desc: str, enabled: bool) -> tqdm:

    return tqdm(total=total, desc=desc, unit="trial", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, mininterval=0.5)


def best_value(studies: Sequence[optuna.Study]) -> float | None:
    """The lowest completed value over the restarts' studies (``None``: multi-objective, or
    nothing completed yet)."""
    values = [t.value for s in studies if len(s.directions) == 1
              for t in s.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))]
    return min(values) if values else None


def _total(budget: Budget, restarts: int) -> int | None:
    if budget.trials is None:
        return None
    return sum(budget.for_restart(r) or 0 for r in range(restarts))


def run_study(job: Job, budget: Budget, workers: int = 1, progress: bool = True, desc: str = "tune") -> int:
    """Run ``workers`` workers on the (prepared) restarts' studies with the budget split
    between them, showing a progress bar with trials done and the best value so far over
    every restart; returns trials added.

    With ``cma`` each restart's CMA-ES lane is owned by one worker (restart r goes to worker
    r mod workers); the other samplers share every restart's study between the workers.
    """
    bar = _progress(_total(budget, job.restarts), desc, progress)

    best = [None if workers > 1 else best_value(_load(job))]

    def on_batch(k: int, costs: Sequence[float]) -> None:
        bar.update(k)
        if costs:
            best[0] = min(costs) if best[0] is None else min(best[0], min(costs))
        if best[0] is not None:
            bar.set_postfix(best=f"{best[0]:.5g}", refresh=False)

    try:
        if workers == 1:
            return run_job(job, budget, 0, on_batch)
        return _run_workers(job, budget, workers, bar)
    finally:
        bar.close()


def _load(job: Job) -> list[optuna.Study]:
    storage = job.open()
    return [optuna.load_study(study_name=n, storage=storage) for n in job.study_names()]


def _shares(job: Job, budget: Budget, workers: int) -> list[tuple[Budget, list[int] | None]]:
    if job.sampler != "cma":
        return [(share, None) for share in budget.split(workers)]
    if job.restarts < workers:
        raise ValueError(f"--sampler cma with --workers {workers} needs --restarts >= {workers} (each "
                         f"worker runs whole restarts), got {job.restarts}")
    return [(budget, list(range(w, job.restarts, workers))) for w in range(workers)]


def _complete(studies: Sequence[optuna.Study]) -> int:
    return sum(len(s.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))) for s in studies)


def _run_workers(job: Job, budget: Budget, workers: int, bar: tqdm) -> int:
    shares = _shares(job, budget, workers)
    ctx = multiprocessing.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // workers)
    old = os.environ.get("NUMBA_NUM_THREADS")
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    try:
        procs = [ctx.Process(target=_worker_main, args=(job, share, i, which), daemon=False)
                 for i, (share, which) in enumerate(shares)]
        for p in procs:
            p.start()
    finally:
        if old is None:
            os.environ.pop("NUMBA_NUM_THREADS", None)
        else:
            os.environ["NUMBA_NUM_THREADS"] = old
    studies = _load(job)
    start = _complete(studies)
    shown = 0
    while any(p.is_alive() for p in procs):
        time.sleep(0.5)
        n = _complete(studies) - start
        bar.update(n - shown)
        shown = n
        best = best_value(studies)
        if best is not None:
            bar.set_postfix(best=f"{best:.5g}", refresh=False)
    for p in procs:
        p.join()
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"{len(bad)} of {workers} tuning workers failed (exit codes {bad})")
    n = _complete(studies) - start
    bar.update(n - shown)
    return n
