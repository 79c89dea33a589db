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

Modules: :mod:`~tuning.engine.setup` (budget, samplers, creating the study),
:mod:`~tuning.engine.loops` (the batch ask/tell loop and scipy DE) and
:mod:`~tuning.engine.workers` (a worker's job, worker processes, progress bar).
"""

from tuning.engine.loops import optimize, optimize_de
from tuning.engine.setup import (
    Budget,
    derived_seed,
    make_sampler,
    prepare_restarts,
    prepare_study,
    restart_names,
    startup_trials,
    trial_constraints,
)
from tuning.engine.workers import Job, best_value, run_job, run_study

__all__ = ["Budget", "Job", "make_sampler", "derived_seed", "prepare_study", "prepare_restarts",
           "restart_names", "startup_trials", "run_job", "run_study", "best_value", "optimize",
           "optimize_de", "trial_constraints"]
